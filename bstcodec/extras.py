"""What a C3D holds besides marker positions, and its chunks in ``.bst``.

- ``PARM``: every parameter group and parameter (name, type, dimensions, value,
  description, lock), serialised field by field (``spec/bst-format.md`` §13);
- ``ANLG``: the analog channels (a channel block, :mod:`bstcodec.coding.channels`);
- ``PMET``: point residuals and camera masks, one channel per marker each;
- ``evnt`` (ancillary, format 1.1): the events of the C3D header block.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from .coding import channels
from .format.binary import ByteReader, ByteWriter, compress, decompress_exact
from .format.values import FORMAT_MAJOR, whole_words

PARAMETERS = "PARM"
ANALOGS = "ANLG"
POINT_META = "PMET"
HEADER_EVENTS = "evnt"
CHUNK_TYPES = frozenset({PARAMETERS, ANALOGS, POINT_META, HEADER_EVENTS})
#: The C3D header has this many event slots, each with a label of this many bytes.
MAX_HEADER_EVENTS = 18
EVENT_LABEL_BYTES = 4
#: Largest unsigned 16-bit word (C3D header words, event keys and counts).
U16_MAX = 0xFFFF

#: C3D parameter types as ezc3d reports them.
TYPE_CHAR, TYPE_BYTE, TYPE_INT, TYPE_FLOAT = -1, 1, 2, 4
PARAMETER_TYPES = (TYPE_CHAR, TYPE_BYTE, TYPE_INT, TYPE_FLOAT)
#: ezc3d's group metadata key.
METADATA = "__METADATA__"
#: Limits on a parameter blob (declared size) and its contents.
MAX_PARAMETER_BYTES = 1 << 28
MAX_NAME_BYTES = 1 << 12
MAX_DIMENSIONS = 7
#: Camera-mask bits per sample (ezc3d: 7 cameras).
CAMERA_BITS = 7
#: PMET holds residual channels then camera-mask channels.
PMET_RESIDUALS, PMET_CAMERAS = 0, 1


@dataclass
class HeaderEvents:
    """The event block of a C3D header, kept verbatim: all MAX_HEADER_EVENTS slots.

    Attributes
    ----------
    key
        Header word 150 (12345: four-character labels).
    count
        Header word 151: how many slots are events.
    times
        Time of each slot in seconds, as float32 (the header's type).
    display
        The display flag byte of each slot.
    labels
        The EVENT_LABEL_BYTES label bytes of each slot.
    """

    key: int
    count: int
    times: np.ndarray
    display: np.ndarray
    labels: list[bytes]

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float32)
        self.display = np.asarray(self.display, dtype=np.uint8)
        self.labels = [bytes(label) for label in self.labels]
        slots = (len(self.times), len(self.display), len(self.labels))
        if slots != (MAX_HEADER_EVENTS,) * 3 or any(len(x) != EVENT_LABEL_BYTES for x in self.labels):
            raise ValueError(f"header events: {MAX_HEADER_EVENTS} times, flags and {EVENT_LABEL_BYTES}-byte labels")
        if not (0 <= self.key <= U16_MAX and 0 <= self.count <= U16_MAX):
            raise ValueError("header event key and count are 16-bit words")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HeaderEvents):
            return NotImplemented
        return (self.key, self.count, self.labels) == (other.key, other.count, other.labels) and (
            self.times.tobytes() == other.times.tobytes() and self.display.tobytes() == other.display.tobytes()
        )

    def empty(self) -> bool:
        """True for an all-zero block (nothing to keep)."""
        return not (self.count or self.times.any() or self.display.any() or any(any(x) for x in self.labels))


@dataclass
class Extras:
    """Non-point data of a C3D, kept verbatim.

    Attributes
    ----------
    parameters
        ezc3d-style nested dict: group -> {"__METADATA__": {"DESCRIPTION", "IS_LOCKED"},
        name -> {"type", "description", "is_locked", "value"}}, in file order.
    analogs
        (channels, samples) float64 analog values as ezc3d reads them, or None.
    analog_error
        Largest error each analog sample may have in its unit (lossy analogs), or None: lossless.
    residuals
        (F, P) point residuals, or None.
    camera_masks
        (F, P) uint8 camera masks (bit i: camera i), or None.
    events
        The C3D header's events, or None.
    layout
        The source C3D's bytes as layout (:class:`bstcodec.io.c3dlayout.SourceLayout`), or None.
    """

    parameters: dict = field(default_factory=dict)
    analogs: np.ndarray | None = None
    residuals: np.ndarray | None = None
    camera_masks: np.ndarray | None = None
    analog_error: float | None = None
    events: HeaderEvents | None = None
    layout: object | None = field(default=None, repr=False)

    def copy(self) -> Extras:
        return copy.deepcopy(self)

    def parameter(self, group: str, name: str, default=None):
        try:
            return self.parameters[group][name]["value"]
        except KeyError:
            return default

    def analog_candidates(self) -> list[list[tuple[float, float, int]]]:
        """(scale, gen, offset) triples worth trying per analog channel (C3D parameters, then 1).

        As a C3D reader applies them: SCALE, SCALE2, ... and |OFFSET|, |OFFSET2|, ...
        concatenated per channel; empty ones (a SHADOW-group file) mean 1 and 0.
        """
        n = 0 if self.analogs is None else self.analogs.shape[0]
        scale = _concatenated(self.parameters.get("ANALOG", {}), "SCALE", n, 1.0)
        offset = np.abs(_concatenated(self.parameters.get("ANALOG", {}), "OFFSET", n, 0.0)).astype(np.int64)
        gen = np.asarray(self.parameter("ANALOG", "GEN_SCALE", [1.0]), dtype=np.float64)
        g = float(gen[0]) if gen.size else 1.0
        return [[(float(scale[i]), g, int(offset[i])), (1.0, 1.0, 0)] for i in range(n)]


def _concatenated(group: dict, name: str, n: int, default: float) -> np.ndarray:
    """NAME, NAME2, NAME3, ... of a parameter group, joined and cut or padded to n values."""
    parts = []
    for key in [name] + [f"{name}{i}" for i in range(2, 100)]:
        if key not in group:
            break
        parts.append(np.asarray(group[key]["value"], dtype=np.float64).ravel())
    values = np.concatenate(parts) if parts else np.zeros(0)
    return np.concatenate([values, np.full(max(n - len(values), 0), default)])[:n]


def check(extras: Extras, n_frames: int, n_markers: int) -> None:
    """Refuse extras whose shapes or values the format cannot carry, with a clear message."""
    from .errors import InputError

    if extras.analogs is not None:
        a = np.asarray(extras.analogs)
        if a.ndim != 2:
            raise InputError(f"analogs must be a (channels, samples) array, got shape {a.shape}")
        if a.shape[1] % max(n_frames, 1):
            raise InputError(f"{a.shape[1]} analog samples are not a whole number per frame ({n_frames} frames)")
    for name, value in (("residuals", extras.residuals), ("camera masks", extras.camera_masks)):
        if value is not None and np.asarray(value).shape != (n_frames, n_markers):
            raise InputError(f"{name} must be ({n_frames}, {n_markers}), got {np.asarray(value).shape}")
    if extras.events is not None and not isinstance(extras.events, HeaderEvents):
        raise InputError(f"header events must be a HeaderEvents, got {type(extras.events).__name__}")
    cams = extras.camera_masks
    if cams is not None and cams.size and (np.asarray(cams).min() < 0 or np.asarray(cams).max() >= 1 << CAMERA_BITS):
        raise InputError("camera masks must be integers 0..127")


# --------------------------------------------------------------------------- header events


def events_payload(events: HeaderEvents) -> bytes:
    """``evnt``: u16 key, u16 count, then per slot f32 time, u8 display flag, 4-byte label."""
    w = ByteWriter()
    w.u16(events.key)
    w.u16(events.count)
    for time, display, label in zip(events.times, events.display, events.labels, strict=True):
        w.raw(np.float32(time).astype("<f4").tobytes())
        w.u8(int(display))
        w.raw(label)
    return w.getvalue()


def read_events(payload: bytes, offset: int) -> HeaderEvents:
    r = ByteReader(payload, offset, HEADER_EVENTS)
    key, count = r.u16("event key"), r.u16("event count")
    times, display, labels = [], [], []
    for _ in range(MAX_HEADER_EVENTS):
        times.append(np.frombuffer(bytes(r.take(4, "event time")), dtype="<f4")[0])
        display.append(r.u8("event display flag"))
        labels.append(bytes(r.take(EVENT_LABEL_BYTES, "event label")))
    r.expect_end("evnt chunk")
    return HeaderEvents(key, count, np.array(times, dtype=np.float32), np.array(display, dtype=np.uint8), labels)


# --------------------------------------------------------------------------- parameters


def _write_value(w: ByteWriter, kind: int, value) -> None:
    if kind == TYPE_CHAR:
        strings = [str(v) for v in value]
        w.varint(len(strings))
        for text in strings:
            w.text(text)
        return
    array = np.asarray(value)
    w.varint(array.ndim)
    for n in array.shape:
        w.varint(n)
    flat = array.ravel(order="F")
    if kind == TYPE_FLOAT:
        w.raw(flat.astype("<f8").tobytes())
    else:
        w.raw(flat.astype("<i8").tobytes())


def _read_value(r: ByteReader, kind: int):
    if kind == TYPE_CHAR:
        return [r.text("parameter string", MAX_PARAMETER_BYTES) for _ in range(r.varint("string count", r.remaining()))]
    ndim = r.varint("parameter dimensions", MAX_DIMENSIONS)
    shape = tuple(r.varint("parameter dimension", r.remaining()) for _ in range(ndim))
    count = math.prod(shape)
    if count * 8 > r.remaining():
        raise r.error("parameter value runs past the end of the chunk")
    raw = bytes(r.take(count * 8, "parameter value"))
    dtype = "<f8" if kind == TYPE_FLOAT else "<i8"
    values = np.frombuffer(raw, dtype=dtype).astype(np.float64 if kind == TYPE_FLOAT else np.int64)
    return values.reshape(shape, order="F")


def parameters_payload(parameters: dict) -> bytes:
    """PARM: varint size, then a zstd frame of the serialised groups."""
    w = ByteWriter()
    w.varint(len(parameters))
    for group, content in parameters.items():
        meta = content.get(METADATA, {})
        w.text(group)
        w.text(str(meta.get("DESCRIPTION", "")))
        w.u8(bool(meta.get("IS_LOCKED", False)))
        names = [n for n in content if n != METADATA]
        w.varint(len(names))
        for name in names:
            p = content[name]
            kind = int(p["type"])
            w.text(name)
            w.u8(kind & 0xFF)
            w.text(str(p.get("description", "")))
            w.u8(bool(p.get("is_locked", False)))
            _write_value(w, kind, p["value"])
    blob = w.getvalue()
    out = ByteWriter()
    out.varint(len(blob))
    out.raw(compress(blob))
    return out.getvalue()


def read_parameters(payload: bytes, offset: int) -> dict:
    r = ByteReader(payload, offset, PARAMETERS)
    size = r.varint("parameter blob size", MAX_PARAMETER_BYTES)
    blob = decompress_exact(bytes(r.rest()), size, "parameters", offset=offset, chunk=PARAMETERS)
    b = ByteReader(blob, offset, PARAMETERS)
    groups: dict = {}
    for _ in range(b.varint("group count", len(blob))):
        name = b.text("group name", MAX_NAME_BYTES)
        if name in groups:
            raise b.error(f"parameter group {name!r} appears twice")
        groups[name] = {
            METADATA: {
                "DESCRIPTION": b.text("group description", MAX_PARAMETER_BYTES),
                "IS_LOCKED": bool(b.u8("group lock")),
            }
        }
        for _ in range(b.varint("parameter count", len(blob))):
            pname = b.text("parameter name", MAX_NAME_BYTES)
            if pname in groups[name]:
                raise b.error(f"parameter {name}:{pname} appears twice (or is named {METADATA})")
            kind = int(np.array(b.u8("parameter type"), dtype=np.uint8).view(np.int8))
            if kind not in PARAMETER_TYPES:
                raise b.error(f"unknown parameter type {kind}")
            description = b.text("parameter description", MAX_PARAMETER_BYTES)
            locked = bool(b.u8("parameter lock"))
            groups[name][pname] = {
                "type": kind,
                "description": description,
                "is_locked": locked,
                "value": _read_value(b, kind),
            }
    b.expect_end("parameters")
    return groups


# --------------------------------------------------------------------------- sampled data


def analog_channels(extras: Extras) -> list[channels.Channel]:
    """Lossless (or, with ``analog_error``, bounded-error) channels of the analogs."""
    data = extras.analogs
    if extras.analog_error is not None:
        return [channels.quantised_channel(row, extras.analog_error) for row in data]
    return [channels.coded_channel(row, cand) for row, cand in zip(data, extras.analog_candidates(), strict=True)]


def analogs_payload(extras: Extras) -> bytes:
    return channels.write_block(analog_channels(extras), extras.analogs.shape[1])


def read_analogs(payload: bytes, offset: int, file_size: int, major: int = FORMAT_MAJOR) -> np.ndarray:
    """The analogs of an ANLG payload (its channel block of format ``major``)."""
    r = ByteReader(payload, offset, ANALOGS)
    chans = channels.read_block(r, file_size=file_size, major=major, whole_words=whole_words(major))
    if not chans:
        return np.zeros((0, 0))
    return channels.block_values(chans, chans[0].n_samples)


def point_meta_payload(extras: Extras) -> bytes:
    """PMET: u8 contents (bit 0 residuals, bit 1 camera masks), then one channel block each."""
    w = ByteWriter()
    flags = (extras.residuals is not None) | ((extras.camera_masks is not None) << 1)
    w.u8(flags)
    blocks = []
    if extras.residuals is not None:
        res = extras.residuals
        blocks.append(channels.write_block([channels.coded_channel(c, [(1.0, 1.0, 0)]) for c in res.T], res.shape[0]))
    if extras.camera_masks is not None:
        cams = extras.camera_masks.astype(np.int64)
        lattice = [channels.Channel(channels.MODE_LATTICE, ints=col) for col in cams.T]
        blocks.append(channels.write_block(lattice, cams.shape[0]))
    for block in blocks:
        w.varint(len(block))
        w.raw(block)
    return w.getvalue()


def read_point_meta(
    payload: bytes,
    offset: int,
    n_frames: int,
    n_markers: int,
    file_size: int,
    major: int = FORMAT_MAJOR,
) -> tuple:
    """(residuals, camera masks) of a PMET payload (its channel blocks of format ``major``)."""
    r = ByteReader(payload, offset, POINT_META)
    flags = r.u8("point meta contents")
    if flags & ~3:
        raise r.error(f"unknown point meta contents {flags:#x}")
    residuals = cameras = None
    if flags & 1:
        residuals = _read_columns(r, n_frames, n_markers, file_size, major)
    if flags & 2:
        cameras = _read_columns(r, n_frames, n_markers, file_size, major)
        ok = np.isfinite(cameras) & (cameras == np.round(cameras)) & (cameras >= 0) & (cameras < 1 << CAMERA_BITS)
        if not ok.all():
            raise r.error("camera masks must be integers 0..127")
        cameras = cameras.astype(np.uint8)
    r.expect_end("PMET chunk")
    return residuals, cameras


def _read_columns(r: ByteReader, n_frames: int, n_markers: int, file_size: int, major: int) -> np.ndarray:
    """Read one channel block (stored as its own length-delimited part) of n_markers columns."""
    size = r.varint("channel block size", r.remaining())
    block = ByteReader(r.take(size, "channel block"), r.offset - size, r.chunk)
    chans = channels.read_block(block, n_markers, n_frames, file_size, major, whole_words(major))
    if not chans:
        return np.zeros((n_frames, 0))
    return np.ascontiguousarray(channels.block_values(chans, n_frames).T)  # frames x markers, C order as before
