"""A C3D file as its bytes lay it out: what precedes the data, the frames of words, the tail.

The reader of values is ezc3d (:mod:`bstcodec.c3d`); this module reads what
ezc3d does not report, so that a writer can give the source's bytes back:

* the header block (word 1: parameter block and signature; word 2: points;
  word 3: analog words per frame; words 4 and 5: first and last frame; words
  7-8: POINT:SCALE as a float; word 9: data start block);
* the processor type (byte 4 of the parameter section): 84 Intel
  (little-endian words, IEEE floats), 85 DEC (little-endian words, DEC
  floats), 86 SGI/MIPS (big-endian words, IEEE floats);
* the data section, from block ``data start`` on: per frame, 4 words per point
  (x, y, z, the residual/camera word) then the analog words; 16-bit integers
  when the header's scale is positive, 32-bit floats otherwise;
* the tail: every byte after the last whole frame (block padding, a frame cut
  short, anything appended).

A DEC float is an IEEE float32 four times too large with its two 16-bit
halves swapped. ezc3d refuses MIPS files; :func:`intel_image` turns one into
the Intel file ezc3d reads as the same values.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

#: Bytes per C3D block.
BLOCK_BYTES = 512
#: Processor types (byte 4 of the parameter section).
PROCESSOR_INTEL, PROCESSOR_DEC, PROCESSOR_MIPS = 84, 85, 86
PROCESSORS = (PROCESSOR_INTEL, PROCESSOR_DEC, PROCESSOR_MIPS)
#: Words per point and frame: x, y, z, and the residual/camera word.
POINT_WORDS = 4
#: Header words (0-based) that hold floats: POINT:SCALE, the frame rate, the 18 event times.
HEADER_FLOATS = (6, 10, *range(152, 188, 2))
#: Header bytes kept as bytes (no word order): the first word (block, signature), word 152
#: (Intel and MIPS sample files agree on its bytes), the event display flags and the event labels.
HEADER_BYTE_RANGES = ((0, 2), (302, 304), (376, 394), (396, 468))
#: Bytes before the first parameter record.
SECTION_HEADER_BYTES = 4
#: Parameter types (bytes per value; -1 characters).
TYPE_CHAR, TYPE_BYTE, TYPE_INT, TYPE_FLOAT = -1, 1, 2, 4
#: A DEC float is four times the IEEE value it stands for.
DEC_FACTOR = 4
_HALF = 16
_LOW16 = 0xFFFF


@dataclass
class RawC3D:
    """The byte layout of a C3D file (``data`` is the whole file)."""

    data: bytes
    processor: int
    integer: bool
    data_offset: int
    n_points: int
    analog_words: int
    n_frames: int

    @property
    def word_bytes(self) -> int:
        return 2 if self.integer else 4

    @property
    def frame_words(self) -> int:
        return POINT_WORDS * self.n_points + self.analog_words

    @property
    def data_end(self) -> int:
        return self.data_offset + self.n_frames * self.frame_words * self.word_bytes

    @property
    def prefix(self) -> bytes:
        """Every byte before the data section (header, parameter section, anything between)."""
        return self.data[: self.data_offset]

    @property
    def tail(self) -> bytes:
        """Every byte after the last whole frame."""
        return self.data[self.data_end :]

    def words(self) -> np.ndarray:
        """(F, W) data words as unsigned integers (uint16 or uint32), in the file's byte order read."""
        dtype = word_dtype(self.processor, self.integer)
        count = self.n_frames * self.frame_words
        words = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.data_offset)
        return words.astype(dtype.newbyteorder("=")).reshape(self.n_frames, self.frame_words)


def word_dtype(processor: int, integer: bool) -> np.dtype:
    """The dtype of a data word as stored: u2 or u4, big-endian for MIPS."""
    return np.dtype((">" if processor == PROCESSOR_MIPS else "<") + ("u2" if integer else "u4"))


def parse(data: bytes, what: str = "C3D file") -> RawC3D:
    """The layout of a C3D file's bytes (the frames present: fewer than declared when it is cut short).

    Raises
    ------
    InputError
        When there is no C3D header, no parameter section or an unknown processor type.
    """
    if len(data) < BLOCK_BYTES or data[0] < 1 or (data[0] - 1) * BLOCK_BYTES + SECTION_HEADER_BYTES > len(data):
        raise InputError(f"{what}: no C3D header and parameter section")
    processor = data[(data[0] - 1) * BLOCK_BYTES + 3]
    if processor not in PROCESSORS:
        raise InputError(f"{what}: unknown C3D processor type {processor}")
    order = ">" if processor == PROCESSOR_MIPS else "<"
    words = struct.unpack_from(order + "9H", data, 0)
    n_points, analog_words, first, last, data_start = words[1], words[2], words[3], words[4], words[8]
    integer = header_float(data, 2 * HEADER_FLOATS[0], processor) >= 0
    offset = max(data_start - 1, 0) * BLOCK_BYTES
    raw = RawC3D(data, processor, integer, offset, n_points, analog_words, 0)
    frame_bytes = raw.frame_words * raw.word_bytes
    present = max(len(data) - offset, 0) // frame_bytes if frame_bytes else 0
    raw.n_frames = max(min(last - first + 1, present), 0)
    return raw


def header_float(data: bytes, at: int, processor: int) -> float:
    """The float at byte ``at`` of a header, in the file's processor format."""
    word = np.frombuffer(data, dtype=word_dtype(processor, False), count=1, offset=at)
    return float(words_to_float32(word.astype(np.uint32), processor)[0])


def words_to_float32(words: np.ndarray, processor: int) -> np.ndarray:
    """float32 values of 32-bit words (as read, :func:`word_dtype` order), as a C3D reader converts them."""
    words = np.asarray(words, dtype=np.uint32)
    if processor != PROCESSOR_DEC:
        return words.view(np.float32)
    swapped = ((words & _LOW16) << _HALF) | (words >> _HALF)
    with np.errstate(under="ignore"):
        return swapped.view(np.float32) / np.float32(DEC_FACTOR)


def float32_to_words(values: np.ndarray, processor: int) -> np.ndarray:
    """The 32-bit words (uint32) a writer stores for float32 values (DEC: the canonical DEC float)."""
    values = np.asarray(values, dtype=np.float32)
    if processor != PROCESSOR_DEC:
        return values.view(np.uint32).copy()
    with np.errstate(over="ignore"):
        bits = (values * np.float32(DEC_FACTOR)).view(np.uint32)
    return ((bits & _LOW16) << _HALF) | (bits >> _HALF)


def words_bytes(words: np.ndarray, processor: int, integer: bool) -> bytes:
    """Data words as the file stores them."""
    return np.ascontiguousarray(words).astype(word_dtype(processor, integer)).tobytes()


# --------------------------------------------------------------------------- MIPS


def intel_image(raw: RawC3D) -> bytes:
    """The Intel-processor file holding the same values as a MIPS file (what ezc3d reads for it).

    Header words, parameter record offsets and numeric values, and data words
    change byte order; names, descriptions, text values and bytes stay.
    """
    data = raw.data
    out = bytearray(data)
    _swap_header(out)
    start = (data[0] - 1) * BLOCK_BYTES
    out[start + 3] = PROCESSOR_INTEL
    end = min(start + max(data[start + 2], 1) * BLOCK_BYTES, len(data))
    _swap_parameters(out, start, end)
    count = raw.n_frames * raw.frame_words * raw.word_bytes
    chunk = np.frombuffer(data, dtype=np.uint8, count=count, offset=raw.data_offset)
    out[raw.data_offset : raw.data_offset + count] = chunk.reshape(-1, raw.word_bytes)[:, ::-1].tobytes()
    return bytes(out)


def _swap_header(out: bytearray) -> None:
    keep = np.zeros(BLOCK_BYTES, dtype=bool)
    for a, b in HEADER_BYTE_RANGES:
        keep[a:b] = True
    floats = set(HEADER_FLOATS)
    word = 0
    while word < BLOCK_BYTES // 2:
        at = 2 * word
        width = 4 if word in floats else 2
        if not keep[at]:
            out[at : at + width] = out[at : at + width][::-1]
        word += width // 2


def _swap_parameters(out: bytearray, start: int, end: int) -> None:
    """Byte-swap the offsets and numeric values of the records in out[start:end], walking the MIPS offsets."""
    at = start + SECTION_HEADER_BYTES
    while at + 2 <= end:
        length = struct.unpack_from("b", out, at)[0]
        group = struct.unpack_from("b", out, at + 1)[0]
        if length == 0:
            return
        link = at + 2 + abs(length)
        if link + 2 > end:
            return
        step = struct.unpack_from(">H", out, link)[0]
        if link + step > end:  # an offset out of the section (one sample file's last): the last record
            step = 0
        struct.pack_into("<H", out, link, step)
        if group > 0 and link + 4 <= end:
            kind, n_dims = struct.unpack_from("bB", out, link + 2)
            first = link + 4 + n_dims
            dims = out[link + 4 : first]
            width = abs(kind) if kind in (TYPE_INT, TYPE_FLOAT) else 1
            size = width * int(np.prod(list(dims), dtype=np.int64)) if n_dims else width
            if width > 1 and first + size <= end:
                values = np.frombuffer(bytes(out[first : first + size]), dtype=np.uint8).reshape(-1, width)
                out[first : first + size] = values[:, ::-1].tobytes()
        if step == 0:
            return
        at = link + step
