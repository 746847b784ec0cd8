"""``FILE``: a stored file, the source file itself, LZMA2-coded (``spec/bst-format.md`` §19, 6.0).

A lossless encode of a C3D writes one when it is smaller than the model's file: a recording too
short for the bilinear model to pay for its chunks (the two frames of ``formats/FP_Type3.c3d``) is
then no larger than ``xz -9e`` of its source, as a zstd raw block or a FLAC verbatim subframe bounds
those formats' worst case. The values are the C3D's: a decoder reads the bytes it unpacks as a C3D.

A stored file is ``HEAD``, ``FILE``, ancillary chunks, ``BEND``: its ``HEAD`` says what the C3D holds
(frames, markers, rate, first frame, units) without unpacking it.
"""

from __future__ import annotations

import numpy as np

from ..errors import FormatError
from . import container
from .binary import ByteWriter, byte_planes, compress, from_byte_planes, pack, unpack
from .bitstream import head_payload, read_head
from .values import Header

STORED = "FILE"
#: The first format major that holds FILE.
STORED_MAJOR = 6
#: The data section of the packed file: as it is, or its words as byte planes.
FILTER_NONE, FILTER_PLANES = 0, 1
FILTERS = (FILTER_NONE, FILTER_PLANES)
#: Word sizes of a byte-plane data section (C3D integer and float words).
PLANE_WORD_BYTES = (2, 4)
#: Largest stored file.
MAX_SOURCE_BYTES = (1 << 31) - 1
#: An encoder tries a stored file when zstd -3 of the source, times this, is below the model's file
#: (LZMA2 is rarely half zstd -3's size; the model's file is far smaller on any recording it pays on).
SCREEN_FACTOR = 0.5
SCREEN_LEVEL = 3


def worth_trying(source: bytes, model_bytes: int) -> bool:
    """True when a stored file of ``source`` might be smaller than a model's file of ``model_bytes``."""
    return len(source) <= MAX_SOURCE_BYTES and len(compress(source, SCREEN_LEVEL)) * SCREEN_FACTOR < model_bytes


def payload(
    source: bytes, prefix_bytes: int, word_bytes: int, n_words: int, filters: tuple[int, ...] = FILTERS
) -> bytes:
    """The smallest ``FILE`` payload of ``source`` (of those with ``filters``), whose data section is
    ``n_words`` words of ``word_bytes`` bytes after its first ``prefix_bytes`` bytes."""
    candidates = []
    if FILTER_NONE in filters:
        plain = ByteWriter()
        plain.u8(FILTER_NONE)
        pack(plain, source, tuned=True)
        candidates.append(plain.getvalue())
    end = prefix_bytes + word_bytes * n_words
    if FILTER_PLANES in filters and n_words and word_bytes in PLANE_WORD_BYTES and end <= len(source):
        w = ByteWriter()
        w.u8(FILTER_PLANES)
        w.varint(prefix_bytes)
        w.u8(word_bytes)
        w.varint(n_words)
        words = np.frombuffer(source, dtype=f"<u{word_bytes}", count=n_words, offset=prefix_bytes)
        pack(w, source[:prefix_bytes] + byte_planes(words) + source[end:], tuned=True)
        candidates.append(w.getvalue())
    return min(candidates, key=len)


def file(header: Header, chunk: bytes) -> bytes:
    """A whole stored file: ``HEAD`` of ``header``, ``FILE`` holding ``chunk``, ``BEND``."""
    return container.assemble([(container.HEAD, head_payload(header)), (STORED, chunk)])


def read(chunk: container.Chunk) -> bytes:
    """The source bytes a ``FILE`` chunk holds."""
    r = chunk.reader()
    kind = r.u8("FILE filter")
    if kind == FILTER_NONE:
        source = unpack(r, MAX_SOURCE_BYTES, "stored file")
    elif kind == FILTER_PLANES:
        prefix_bytes = r.varint("prefix bytes", MAX_SOURCE_BYTES)
        word_bytes = r.u8("word bytes")
        if word_bytes not in PLANE_WORD_BYTES:
            raise r.error(f"word size {word_bytes} is not 2 or 4")
        n_words = r.varint("data words", MAX_SOURCE_BYTES)
        source = unpack(r, MAX_SOURCE_BYTES, "stored file")
        end = prefix_bytes + word_bytes * n_words
        if end > len(source):
            raise r.error(f"a data section of {n_words} words after {prefix_bytes} bytes exceeds {len(source)} bytes")
        words = from_byte_planes(source[prefix_bytes:end], np.dtype(f"<u{word_bytes}"), n_words)
        source = source[:prefix_bytes] + words.tobytes() + source[end:]
    else:
        raise r.error(f"unknown FILE filter {kind}")
    r.expect_end("FILE chunk")
    return source


def is_stored(data: bytes) -> bool:
    """True when ``data`` looks like a stored file (its second chunk is FILE); :func:`open_file` checks it."""
    return container.leading_types(data, 2) == [container.HEAD, STORED]


def open_file(data: bytes) -> tuple[Header, bytes, list[container.Chunk]]:
    """(HEAD, the source bytes, every chunk) of a stored file."""
    chunks = list(container.iter_chunks(data))
    if len(chunks) < 3 or chunks[0].type != container.HEAD or chunks[1].type != STORED:
        raise FormatError("a stored file is HEAD, FILE, ancillary chunks, BEND")
    header = read_head(chunks[0])
    if header.format_major < STORED_MAJOR:
        raise FormatError(f"a file of format {header.format_major}.x cannot hold FILE", chunk=STORED)
    critical = next((c for c in chunks[2:-1] if c.critical), None)
    if critical is not None:
        raise FormatError(f"a stored file cannot hold {critical.type}", offset=critical.start, chunk=critical.type)
    return header, read(chunks[1]), chunks
