"""The byte layout of a C3D file as :mod:`.c3dwriter` writes it: blocks, header words, parameter records.

The constants of the layout (block and word sizes, the header's word offsets, the parameter
section's limits), the 512-byte header block with its event block, and the parameter section:
one record per group and per parameter, each value encoded with its type and dimensions
(the layout is described in :mod:`.c3dwriter`'s docstring).
"""

from __future__ import annotations

import struct

import numpy as np

from ..extras import MAX_HEADER_EVENTS, METADATA, TYPE_BYTE, TYPE_CHAR, TYPE_FLOAT, TYPE_INT, U16_MAX

#: Bytes per C3D block.
BLOCK_BYTES = 512
#: Bytes per C3D word.
WORD_BYTES = 2
#: Block (1-based) where the parameter section starts.
PARAMETER_BLOCK = 2
#: Signature byte of the header and of the parameter section.
SIGNATURE = 0x50
#: Processor type byte of the parameter section: 84 = Intel (83 + 1).
PROCESSOR_INTEL = 84
#: Parameter section byte 0: the first record starts right after the 4-byte section header.
FIRST_RECORD = 1
#: Header word 150 (1-based): 12345 says "four-character event labels".
FOUR_CHAR_LABELS = 0x3039
#: Header word 6: maximum interpolation gap (ezc3d's default).
MAX_INTERPOLATION_GAP = 10

# Header fields: byte offsets of the 16-bit words (0-based word index * 2).
H_POINTS = 1 * WORD_BYTES
H_ANALOG_SAMPLES = 2 * WORD_BYTES
H_FIRST_FRAME = 3 * WORD_BYTES
H_LAST_FRAME = 4 * WORD_BYTES
H_INTERPOLATION_GAP = 5 * WORD_BYTES
H_SCALE = 6 * WORD_BYTES
H_DATA_START = 8 * WORD_BYTES
H_ANALOG_PER_FRAME = 9 * WORD_BYTES
H_FRAME_RATE = 10 * WORD_BYTES
H_FOUR_CHAR = 149 * WORD_BYTES
#: The event block: key (word 150, H_FOUR_CHAR), count (word 151), 18 float times
#: (words 153-188), 18 display flag bytes (words 189-197), 18 four-byte labels (words 199-234).
H_EVENT_COUNT = 150 * WORD_BYTES
H_EVENT_TIMES = 152 * WORD_BYTES
H_EVENT_DISPLAY = 188 * WORD_BYTES
H_EVENT_LABELS = 198 * WORD_BYTES

INT16_MIN, INT16_MAX = -(1 << 15), (1 << 15) - 1
INT8_MIN, INT8_MAX = -(1 << 7), (1 << 7) - 1
U8_MAX = 0xFF
#: Longest name or description (its length is a signed byte).
MAX_TEXT = 127
#: Largest parameter dimension and number of dimensions (bytes).
MAX_DIMENSION = 255
#: Largest offset between two parameter records (unsigned 16-bit).
MAX_RECORD_BYTES = 0xFFFF
#: Bytes before the first record of the parameter section.
SECTION_HEADER_BYTES = 4
#: Largest parameter section (its block count is a byte).
MAX_PARAMETER_BLOCKS = 255

_I1, _I2, _U2, _F4 = np.dtype("<i1"), np.dtype("<i2"), np.dtype("<u2"), np.dtype("<f4")
_U4 = np.dtype("<u4")
_NUMERIC = {TYPE_BYTE: _I1, TYPE_INT: _I2, TYPE_FLOAT: _F4}
_TEXT_ENCODING = "utf-8"


# --------------------------------------------------------------------------- file sections


def _pad(blob: bytes) -> bytes:
    return blob + bytes(-len(blob) % BLOCK_BYTES)


def _header(
    counts: tuple[int, int, int], first_frame: int, n_frames: int, scale: float, data_start: int, rate: float
) -> bytes:
    """The 512-byte header block (frame numbers 1-based; ``counts``: points, channels, samples per frame)."""
    n_points, n_channels, spf = counts
    if not 0 <= first_frame < U16_MAX:
        raise ValueError(f"the first frame {first_frame} does not fit the C3D header (0 to {U16_MAX - 1})")
    if n_points > U16_MAX:
        raise ValueError(f"{n_points} points do not fit the C3D header")
    header = bytearray(BLOCK_BYTES)
    header[0], header[1] = PARAMETER_BLOCK, SIGNATURE
    struct.pack_into("<H", header, H_POINTS, n_points)
    struct.pack_into("<H", header, H_ANALOG_SAMPLES, min(n_channels * spf, U16_MAX))
    struct.pack_into("<H", header, H_FIRST_FRAME, first_frame + 1)
    struct.pack_into("<H", header, H_LAST_FRAME, min(first_frame + n_frames, U16_MAX))
    struct.pack_into("<H", header, H_INTERPOLATION_GAP, MAX_INTERPOLATION_GAP)
    struct.pack_into("<f", header, H_SCALE, scale)
    struct.pack_into("<H", header, H_DATA_START, data_start)
    struct.pack_into("<H", header, H_ANALOG_PER_FRAME, min(spf, U16_MAX))
    struct.pack_into("<f", header, H_FRAME_RATE, rate)
    struct.pack_into("<H", header, H_FOUR_CHAR, FOUR_CHAR_LABELS)
    return bytes(header)


def _with_events(header: bytes, events) -> bytes:
    """``header`` with the event block of ``events`` (a :class:`~bstcodec.extras.HeaderEvents`), verbatim."""
    out = bytearray(header)
    struct.pack_into("<H", out, H_FOUR_CHAR, events.key)
    struct.pack_into("<H", out, H_EVENT_COUNT, events.count)
    out[H_EVENT_TIMES : H_EVENT_TIMES + 4 * MAX_HEADER_EVENTS] = np.asarray(events.times, dtype="<f4").tobytes()
    out[H_EVENT_DISPLAY : H_EVENT_DISPLAY + MAX_HEADER_EVENTS] = np.asarray(events.display, dtype=np.uint8).tobytes()
    out[H_EVENT_LABELS : H_EVENT_LABELS + 4 * MAX_HEADER_EVENTS] = b"".join(events.labels)
    return bytes(out)


def _parameter_section(params: dict, lost: list[str]) -> bytes:
    """The parameter section: section header, then the records of every group, padded to blocks."""
    records = []
    for index, (group, content) in enumerate(params.items(), start=1):
        meta = content.get(METADATA, {})
        if group:  # ezc3d reads a nameless group for an unused group id: keep the id, write no record
            records.append(_record(-index, group, bool(meta.get("IS_LOCKED")), b"", meta.get("DESCRIPTION", ""), lost))
        for name in (n for n in content if n != METADATA):
            records.append(_parameter_record(index, group, name, content[name], lost))
    body = b"".join(records) + bytes(1)  # a zero name length ends the section
    n_blocks = -(-(len(body) + SECTION_HEADER_BYTES) // BLOCK_BYTES)
    if n_blocks > MAX_PARAMETER_BLOCKS:
        raise ValueError(f"the parameters need {n_blocks} blocks; a C3D parameter section holds {MAX_PARAMETER_BLOCKS}")
    return _pad(bytes([FIRST_RECORD, SIGNATURE, n_blocks, PROCESSOR_INTEL]) + body)


def _parameter_record(index: int, group: str, name: str, p: dict, lost: list[str]) -> bytes:
    kind = int(p["type"])
    dims, data = _encode_value(kind, p["value"], f"{group}:{name}")
    content = struct.pack("<bB", kind, len(dims)) + bytes(dims) + data
    return _record(index, name, bool(p.get("is_locked", False)), content, p.get("description", ""), lost)


def _record(index: int, name: str, locked: bool, content: bytes, description: str, lost: list[str]) -> bytes:
    """A group (negative ``index``) or parameter record: name, offset to the next record, content, description."""
    raw = _encode_text(name)
    if not 0 < len(raw) <= MAX_TEXT:
        raise ValueError(f"C3D names have 1 to {MAX_TEXT} bytes, got {name!r}")
    desc = _encode_text(description)
    if len(desc) > MAX_TEXT:
        lost.append(f"the description of {name} is cut to {MAX_TEXT} bytes")
        desc = desc[:MAX_TEXT]
    tail = content + bytes([len(desc)]) + desc
    if WORD_BYTES + len(tail) > MAX_RECORD_BYTES:
        raise ValueError(f"{name} holds {len(content)} bytes: more than a C3D parameter record can")
    head = struct.pack("<bb", -len(raw) if locked else len(raw), index) + raw
    return head + struct.pack("<H", WORD_BYTES + len(tail)) + tail


def _encode_text(text: str) -> bytes:
    return str(text).encode(_TEXT_ENCODING, errors="surrogateescape")


def _encode_value(kind: int, value, what: str) -> tuple[list[int], bytes]:
    """C3D dimensions and value bytes of a parameter."""
    if kind == TYPE_CHAR:
        return _encode_strings([str(v) for v in value], what)
    if kind not in _NUMERIC:
        raise ValueError(f"{what} has the unknown type {kind}")
    array = np.asarray(value)
    dims = list(array.shape) if array.ndim else [1]
    _check_dimensions(dims, what)
    flat = array.ravel(order="F")
    if kind == TYPE_FLOAT:
        return dims, flat.astype(_F4).tobytes()
    return dims, _integers(flat, kind, what).tobytes()


def _integers(flat: np.ndarray, kind: int, what: str) -> np.ndarray:
    """BYTE/INT values as signed bytes/words; unsigned values up to 255/65535 are accepted (and wrap)."""
    dtype = _NUMERIC[kind]
    low, high = (INT8_MIN, U8_MAX) if kind == TYPE_BYTE else (INT16_MIN, U16_MAX)
    ints = np.asarray(flat, dtype=np.int64)
    if ints.size and (ints.min() < low or ints.max() > high):
        raise ValueError(f"{what} holds values outside {low}..{high}")
    return (ints & ((1 << (8 * dtype.itemsize)) - 1)).astype(dtype.str.replace("i", "u")).view(dtype)


def _encode_strings(strings: list[str], what: str) -> tuple[list[int], bytes]:
    """CHAR dimensions [length, count...] and the space-padded strings (ezc3d trims trailing spaces)."""
    raw = [_encode_text(s) for s in strings]
    length = max([len(r) for r in raw] + [1])  # one column at least: ezc3d reads 0-wide strings as none
    if not raw:
        return [0], b""
    dims = [length] if len(raw) == 1 else [length] + _count_dimensions(len(raw), what)
    _check_dimensions(dims, what)
    return dims, b"".join(r.ljust(length, b" ") for r in raw)


def _count_dimensions(count: int, what: str) -> list[int]:
    """Dimensions (each at most 255) whose product is ``count``."""
    if count <= MAX_DIMENSION:
        return [count]
    for a in range(MAX_DIMENSION, 1, -1):
        if count % a == 0 and count // a <= MAX_DIMENSION:
            return [a, count // a]
    raise ValueError(f"{what} holds {count} strings, which do not fit two C3D dimensions of at most 255")


def _check_dimensions(dims: list[int], what: str) -> None:
    if len(dims) > MAX_DIMENSION or any(d > MAX_DIMENSION for d in dims):
        raise ValueError(f"{what} has dimensions {dims}: C3D dimensions are at most {MAX_DIMENSION}")
