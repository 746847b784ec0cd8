"""The ``.bst`` container: signature, typed chunks, end chunk with the file's CRC-32.

Layout (see ``spec/bst-format.md`` §2)::

    signature  8 bytes  89 42 53 54 0D 0A 1A 0A
    chunk*     1-letter type | varint length | payload
    BEND       "E" | 04 | u32 CRC-32 of every byte before it

Each chunk type has a 4-letter name (``HEAD``, ``LABL``, ...), which the code and ``bstc info`` use,
and a letter the file stores (:data:`LETTERS`). An upper-case letter is critical (a reader that does
not know it must refuse the file), a lower-case one ancillary (may be skipped). The first chunk is
``HEAD``, the last ``BEND``. Files of major 7 store the 4-letter name instead of the letter
(:data:`FRAMING_NAMES`); files of majors 2 to 6 frame each chunk as ``u32 length | name | payload |
u32 CRC-32(name + payload)`` (:data:`LEGACY_OVERHEAD`). A reader tells the three apart by the bytes
after the signature.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from ..errors import FormatError, IntegrityError
from .binary import ByteReader, ByteWriter

SIGNATURE = b"\x89BST\r\n\x1a\n"
#: Largest payload a chunk may declare (2**31 - 1, as in PNG).
MAX_CHUNK_PAYLOAD = 2**31 - 1
#: Bytes of a chunk type's name (majors 2 to 7 store it).
TYPE_BYTES = 4
HEAD = "HEAD"
END = "BEND"
#: The letter each chunk type is stored as from 8.0 on (spec §2): the case of its name's first letter.
LETTERS = {
    HEAD: "H",
    "LABL": "L",
    "MODL": "M",
    "MASK": "K",
    "SHAP": "S",
    "COEF": "C",
    "COPY": "D",
    "PARM": "P",
    "ANLG": "A",
    "PMET": "R",
    "evnt": "v",
    "CLAY": "O",
    "EXAC": "X",
    "FILE": "F",
    "stat": "s",
    END: "E",
}
NAMES = {letter: name for name, letter in LETTERS.items()}
#: The framings, each named by the first major that uses it: a CRC per chunk (majors 2 to 6), the
#: 4-letter name and a varint length (7), the letter and a varint length (8 on).
FRAMING_LEGACY = 2
FRAMING_NAMES = 7
FRAMING_LETTERS = 8
#: BEND's payload: the CRC-32 of the file before it.
END_PAYLOAD = 4
#: Bytes of framing around each payload in majors 2 to 6: length, type, CRC.
LEGACY_OVERHEAD = 12
_CRC = struct.Struct("<I")


@dataclass(frozen=True)
class Chunk:
    """One chunk: its type, payload, the file offset of its payload, of its first byte, and its bytes in the file."""

    type: str
    payload: bytes
    offset: int = 0
    start: int = 0
    framed: int = 0
    #: The file's framing (FRAMING_LEGACY, FRAMING_NAMES or FRAMING_LETTERS).
    framing: int = FRAMING_LETTERS

    @property
    def critical(self) -> bool:
        return is_critical(self.type)

    @property
    def legacy(self) -> bool:
        """Framed as in majors 2 to 6 (a CRC per chunk)."""
        return self.framing == FRAMING_LEGACY

    def reader(self) -> ByteReader:
        """A reader of the payload whose errors name this chunk and its offsets in the file."""
        return ByteReader(self.payload, self.offset, self.type)


def is_critical(chunk_type: str) -> bool:
    """A chunk is critical when the first letter of its type is upper case."""
    return chunk_type[0].isupper()


def letter_of(chunk_type: str) -> bytes:
    """The byte a chunk type is stored as: its letter (:data:`LETTERS`), or a type given as one letter
    (a chunk this encoder does not know, for tests)."""
    raw = LETTERS.get(chunk_type, chunk_type).encode("ascii")
    if len(raw) != 1 or not raw.isalpha():
        raise ValueError(f"chunk type must be a known name or one ASCII letter, got {chunk_type!r}")
    return raw


def frame(chunk_type: str, payload: bytes) -> bytes:
    """Return one framed chunk: its type's letter, the payload's length and the payload."""
    raw = letter_of(chunk_type)
    if len(payload) > MAX_CHUNK_PAYLOAD:
        raise ValueError("chunk payload too large")
    w = ByteWriter()
    w.raw(raw)
    w.varint(len(payload))
    return w.getvalue() + payload


#: The BEND chunk's type and length, and its bytes with the CRC.
_END_HEADER = frame(END, bytes(END_PAYLOAD))[:-END_PAYLOAD]
END_BYTES = len(_END_HEADER) + END_PAYLOAD


def assemble(chunks: Iterable[tuple[str, bytes]]) -> bytes:
    """Return a whole file: signature, the given chunks, end chunk with the CRC of all before it."""
    parts = [SIGNATURE]
    parts.extend(frame(t, p) for t, p in chunks)
    parts.append(_END_HEADER)
    body = b"".join(parts)
    return body + _CRC.pack(zlib.crc32(body))


def iter_chunks(data: bytes | memoryview, *, verify_crc: bool = True) -> Iterator[Chunk]:
    """Yield every chunk of a file up to and including ``BEND``, once the file's CRC is checked.

    Raises :class:`FormatError` for a bad signature, a truncated or oversized
    chunk, a non-letter type, a chunk after the end or a missing end, and
    :class:`IntegrityError` for a CRC mismatch.
    """
    view = _signed(data)
    framing = _framing(view)
    if framing == FRAMING_LEGACY:
        yield from _legacy_chunks(view, verify_crc)
        return
    chunks = [
        Chunk(t, bytes(view[start : start + n]), start, pos, start + n - pos, framing)
        for t, pos, start, n in _frames(view, framing)
    ]
    end = chunks[-1]
    (crc,) = _CRC.unpack(end.payload)
    if verify_crc and zlib.crc32(view[: end.offset]) != crc:
        raise IntegrityError("CRC-32 mismatch: the file is damaged", offset=end.offset, chunk=END)
    yield from chunks


def _signed(data: bytes | memoryview) -> memoryview:
    """``data`` as a view, once its signature is checked."""
    view = memoryview(data)
    if len(view) < len(SIGNATURE) or bytes(view[: len(SIGNATURE)]) != SIGNATURE:
        raise FormatError(_signature_problem(bytes(view[:16])), offset=0)
    return view


def _framing(view: memoryview) -> int:
    """How a file frames its chunks, from the 4 bytes after the signature: ``HEAD`` in a file of
    major 7; in one of majors 2 to 6 the HEAD payload's u32 length, under 2**16 (its last two bytes
    0); else the letters of 8.0 on (``H``, a varint length, then HEAD's major, never 0)."""
    at = len(SIGNATURE)
    lead = bytes(view[at : at + TYPE_BYTES])
    if lead == HEAD.encode():
        return FRAMING_NAMES
    return FRAMING_LEGACY if lead[2:] == b"\0\0" else FRAMING_LETTERS


def _frames(view: memoryview, framing: int = FRAMING_LETTERS) -> Iterator[tuple[str, int, int, int]]:
    """(type, first byte, payload offset, payload length) of each chunk of a file framed with letters or
    (FRAMING_NAMES) names and varint lengths, checked one by one up to the end chunk (not its CRC)."""
    pos = len(SIGNATURE)
    width = 1 if framing == FRAMING_LETTERS else TYPE_BYTES
    index = 0
    while True:
        if pos == len(view):
            raise FormatError("file ends without a BEND chunk (truncated?)", offset=pos)
        if len(view) - pos <= width:
            raise FormatError(f"truncated chunk header ({len(view) - pos} bytes left)", offset=pos)
        raw_type = bytes(view[pos : pos + width])
        if not raw_type.isalpha() or not raw_type.isascii():
            raise FormatError(f"chunk {index} has an invalid type {raw_type!r}", offset=pos)
        chunk_type = raw_type.decode("ascii")
        if framing == FRAMING_LETTERS:
            chunk_type = NAMES.get(chunk_type, chunk_type)
        r = ByteReader(view[pos + width : pos + width + 9], pos + width, chunk_type)
        length = r.varint("chunk length", MAX_CHUNK_PAYLOAD)
        start = r.offset
        if length > len(view) - start:
            message = f"chunk declares {length} payload bytes but only {len(view) - start} remain"
            raise FormatError(message, offset=pos, chunk=chunk_type)
        if chunk_type == END:
            if length != END_PAYLOAD:
                raise FormatError(f"BEND chunk must hold the {END_PAYLOAD}-byte CRC-32", offset=start, chunk=END)
            if start + length != len(view):
                raise FormatError(f"{len(view) - start - length} bytes after the BEND chunk", offset=start + length)
        yield chunk_type, pos, start, length
        if chunk_type == END:
            return
        pos = start + length
        index += 1


def _legacy_chunks(view: memoryview, verify_crc: bool) -> Iterator[Chunk]:
    """The chunks of a file of majors 2 to 6 (u32 length, type, payload, CRC-32 of type and payload)."""
    pos = len(SIGNATURE)
    index = 0
    while True:
        if len(view) - pos < LEGACY_OVERHEAD:
            if pos == len(view):
                raise FormatError("file ends without a BEND chunk (truncated?)", offset=pos)
            raise FormatError(f"truncated chunk header ({len(view) - pos} bytes left)", offset=pos)
        (length,) = _CRC.unpack_from(view, pos)
        raw_type = bytes(view[pos + 4 : pos + 8])
        if not raw_type.isalpha() or not raw_type.isascii():
            raise FormatError(f"chunk {index} has an invalid type {raw_type!r}", offset=pos + 4)
        chunk_type = raw_type.decode("ascii")
        if length > MAX_CHUNK_PAYLOAD or length > len(view) - pos - LEGACY_OVERHEAD:
            raise FormatError(
                f"chunk declares {length} payload bytes but only {len(view) - pos - LEGACY_OVERHEAD} remain",
                offset=pos,
                chunk=chunk_type,
            )
        start = pos + 8
        payload = bytes(view[start : start + length])
        (crc,) = _CRC.unpack_from(view, start + length)
        if verify_crc and zlib.crc32(raw_type + payload) != crc:
            raise IntegrityError("CRC-32 mismatch: the chunk is damaged", offset=pos, chunk=chunk_type)
        yield Chunk(chunk_type, payload, start, pos, length + LEGACY_OVERHEAD, FRAMING_LEGACY)
        pos = start + length + 4
        index += 1
        if chunk_type == END:
            if length:
                raise FormatError("BEND chunk must be empty", offset=start, chunk=END)
            if pos != len(view):
                raise FormatError(f"{len(view) - pos} bytes after the BEND chunk", offset=pos)
            return


def leading_types(data: bytes, count: int) -> list[str]:
    """The types of the first ``count`` chunks, read no further than them and their CRCs not checked
    ([] when the file is not sound that far)."""
    try:
        view = _signed(data)
        framing = _framing(view)
        if framing == FRAMING_LEGACY:
            chunks = (c.type for c in _legacy_chunks(view, False))
        else:
            chunks = (f[0] for f in _frames(view, framing))
        return [next(chunks) for _ in range(count)]
    except (FormatError, StopIteration):
        return []


def _signature_problem(head: bytes) -> str:
    if not head:
        return "empty file: not a .bst file"
    if len(head) >= 2 and head[1] == 0x50:
        return "not a .bst file (this looks like a C3D file; use it as encoder input)"
    if head[: len(SIGNATURE)] == SIGNATURE[: len(head)]:
        return "truncated .bst file (shorter than its signature)"
    return "not a .bst file (bad signature)"
