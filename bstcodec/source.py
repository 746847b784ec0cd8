"""The source C3D's layout through the codec: the ``CLAY`` chunk written, read and verified.

An encoder given a recording read from a C3D (``extras.layout``) writes a
``CLAY`` chunk in place of PMET (and, when the prefix gives ezc3d the same
parameters and header events, of PARM and evnt). A decoder rounds the points
as the C3D will store them (the integer lattice of POINT:SCALE, or float32),
so that the RMSE the encoder verified is the written file's; it rebuilds the
layout, from which :func:`bstcodec.io.c3d.write_c3d` writes the source's bytes
(lossless) or the source's bytes with other coordinates (lossy).
"""

from __future__ import annotations

import os
import tempfile
import warnings

import numpy as np

from . import extras
from .errors import FormatError, InputError
from .format import layoutchunk, stored
from .format.bitstream import segment_range
from .format.container import Chunk
from .format.values import Header
from .io.c3d import _plain_parameters, header_events, motion_of, read_c3d
from .io.c3dlayout import (
    POINT_WORDS,
    SourceLayout,
    analog_scaling,
    as_written,
    context_key,
    ezc3d_view,
    point_scale,
    render,
)
from .io.c3draw import BLOCK_BYTES
from .motion import XYZ, Motion, valid_mask

LAYOUT = layoutchunk.LAYOUT
#: Chunks CLAY stands for: always PMET (the residual/camera words), PARM and evnt with FLAG_PARAMETERS.
REPLACED_ALWAYS = frozenset({extras.POINT_META})
REPLACED_BY_PREFIX = frozenset({extras.PARAMETERS, extras.HEADER_EVENTS})


def with_layout(motion: Motion, chunks: list[tuple[str, bytes]], analogs: str, exact: bool) -> list[tuple[str, bytes]]:
    """``chunks`` with a CLAY chunk for ``motion.extras.layout`` (when there is one that fits)."""
    ex = motion.extras
    layout = getattr(ex, "layout", None)
    if not isinstance(layout, SourceLayout) or (analogs == "drop" and layout.analog_words):
        return chunks
    if layout.context != context_key(motion):  # edited since it was read: its prefix would be stale
        return chunks
    decoded_analogs = ex.analogs
    if layout.analog_words and ex.analog_error is not None:
        return chunks  # (lossy analogs: exact=False would still need the decoded values)
    points = np.where(valid_mask(motion.points)[..., None], motion.points, np.nan)
    own = _prefix_reads_as(layout, ex)
    payload = layoutchunk.payload(layout, points, decoded_analogs, exact, own)
    replaced = REPLACED_ALWAYS | (REPLACED_BY_PREFIX if own else frozenset())
    return [(t, p) for t, p in chunks if t not in replaced] + [(LAYOUT, payload)]


def _prefix_reads_as(layout: SourceLayout, ex: extras.Extras) -> bool:
    """True when ezc3d reads the same parameters and header events from the prefix alone."""
    params, events = _prefix_view(layout.prefix, layout.words.nbytes, layout.tail)
    same_events = (events is None and (ex.events is None or ex.events.empty())) or events == ex.events
    return same_events and extras.parameters_payload(params) == extras.parameters_payload(ex.parameters)


def _prefix_view(prefix: bytes, data_bytes: int, tail: bytes) -> tuple[dict, extras.HeaderEvents | None]:
    """The parameters and header events ezc3d reads from ``prefix`` followed by zeroed data and ``tail``."""
    c, image = _ezc3d(prefix + bytes(data_bytes) + tail)
    return _plain_parameters(c), header_events(image[:BLOCK_BYTES], c["header"]["events"])


def check_chunks(chunks: list[Chunk]) -> None:
    """Refuse a CLAY chunk beside what it stands for (PMET; PARM and evnt under FLAG_PARAMETERS)."""
    layout = next((c for c in chunks if c.type == LAYOUT), None)
    if layout is None:
        return
    flags = layout.payload[0] if layout.payload else 0
    replaced = REPLACED_ALWAYS | (REPLACED_BY_PREFIX if flags & layoutchunk.FLAG_PARAMETERS else frozenset())
    for c in chunks:
        if c.type in replaced:
            raise FormatError(f"a file with CLAY cannot hold {c.type}", offset=c.offset, chunk=c.type)


def read(chunk: Chunk, points: np.ndarray, ex: extras.Extras | None, mm: float, whole: bool):
    """(points as the C3D stores them, extras with the layout) of a file holding ``chunk``.

    ``whole``: the whole recording was decoded (a frame range gets no layout, its points are still rounded).
    """
    ex = ex or extras.Extras()
    flags = chunk.payload[0] if chunk.payload else 0
    if flags & layoutchunk.FLAG_PARAMETERS:
        prefix, data_bytes, tail = layoutchunk.read_prefix(chunk.payload, chunk.offset, points.shape, ex.analogs)
        ex.parameters, ex.events = _prefix_view(prefix, data_bytes, tail)
    n_channels = 0 if ex.analogs is None else ex.analogs.shape[0]
    template = {
        "scale": point_scale(ex.parameters),
        "mm_per_unit": mm,
        "analog_scaling": analog_scaling(ex.parameters, n_channels),
    }
    probe = layoutchunk.storage_of(chunk.payload, chunk.offset)
    rounded = as_written(SourceLayout(**{**_EMPTY, **probe, **template}), points)
    if not whole:
        return rounded, ex
    layout, _ = layoutchunk.read(chunk.payload, chunk.offset, template, rounded, ex.analogs)
    ex.layout = layout
    view = motion_of(*_ezc3d(layout.file_bytes()))
    ex.residuals, ex.camera_masks = view.extras.residuals, view.extras.camera_masks
    return rounded, ex


def belongs_to(layout: SourceLayout, motion: Motion) -> None:
    """Tie ``layout`` to the decoded ``motion`` (:func:`bstcodec.io.c3dlayout.context_key`)."""
    layout.context = context_key(motion)


def _ezc3d(data: bytes):
    """ezc3d's reading of decoded C3D bytes; what it cannot read is a damaged CLAY chunk."""
    try:
        return ezc3d_view(data)
    except (InputError, RuntimeError, OSError, ValueError, IndexError) as exc:
        raise FormatError(f"the C3D layout does not give a readable C3D file ({exc})", chunk=LAYOUT) from exc


_EMPTY = {
    "prefix": b"",
    "tail": b"",
    "words": np.zeros((0, 0), dtype=np.uint16),
    "n_points": 0,
    "points": None,
    "analogs": None,
}


def check(motion: Motion, decoded: Motion, exact: bool) -> str | None:
    """Why the C3D written from ``decoded`` is not the source's (byte for byte when ``exact``, else
    outside the coordinate words of valid samples), or None when it is."""
    source = motion.extras.layout
    layout = decoded.extras.layout if decoded.extras is not None else None
    if layout is None:
        return "the decoder found no layout"
    got = render(layout, decoded.points, decoded.extras.analogs)
    want = source.file_bytes()
    if got is None or len(got) != len(want):
        return "the decoded C3D does not have the source's length"
    if exact:
        return None if got == want else "the decoded C3D is not the source byte for byte"
    keep = np.ones(len(want), dtype=bool)
    start = len(source.prefix)
    word = source.words.dtype.itemsize
    positions = np.zeros(source.words.shape, dtype=bool)
    block = positions[:, : POINT_WORDS * source.n_points].reshape(source.n_frames, source.n_points, POINT_WORDS)
    block[..., :XYZ] = True  # (a lossy file writes a missing sample's coordinates as NaN or 0 words)
    keep[start : start + source.words.nbytes] = ~np.repeat(positions.ravel(), word)
    a, b = np.frombuffer(got, dtype=np.uint8), np.frombuffer(want, dtype=np.uint8)
    return None if np.array_equal(a[keep], b[keep]) else "the decoded C3D changes bytes besides the points' coordinates"


# --------------------------------------------------------------------------- stored files (FILE, §19)


def smaller_stored(out: bytes, header: Header, layout: SourceLayout) -> bytes:
    """``out`` (a lossless file with CLAY), or the stored file of the source when that is smaller."""
    source = layout.file_bytes()
    if not stored.worth_trying(source, len(out)):
        return out
    chunk = stored.payload(source, len(layout.prefix), layout.words.dtype.itemsize, layout.words.size)
    data = stored.file(header, chunk)
    if len(data) >= len(out):
        return out
    if stored.open_file(data)[1] != source:  # (the encoder's own check, as for CLAY)
        raise RuntimeError("the stored file does not give its source back")
    return data


def read_stored(data: bytes, frames: slice | None) -> Motion:
    """The recording of a stored file (frames ``frames`` only, without layout, when given)."""
    header, source, _ = stored.open_file(data)
    motion = stored_recording(header, source)
    return motion if frames is None else _frames_of(motion, frames)


def stored_recording(header: Header, source: bytes) -> Motion:
    """The recording of a stored file's C3D ``source``, read as :func:`bstcodec.io.c3d.read_c3d` reads
    one, checked against its ``header``."""
    fd, name = tempfile.mkstemp(suffix=".c3d")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(source)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (the encoder read the source so, with its warnings, and stored it)
            motion = read_c3d(name)
    except (InputError, RuntimeError, OSError, ValueError, IndexError) as exc:
        raise FormatError(f"the stored file is not a readable C3D ({str(exc).replace(name, 'C3D')})") from exc
    finally:
        os.unlink(name)
    got = (motion.n_frames, motion.n_markers, motion.rate, motion.first_frame, motion.units)
    if got != (header.n_frames, header.n_markers, header.rate, header.first_frame, header.units):
        raise FormatError(
            f"the stored C3D ({got[0]} frames x {got[1]} markers at {got[2]:g} Hz, first frame {got[3]}, "
            f"units {got[4]!r}) is not the recording HEAD describes",
            chunk=stored.STORED,
        )
    return motion


def _frames_of(motion: Motion, frames: slice) -> Motion:
    """Frames ``frames`` of ``motion``, without the source layout (which is the whole file's)."""
    _, start, stop = segment_range(np.array([motion.n_frames]), frames)
    ex = motion.extras.copy()
    ex.layout = None
    if ex.analogs is not None:
        per_frame = ex.analogs.shape[1] // motion.n_frames
        ex.analogs = ex.analogs[:, start * per_frame : stop * per_frame]
    ex.residuals = None if ex.residuals is None else ex.residuals[start:stop]
    ex.camera_masks = None if ex.camera_masks is None else ex.camera_masks[start:stop]
    return Motion(motion.points[start:stop], motion.labels, motion.rate, motion.first_frame + start, motion.units, ex)
