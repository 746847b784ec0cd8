"""Little-endian primitives with bounds checks, for building and parsing payloads.

Every read is checked against the bytes that remain, so a declared length can
never make the reader allocate or read beyond its input.
"""

from __future__ import annotations

import lzma
import math
import struct

import numpy as np
import zstandard

from ..errors import FormatError

#: No zstd frame this format writes expands more than this (zero runs reach about 2**15).
ZSTD_MAX_RATIO = 1 << 16
#: A varint (unsigned LEB128) has at most this many bytes (values < 2**63).
VARINT_MAX_BYTES = 9
_VARINT_PAYLOAD_BITS = 7
#: Every varint is below this (63 bits).
VARINT_LIMIT = 1 << (_VARINT_PAYLOAD_BITS * VARINT_MAX_BYTES)
_VARINT_CONTINUE = 0x80
#: The fixed-width little-endian fields.
_U16, _U32, _I64, _F32, _F64 = (struct.Struct(f) for f in ("<H", "<I", "<q", "<f", "<d"))


class ByteWriter:
    """Accumulates a little-endian payload."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def u8(self, value: int) -> None:
        self._parts.append(struct.pack("<B", value))

    def u16(self, value: int) -> None:
        self._parts.append(struct.pack("<H", value))

    def u32(self, value: int) -> None:
        self._parts.append(struct.pack("<I", value))

    def i64(self, value: int) -> None:
        self._parts.append(struct.pack("<q", value))

    def f32(self, value: float) -> None:
        """Append ``value``, which must be a float32 exactly."""
        packed = _F32.pack(value)
        if _F32.unpack(packed)[0] != value:
            raise ValueError(f"{value!r} is not a float32")
        self._parts.append(packed)

    def f64(self, value: float) -> None:
        self._parts.append(struct.pack("<d", value))

    def varint(self, value: int) -> None:
        """Append an unsigned LEB128 integer."""
        if value < 0 or value >= VARINT_LIMIT:
            raise ValueError(f"varint out of range: {value}")
        out = bytearray()
        while True:
            byte = value & 0x7F
            value >>= _VARINT_PAYLOAD_BITS
            if value:
                out.append(byte | _VARINT_CONTINUE)
            else:
                out.append(byte)
                break
        self._parts.append(bytes(out))

    def text(self, value: str) -> None:
        """Append a UTF-8 string prefixed by its varint byte length."""
        data = value.encode("utf-8")
        self.varint(len(data))
        self.raw(data)

    def raw(self, data: bytes) -> None:
        self._parts.append(bytes(data))

    def getvalue(self) -> bytes:
        return b"".join(self._parts)


class ByteReader:
    """Reads a payload, raising :class:`FormatError` with the absolute offset.

    Parameters
    ----------
    data
        The payload.
    offset
        Absolute file offset of ``data[0]``, for error messages.
    chunk
        Chunk type being read, for error messages.
    """

    def __init__(self, data: bytes | memoryview, offset: int = 0, chunk: str | None = None):
        self._data = memoryview(data)
        self._pos = 0
        self.base = offset
        self.chunk = chunk

    @property
    def offset(self) -> int:
        """Absolute file offset of the next byte."""
        return self.base + self._pos

    def remaining(self) -> int:
        return len(self._data) - self._pos

    def error(self, message: str) -> FormatError:
        """Return a :class:`FormatError` located at the current position."""
        return FormatError(message, offset=self.offset, chunk=self.chunk)

    def take(self, n: int, what: str = "data") -> memoryview:
        """Return the next ``n`` bytes."""
        if n < 0 or n > self.remaining():
            raise self.error(f"{what} needs {n} bytes but only {self.remaining()} remain")
        view = self._data[self._pos : self._pos + n]
        self._pos += n
        return view

    def _unpack(self, fmt: struct.Struct, what: str):
        return fmt.unpack(self.take(fmt.size, what))[0]

    def u8(self, what: str = "u8") -> int:
        if self._pos >= len(self._data):
            raise self.error(f"{what} needs 1 bytes but only 0 remain")
        self._pos += 1
        return self._data[self._pos - 1]

    def u16(self, what: str = "u16") -> int:
        return self._unpack(_U16, what)

    def u32(self, what: str = "u32") -> int:
        return self._unpack(_U32, what)

    def i64(self, what: str = "i64") -> int:
        return self._unpack(_I64, what)

    def f64(self, what: str = "f64") -> float:
        return self._unpack(_F64, what)

    def f32(self, what: str = "f32") -> float:
        return self._unpack(_F32, what)

    def finite(self, what: str, *, positive: bool = False, single: bool = False) -> float:
        """Read an f64 (an f32 when ``single``) that must be finite (and > 0 when ``positive``)."""
        value = self.f32(what) if single else self.f64(what)
        if not math.isfinite(value) or (positive and value <= 0):
            raise self.error(f"{what} must be {'positive and ' if positive else ''}finite, got {value!r}")
        return value

    def varint(self, what: str = "varint", limit: int | None = None) -> int:
        """Read an unsigned LEB128 integer, optionally no larger than ``limit``."""
        start, data, pos = self.offset, self._data, self._pos
        end = min(len(data), pos + VARINT_MAX_BYTES)
        value = shift = 0
        while pos < end:
            byte = data[pos]
            pos += 1
            value |= (byte & 0x7F) << shift
            if not byte & _VARINT_CONTINUE:
                if shift and byte == 0:
                    raise FormatError(f"{what}: non-minimal varint", offset=start, chunk=self.chunk)
                break
            shift += _VARINT_PAYLOAD_BITS
        else:
            if end == len(data) and pos - self._pos < VARINT_MAX_BYTES:
                self._pos = pos
                raise self.error(f"{what} needs 1 bytes but only 0 remain")
            raise FormatError(f"{what}: varint longer than {VARINT_MAX_BYTES} bytes", offset=start, chunk=self.chunk)
        self._pos = pos
        if limit is not None and value > limit:
            raise FormatError(f"{what} is {value}, above the limit {limit}", offset=start, chunk=self.chunk)
        return value

    def text(self, what: str = "text", limit: int = 1 << 16) -> str:
        """Read a varint-length-prefixed UTF-8 string."""
        n = self.varint(f"{what} length", limit)
        data = bytes(self.take(n, what))
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise self.error(f"{what} is not valid UTF-8") from exc

    def rest(self) -> memoryview:
        """Return every remaining byte."""
        return self.take(self.remaining())

    def expect_end(self, what: str = "payload") -> None:
        if self.remaining():
            raise self.error(f"{self.remaining()} unexpected bytes at the end of the {what}")


#: The zstd level of every frame this encoder writes (a reader accepts any level).
ZSTD_LEVEL = 19


def compress(blob: bytes, level: int = ZSTD_LEVEL) -> bytes:
    """One zstd frame of ``blob`` (what :func:`decompress_exact` reads)."""
    return zstandard.ZstdCompressor(level=level).compress(blob)


def decompress_exact(
    blob: bytes, size: int, what: str, *, offset: int | None = None, chunk: str | None = None
) -> bytes:
    """Decompress one zstd frame that must yield exactly ``size`` bytes, with nothing after it."""
    if size > ZSTD_MAX_RATIO * len(blob):
        raise FormatError(
            f"{what}: {size} bytes cannot come from {len(blob)} compressed bytes", offset=offset, chunk=chunk
        )
    try:
        declared = zstandard.frame_content_size(blob)
    except zstandard.ZstdError as exc:
        raise FormatError(f"{what} is not a zstd frame: {exc}", offset=offset, chunk=chunk) from exc
    if declared not in (size, zstandard.CONTENTSIZE_UNKNOWN):
        raise FormatError(
            f"{what}: the zstd frame declares {declared} bytes, expected {size}", offset=offset, chunk=chunk
        )
    try:
        out = zstandard.ZstdDecompressor().decompress(blob, max_output_size=size, allow_extra_data=False)
    except zstandard.ZstdError as exc:
        raise FormatError(f"{what} cannot be decompressed: {exc}", offset=offset, chunk=chunk) from exc
    if len(out) != size:
        raise FormatError(f"{what}: {len(out)} bytes, expected {size}", offset=offset, chunk=chunk)
    return out


# --------------------------------------------------------------------------- packed strings (§18)

#: Packed byte strings: stored, one zstd frame, one raw LZMA2 stream (dictionary LZMA_DICT bytes), or
#: (8.0) the text model's rANS stream (:mod:`bstcodec.coding.text`, at most text.MAX_BYTES bytes).
PACK_STORED, PACK_ZSTD, PACK_LZMA2, PACK_TEXT = 0, 1, 2, 3
LZMA_DICT = 1 << 23
#: The smallest dictionary liblzma takes.
LZMA_MIN_DICT = 1 << 12
#: An LZMA2 stream holds at most this many bytes per packed byte (plus one): a decoder's allocation bound.
LZMA_MAX_RATIO = 1 << 16
_LZMA_FILTERS = [{"id": lzma.FILTER_LZMA2, "dict_size": LZMA_DICT}]
#: The encoder's LZMA2 settings: xz -9e's; ``pack(..., tuned=True)`` tries these literal and
#: position contexts too (lc, pb; a stream's chunks carry them, so a decoder needs only the dictionary).
_LZMA_PRESET = 9 | lzma.PRESET_EXTREME
_LZMA_DEFAULT = ((3, 2),)
_LZMA_TUNED = ((3, 2), (3, 0), (0, 0), (4, 0))


def _lzma2(blob: bytes, lc: int, pb: int) -> bytes:
    """A raw LZMA2 stream of ``blob``, its dictionary the power of two that holds it (the same bytes as
    with LZMA_DICT, whose match finder liblzma allocates and clears in full: tens of MB a call, which
    ``tests/test_stream.py``'s memory bound caught)."""
    dictionary = min(LZMA_DICT, max(LZMA_MIN_DICT, 1 << max(len(blob) - 1, 0).bit_length()))
    filters = [{"id": lzma.FILTER_LZMA2, "preset": _LZMA_PRESET, "dict_size": dictionary, "lc": lc, "pb": pb}]
    return lzma.compress(blob, format=lzma.FORMAT_RAW, filters=filters)


def pack(w: ByteWriter, blob: bytes, *, tuned: bool = False, text: bool = False) -> None:
    """u8 method, varint size, varint packed length, packed bytes: the smallest of the methods
    (``tuned``: of several LZMA2 settings too; ``text``: the text model too, up to its length limit)."""
    from ..coding import text as text_model

    candidates = [(PACK_STORED, blob)]
    if blob:
        candidates.append((PACK_ZSTD, compress(blob)))
        candidates += [(PACK_LZMA2, _lzma2(blob, lc, pb)) for lc, pb in (_LZMA_TUNED if tuned else _LZMA_DEFAULT)]
    if blob and text and len(blob) <= text_model.MAX_BYTES:
        candidates.append((PACK_TEXT, text_model.encode(blob)))
    method, packed = min(candidates, key=lambda c: (len(c[1]), c[0]))
    w.u8(method)
    w.varint(len(blob))
    w.varint(len(packed))
    w.raw(packed)


def unpack(r: ByteReader, limit: int, what: str) -> bytes:
    """A packed string of at most ``limit`` bytes (what :func:`pack` writes)."""
    method = r.u8(f"{what} packing")
    size = r.varint(f"{what} size", limit)
    n = r.varint(f"{what} packed length", r.remaining())
    at = r.offset
    packed = bytes(r.take(n, what))
    if method == PACK_STORED:
        if n != size:
            raise r.error(f"{what}: stored length {n} is not its size {size}")
        return packed
    if method == PACK_ZSTD:
        return decompress_exact(packed, size, what, offset=at, chunk=r.chunk)
    if method == PACK_LZMA2:
        if size > (n + 1) * LZMA_MAX_RATIO:
            raise FormatError(f"{what}: {size} bytes from {n} packed", offset=at, chunk=r.chunk)
        d = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=_LZMA_FILTERS)
        try:
            out = d.decompress(packed, max_length=size)
        except lzma.LZMAError as exc:
            raise FormatError(f"{what} is not an LZMA2 stream: {exc}", offset=at, chunk=r.chunk) from exc
        if len(out) != size or not d.eof or d.unused_data:
            raise FormatError(f"{what}: the LZMA2 stream does not hold exactly {size} bytes", offset=at, chunk=r.chunk)
        return out
    if method == PACK_TEXT:
        from ..coding import text as text_model

        if size > text_model.MAX_BYTES:
            message = f"{what}: {size} bytes for the text model (at most {text_model.MAX_BYTES})"
            raise FormatError(message, offset=at, chunk=r.chunk)
        out = text_model.decode(packed, size)
        if out is None:
            message = f"{what}: the text model's stream does not hold exactly {size} bytes"
            raise FormatError(message, offset=at, chunk=r.chunk)
        return out
    raise r.error(f"unknown packing {method} of {what}")


def byte_planes(words: np.ndarray) -> bytes:
    """Words as byte planes, least significant byte first (each plane compresses on its own)."""
    b = np.ascontiguousarray(words).astype(words.dtype.newbyteorder("<")).view(np.uint8)
    return b.reshape(-1, words.dtype.itemsize).T.tobytes()


def from_byte_planes(blob: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    """The ``n`` words of ``dtype`` that :func:`byte_planes` wrote as ``blob``."""
    size = np.dtype(dtype).itemsize
    b = np.frombuffer(blob, dtype=np.uint8).reshape(size, n).T
    return np.ascontiguousarray(b).view(np.dtype(dtype).newbyteorder("<")).ravel().astype(dtype)
