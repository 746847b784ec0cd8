"""Structure-aware mutations of ``.bst`` files that keep every CRC valid.

The CRC-32 of each chunk makes plain byte mutation useless beyond the
container parser: almost every mutant is refused with "CRC-32 mismatch". The
mutators here work *behind* the CRC:

* :func:`mutate_chunks` edits chunk payloads byte by byte (bit flips, integer
  overwrites, insertions, truncations...) and the chunk sequence (drop,
  duplicate, move, rename, insert chunks), then re-frames every chunk with a
  fresh CRC (:func:`bstcodec.format.container.assemble`);
* :func:`mutate_symbols` goes one level deeper: it re-encodes the rANS symbol
  blocks with hostile integer values (counts, table indices, lengths, levels),
  so that the payload parsers see a perfectly valid entropy-coded stream that
  declares absurd things.

Both draw their choices from a :class:`Choices` source: the libFuzzer input
(through ``atheris.FuzzedDataProvider``) in the harness, or a seeded
``random.Random`` in the tests and the CLI script.
"""

from __future__ import annotations

import random
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

import bstcodec
from bstcodec.coding.entropy import MAX_MAGNITUDE, N_TABLES, SymbolReader, SymbolWriter
from bstcodec.format import container
from bstcodec.format.binary import ByteReader, ByteWriter
from bstcodec.format.values import COEFFICIENTS

#: Integers that sit on the edges of the format's limits (§4-§12 of the spec).
# fmt: off
INTERESTING_INTS: tuple[int, ...] = (
    0, 1, 2, 3, 4, 7, 8, 15, 16, 17, 28, 29, 30, 31, 47, 48, 60, 61, 63, 64, 95, 96, 127, 128,
    255, 256, 384, 385, 1000, 1023, 1024, 4096, 4097, 4098, 65535, 65536, 1 << 20, 1 << 24,
    (1 << 31) - 1, 1 << 31, (1 << 32) - 1,
)
#: Chunk types a mutant may gain: known ones, an unknown critical and an unknown ancillary.
CHUNK_TYPES: tuple[str, ...] = (
    "HEAD", "LABL", "MODL", "MASK", "SHAP", "COEF", "COPY", "PARM", "ANLG", "PMET", "EXAC", "stat", "BEND", "Q",
    "q",
)
# fmt: on
#: Largest number of edits one mutant receives.
MAX_EDITS = 8
#: Longest byte string a single edit inserts.
MAX_INSERT = 64
_U32 = struct.Struct("<I")


class Choices(Protocol):
    """Where a mutator's decisions come from."""

    def int(self, lo: int, hi: int) -> int:
        """An integer in ``lo..hi`` (inclusive)."""

    def raw(self, n: int) -> bytes:
        """Up to ``n`` bytes."""


class RandomChoices:
    """:class:`Choices` from a seeded :class:`random.Random`."""

    def __init__(self, seed: int | random.Random) -> None:
        self.rng = seed if isinstance(seed, random.Random) else random.Random(seed)

    def int(self, lo: int, hi: int) -> int:
        return self.rng.randint(lo, hi)

    def raw(self, n: int) -> bytes:
        return self.rng.randbytes(self.rng.randint(0, n))


class ProviderChoices:
    """:class:`Choices` from an ``atheris.FuzzedDataProvider`` (0 / empty once exhausted)."""

    def __init__(self, fdp) -> None:
        self.fdp = fdp

    def int(self, lo: int, hi: int) -> int:
        return self.fdp.ConsumeIntInRange(lo, hi)

    def raw(self, n: int) -> bytes:
        return self.fdp.ConsumeBytes(self.fdp.ConsumeIntInRange(0, n))


def pick(choices: Choices, items: Sequence):
    """One of ``items``."""
    return items[choices.int(0, len(items) - 1)]


def interesting_int(choices: Choices, signed: bool = True) -> int:
    """A boundary value, possibly negated or nudged by one."""
    value = pick(choices, INTERESTING_INTS)
    tweak = choices.int(0, 3)
    if tweak == 1:
        value += 1
    elif tweak == 2:
        value -= 1
    if signed and choices.int(0, 1):
        value = -value
    return value


# =========================================================================== parsed seeds


@dataclass
class SymbolBlock:
    """A symbol block found inside a chunk payload, with the reads that decoded it.

    ``start``/``stop`` are payload offsets; ``sized`` is true when a varint
    holding the block's byte length immediately precedes it (COEF segments).
    """

    start: int
    stop: int
    groups: list[tuple[np.ndarray, np.ndarray]]
    sized: bool = False


@dataclass
class SeedChunk:
    """One chunk of a seed file and the symbol blocks recorded in it."""

    type: str
    payload: bytes
    blocks: list[SymbolBlock] = field(default_factory=list)


class _RecordingReader(SymbolReader):
    """A :class:`SymbolReader` that logs where its blocks lie and every read of each."""

    log: list[tuple[int, int, list[tuple[np.ndarray, np.ndarray]]]] = []

    def __init__(self, reader, whole_words: bool = False) -> None:
        readers = [reader] if isinstance(reader, ByteReader) else list(reader)
        starts = [r.offset for r in readers]
        super().__init__(reader, whole_words)
        self._groups: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in readers]
        for r, start, groups in zip(readers, starts, self._groups, strict=True):
            _RecordingReader.log.append((start, r.offset, groups))

    def read(self, count, tables, what="symbols"):
        values = super().read(count, tables, what)
        full = np.broadcast_to(np.asarray(tables, dtype=np.int64).ravel(), (count,)).copy()
        self._groups[0].append((values.copy(), full))
        return values

    def read_many(self, counts, tables, what="symbols"):
        values = super().read_many(counts, tables, what)
        bounds = np.cumsum(np.asarray(counts, dtype=np.int64))[:-1]
        for v, t, n in zip(np.split(values, bounds), np.asarray(tables, dtype=np.int64), counts, strict=True):
            self._groups[0].append((v.copy(), np.full(int(n), t, dtype=np.int64)))
        return values

    def read_each(self, counts, tables, what="symbols"):
        values = super().read_each(counts, tables, what)
        if len(self._groups) > 1:  # (one block: read_each is read, logged there)
            full = np.broadcast_to(np.asarray(tables, dtype=np.int64).ravel(), values.shape)
            bounds = np.cumsum(np.asarray(counts, dtype=np.int64))[:-1]
            for groups, v, t in zip(self._groups, np.split(values, bounds), np.split(full, bounds), strict=True):
                groups.append((v.copy(), t.copy()))
        return values


def parse_seed(data: bytes) -> list[SeedChunk]:
    """Split a valid ``.bst`` file into chunks (without ``BEND``) and locate its symbol blocks.

    The file is decoded once by :func:`bstcodec.decode` with a recording
    :class:`SymbolReader` in every module that reads symbol blocks, so the
    reads are exactly the decoder's.
    """
    chunks = list(container.iter_chunks(data))
    _RecordingReader.log = []
    modules = [m for m in _symbol_modules() if getattr(m, "SymbolReader", None) is SymbolReader]
    for module in modules:
        module.SymbolReader = _RecordingReader
    try:
        bstcodec.decode(data)
    finally:
        for module in modules:
            module.SymbolReader = SymbolReader
    out = [SeedChunk(c.type, c.payload) for c in chunks if c.type != container.END]
    for start, stop, groups in _RecordingReader.log:
        for chunk, seed in zip(chunks, out, strict=False):
            if chunk.offset <= start < chunk.offset + len(chunk.payload) + 1:
                lo, hi = start - chunk.offset, stop - chunk.offset
                sized = seed.type == COEFFICIENTS and _has_size_prefix(seed.payload, lo, hi)
                seed.blocks.append(SymbolBlock(lo, hi, groups, sized))
                break
    return out


def _symbol_modules() -> list:
    """The bstcodec modules that may create a SymbolReader while decoding."""
    names = ("bitstream", "channels", "copies", "exact", "extras")
    return [m for m in (sys.modules.get(f"bstcodec.{n}") for n in names) if m is not None]


def _varint(value: int) -> bytes:
    w = ByteWriter()
    w.varint(value)
    return w.getvalue()


def _has_size_prefix(payload: bytes, start: int, stop: int) -> bool:
    prefix = _varint(stop - start)
    return start >= len(prefix) and payload[start - len(prefix) : start] == prefix


def assemble(chunks: Sequence[tuple[str, bytes]]) -> bytes:
    """A file of these chunks (``BEND`` added), every CRC valid."""
    return container.assemble([(t, bytes(p)) for t, p in chunks])


# =========================================================================== byte-level edits


def _put(payload: bytearray, pos: int, raw: bytes) -> None:
    payload[pos : pos + len(raw)] = raw


def edit_payload(payload: bytearray, choices: Choices) -> None:
    """Apply one byte-level edit to ``payload`` in place."""
    n = len(payload)
    pos = choices.int(0, max(n - 1, 0))
    op = choices.int(0, 9)
    if op == 0 and n:
        payload[pos] ^= 1 << choices.int(0, 7)
    elif op == 1 and n:
        payload[pos] = choices.int(0, 255)
    elif op == 2:
        _put(payload, pos, struct.pack("<H", interesting_int(choices, False) & 0xFFFF))
    elif op == 3:
        _put(payload, pos, _U32.pack(interesting_int(choices, False) & 0xFFFFFFFF))
    elif op == 4:
        value = pick(choices, (0.0, -0.0, 1e-300, 5e-324, 1e300, float("inf"), float("nan"), -1.0, 2.0**60))
        _put(payload, pos, struct.pack("<d", value))
    elif op == 5:
        _put(payload, pos, _varint(abs(interesting_int(choices)) % (1 << 63)))
    elif op == 6:
        payload[pos:pos] = choices.raw(MAX_INSERT)
    elif op == 7:
        del payload[pos : pos + choices.int(1, 16)]
    elif op == 8:
        del payload[pos:]
    else:
        payload.extend(choices.raw(MAX_INSERT))


def edit_sequence(chunks: list[tuple[str, bytearray]], choices: Choices) -> None:
    """Apply one edit to the chunk sequence in place (drop, duplicate, move, rename, insert)."""
    if not chunks:
        chunks.append((pick(choices, CHUNK_TYPES), bytearray(choices.raw(MAX_INSERT))))
        return
    i = choices.int(0, len(chunks) - 1)
    op = choices.int(0, 4)
    if op == 0:
        del chunks[i]
    elif op == 1:
        chunks.insert(choices.int(0, len(chunks)), (chunks[i][0], bytearray(chunks[i][1])))
    elif op == 2:
        chunks.insert(choices.int(0, len(chunks) - 1), chunks.pop(i))
    elif op == 3:
        chunks[i] = (pick(choices, CHUNK_TYPES), chunks[i][1])
    else:
        chunks.insert(choices.int(0, len(chunks)), (pick(choices, CHUNK_TYPES), bytearray(choices.raw(MAX_INSERT))))


def mutate_chunks(seed: Sequence[SeedChunk], choices: Choices) -> bytes:
    """A CRC-valid mutant of ``seed``: payload byte edits and chunk-sequence edits."""
    chunks = [(c.type, bytearray(c.payload)) for c in seed]
    for _ in range(choices.int(1, MAX_EDITS)):
        if chunks and choices.int(0, 4):
            edit_payload(chunks[choices.int(0, len(chunks) - 1)][1], choices)
        else:
            edit_sequence(chunks, choices)
    return assemble(chunks)


# =========================================================================== symbol-level edits


def _symbol_value(choices: Choices, old: int) -> int:
    op = choices.int(0, 3)
    if op == 0:
        value = interesting_int(choices)
    elif op == 1:
        value = old + choices.int(-3, 3)
    elif op == 2:
        value = -old
    else:
        value = old * pick(choices, (2, 3, 1000, 65536))
    return int(np.clip(value, -MAX_MAGNITUDE, MAX_MAGNITUDE))


def edit_groups(groups: list[tuple[np.ndarray, np.ndarray]], choices: Choices) -> None:
    """Apply one edit to the decoded reads of a block: a value, a count or a table."""
    if not groups:
        groups.append((np.array([_symbol_value(choices, 0)]), np.array([choices.int(0, N_TABLES - 1)])))
        return
    g = choices.int(0, len(groups) - 1)
    values, tables = groups[g]
    op = choices.int(0, 5)
    if op <= 1 and len(values):
        i = choices.int(0, len(values) - 1)
        values = values.copy()
        values[i] = _symbol_value(choices, int(values[i]))
    elif op == 2:
        extra = choices.int(1, 64)
        fill = _symbol_value(choices, 0) if choices.int(0, 1) else 0
        table = int(tables[-1]) if len(tables) else choices.int(0, N_TABLES - 1)
        values = np.concatenate([values, np.full(extra, fill)])
        tables = np.concatenate([tables, np.full(extra, table)])
    elif op == 3 and len(values):
        keep = choices.int(0, len(values) - 1)
        values, tables = values[:keep], tables[:keep]
    elif op == 4:
        tables = np.full(len(tables), choices.int(0, N_TABLES - 1))
    else:
        del groups[g]
        return
    groups[g] = (values.astype(np.int64), tables.astype(np.int64))


def encode_block(groups: Sequence[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """Re-encode reads as a symbol block (valid rANS stream and extra bits)."""
    writer = SymbolWriter()
    for values, tables in groups:
        writer.add(values, tables)
    return writer.getvalue()


def _replace_block(payload: bytes, block: SymbolBlock, new: bytes) -> bytes:
    start = block.start
    if block.sized:
        start -= len(_varint(block.stop - block.start))
        new = _varint(len(new)) + new
    return payload[:start] + new + payload[block.stop :]


def mutate_symbols(seed: Sequence[SeedChunk], choices: Choices) -> bytes:
    """A CRC-valid mutant whose symbol blocks are re-encoded with edited values.

    Some byte-level edits (HEAD counts, steps, prefixes) are mixed in, so that
    declared sizes and symbol values can disagree in every combination.
    """
    payloads = [c.payload for c in seed]
    groups = {
        (ci, bi): [(v.copy(), t.copy()) for v, t in block.groups]
        for ci, chunk in enumerate(seed)
        for bi, block in enumerate(chunk.blocks)
    }
    touched: set[tuple[int, int]] = set()
    keys = sorted(groups)
    for _ in range(choices.int(1, MAX_EDITS)):
        if keys and choices.int(0, 3):
            key = pick(choices, keys)
            edit_groups(groups[key], choices)
            touched.add(key)
        else:
            ci = choices.int(0, len(seed) - 1)
            edited = bytearray(payloads[ci])
            edit_payload(edited, choices)
            if not seed[ci].blocks:  # payloads with blocks are rebuilt below, keep block offsets valid
                payloads[ci] = bytes(edited)
            else:
                _edit_prefix(seed, payloads, ci, choices)
    for ci, bi in sorted(touched, reverse=True):  # later blocks first: earlier offsets stay valid
        payloads[ci] = _replace_block(payloads[ci], seed[ci].blocks[bi], encode_block(groups[(ci, bi)]))
    return assemble([(c.type, p) for c, p in zip(seed, payloads, strict=True)])


def _edit_prefix(seed: Sequence[SeedChunk], payloads: list[bytes], ci: int, choices: Choices) -> None:
    """Overwrite bytes in front of a chunk's first symbol block (kinds, flags, steps, varints)."""
    first = seed[ci].blocks[0].start
    if first == 0:
        return
    prefix = bytearray(payloads[ci][:first])
    pos = choices.int(0, first - 1)
    if choices.int(0, 1):
        prefix[pos] = choices.int(0, 255)
    else:
        value = pick(choices, (0.0, 5e-324, 1e-300, 1e300, float("inf"), float("nan"), -1.0))
        raw = struct.pack("<d", value)[: first - pos]
        prefix[pos : pos + len(raw)] = raw
    payloads[ci] = bytes(prefix) + payloads[ci][first:]
