"""The ``.bst`` container: signature, typed chunks with CRC-32, end chunk.

Layout (see ``spec/bst-format.md``)::

    signature  8 bytes  89 42 53 54 0D 0A 1A 0A
    chunk*     u32 length | 4-byte type | payload | u32 CRC-32(type + payload)

A type whose first letter is upper case is critical (a reader that does not know
it must refuse the file); lower case is ancillary (may be skipped). The first
chunk is ``HEAD``, the last ``BEND``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from ..errors import FormatError, IntegrityError
from .binary import ByteReader

SIGNATURE = b"\x89BST\r\n\x1a\n"
#: Bytes of framing around each payload: length, type, CRC.
CHUNK_OVERHEAD = 12
#: Largest payload a chunk may declare (2**31 - 1, as in PNG).
MAX_CHUNK_PAYLOAD = 2**31 - 1
TYPE_BYTES = 4
HEAD = "HEAD"
END = "BEND"


@dataclass(frozen=True)
class Chunk:
    """One chunk: its type, payload and the file offset of its payload."""

    type: str
    payload: bytes
    offset: int = 0

    @property
    def critical(self) -> bool:
        return is_critical(self.type)

    def reader(self) -> ByteReader:
        """A reader of the payload whose errors name this chunk and its offsets in the file."""
        return ByteReader(self.payload, self.offset, self.type)


def is_critical(chunk_type: str) -> bool:
    """A chunk is critical when the first letter of its type is upper case."""
    return chunk_type[0].isupper()


def _check_type(chunk_type: str) -> bytes:
    raw = chunk_type.encode("ascii")
    if len(raw) != TYPE_BYTES or not raw.isalpha():
        raise ValueError(f"chunk type must be 4 ASCII letters, got {chunk_type!r}")
    return raw


def frame(chunk_type: str, payload: bytes) -> bytes:
    """Return one framed chunk."""
    raw = _check_type(chunk_type)
    if len(payload) > MAX_CHUNK_PAYLOAD:
        raise ValueError("chunk payload too large")
    crc = zlib.crc32(raw + payload)
    return struct.pack("<I", len(payload)) + raw + payload + struct.pack("<I", crc)


def assemble(chunks: Iterable[tuple[str, bytes]]) -> bytes:
    """Return a whole file: signature, the given chunks, end chunk."""
    parts = [SIGNATURE]
    parts.extend(frame(t, p) for t, p in chunks)
    parts.append(frame(END, b""))
    return b"".join(parts)


def iter_chunks(data: bytes | memoryview, *, verify_crc: bool = True) -> Iterator[Chunk]:
    """Yield every chunk of a file up to and including ``BEND``.

    Raises :class:`FormatError` for a bad signature, a truncated or oversized
    chunk, a non-letter type, a chunk after the end or a missing end, and
    :class:`IntegrityError` for a CRC mismatch.
    """
    view = memoryview(data)
    if len(view) < len(SIGNATURE) or bytes(view[: len(SIGNATURE)]) != SIGNATURE:
        raise FormatError(_signature_problem(bytes(view[:16])), offset=0)
    pos = len(SIGNATURE)
    index = 0
    while True:
        if len(view) - pos < CHUNK_OVERHEAD:
            if pos == len(view):
                raise FormatError("file ends without a BEND chunk (truncated?)", offset=pos)
            raise FormatError(f"truncated chunk header ({len(view) - pos} bytes left)", offset=pos)
        (length,) = struct.unpack_from("<I", view, pos)
        raw_type = bytes(view[pos + 4 : pos + 8])
        if not raw_type.isalpha() or not raw_type.isascii():
            raise FormatError(f"chunk {index} has an invalid type {raw_type!r}", offset=pos + 4)
        chunk_type = raw_type.decode("ascii")
        if length > MAX_CHUNK_PAYLOAD or length > len(view) - pos - CHUNK_OVERHEAD:
            raise FormatError(
                f"chunk declares {length} payload bytes but only {len(view) - pos - CHUNK_OVERHEAD} remain",
                offset=pos,
                chunk=chunk_type,
            )
        start = pos + 8
        payload = bytes(view[start : start + length])
        (crc,) = struct.unpack_from("<I", view, start + length)
        if verify_crc and zlib.crc32(raw_type + payload) != crc:
            raise IntegrityError("CRC-32 mismatch: the chunk is damaged", offset=pos, chunk=chunk_type)
        yield Chunk(chunk_type, payload, start)
        pos = start + length + 4
        index += 1
        if chunk_type == END:
            if length:
                raise FormatError("BEND chunk must be empty", offset=start, chunk=END)
            if pos != len(view):
                raise FormatError(f"{len(view) - pos} bytes after the BEND chunk", offset=pos)
            return


def _signature_problem(head: bytes) -> str:
    if not head:
        return "empty file: not a .bst file"
    if len(head) >= 2 and head[1] == 0x50:
        return "not a .bst file (this looks like a C3D file; use it as encoder input)"
    if head[: len(SIGNATURE)] == SIGNATURE[: len(head)]:
        return "truncated .bst file (shorter than its signature)"
    return "not a .bst file (bad signature)"
