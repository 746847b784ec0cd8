"""``COEF`` (``spec/bst-format.md`` §9): the coefficients of the segments, written and read.

Each segment is a symbol block: its Kt (without mask-adaptive runs), its gains, then its
quantised coefficients, each with the table of its (band, component) (:mod:`bstcodec.coding.tablemodel`).
Reading parses a chunk's segments side by side: first every wanted segment's head, then one read
of every block for the coefficients (:class:`PendingSegments`), which a decode may run on this
thread while another reads the mask and shape (:func:`coefficients_beside`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from .. import threads
from ..coding import entropy
from ..coding.entropy import FIXED_TABLE, N_TABLES, SymbolReader, SymbolWriter, best_table
from ..coding.tablemodel import TableModel, band_rows, band_tables, coef_tables, entry_tables
from ..errors import FormatError
from ..model import runs
from . import container
from .binary import ByteReader, ByteWriter
from .values import FLAG_RUNS, Coded, Segment

T = TypeVar("T")


def gain_table(coded: Coded) -> int:
    """The table that codes every segment's gains (stored in MODL)."""
    if coded.gain_table_index is not None:
        return coded.gain_table_index
    return best_table(np.concatenate([s.gains for s in coded.segments]))


def run_cells(lay: runs.Layout) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per segment of ``lay``, the (component, band) of each coefficient with mask-adaptive runs."""
    bounds = np.cumsum(lay.counts)[:-1]
    return list(zip(np.split(lay.col, bounds), np.split(lay.band, bounds), strict=True))


def coef_payload(
    tables: TableModel,
    t_gain: int,
    first: int,
    segments: list[Segment],
    cells: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> bytes:
    """A COEF chunk holding ``segments``, the first being segment number ``first``.

    ``cells`` (mask-adaptive runs) gives each segment's (component, band) per coefficient.
    """
    w = ByteWriter()
    w.varint(first)
    w.varint(len(segments))
    for i, seg in enumerate(segments):
        sym = SymbolWriter()
        if cells is None:
            kt = seg.q.shape[0]
            sym.add([kt], FIXED_TABLE)
            sym.add(seg.gains, t_gain)
            sym.add(seg.q, coef_tables(tables, seg.gains, kt, seg.length))
        else:
            sym.add(seg.gains, t_gain)
            sym.add(seg.q, entry_tables(tables, seg.gains, *cells[i]))
        block = sym.getvalue()
        w.varint(len(block))
        w.raw(block)
    return w.getvalue()


def read_coef_chunks(
    chunks: list[container.Chunk], mdl: dict, segments: list, wanted: range, shapes: dict | None = None
) -> None:
    """Decode the wanted segments of ``chunks``; with ``shapes`` (a dict) only their heads, and the
    shape of each one's coefficients into ``shapes``."""
    for chunk in chunks:
        pending = _read_coef(chunk, mdl, segments, wanted)
        if pending is None:
            continue
        if shapes is None:
            pending.read(segments)
            continue
        for i, (s, _) in enumerate(pending.blocks):
            rows = pending.rows
            shapes[s] = (int(pending.counts[i]),) if rows is None else (int(rows[i]), pending.ks)
            segments[s] = Segment(int(pending.lengths[i]), pending.gains[i], None)


def coefficients_beside(
    chunks: list[container.Chunk], mdl: dict, segments: list, wanted: range, side: Callable[[], T]
) -> T:
    """Decode the coefficients of ``chunks`` on this thread while another runs ``side`` (the mask and
    shape reads, :class:`bstcodec.threads.Background`); returns what ``side`` returns.

    The first chunk's Python work (its segments' Kt, gains and tables) is done before ``side``
    starts: this thread then runs mostly the kernel, which releases the GIL, so that ``side``'s
    Python runs meanwhile and the kernel starts without waiting for another thread to wake. The
    reads here spend a share of the symbol budget, charged after ``side``'s reads
    (:class:`bstcodec.coding.entropy.BudgetShare`), and errors keep the file's order: ``side``'s first.
    """
    share = entropy.BudgetShare()
    try:
        first = share.run(_read_coef, chunks[0], mdl, segments, wanted)
    except FormatError:
        side()  # (its error, if any, first)
        raise
    job = threads.Background(side)
    error = None
    try:
        if first is not None:
            share.run(first.read, segments)
        share.run(read_coef_chunks, chunks[1:], mdl, segments, wanted)
    except FormatError as exc:
        error = exc
    finally:
        job.wait()
    found = job.result()
    if error is not None:
        raise error
    share.settle(chunks[0].reader(), "coefficients")
    return found


def _read_coef(chunk: container.Chunk, mdl: dict, segments: list, wanted: range) -> PendingSegments | None:
    """Parse a COEF chunk and read its wanted segments' heads; their coefficients are left to read."""
    r = chunk.reader()
    lengths = mdl["lengths"]
    first = r.varint("first segment", len(lengths))
    count = r.varint("segment count", len(lengths) - first)
    blocks: list[tuple[int, ByteReader]] = []
    for s in range(first, first + count):
        if segments[s] is not None:
            raise r.error(f"segment {s} appears twice")
        size = r.varint("segment size", r.remaining())
        block = ByteReader(r.take(size, "segment"), r.offset - size, chunk.type)
        if s in wanted:
            blocks.append((s, block))
        segments[s] = Segment(int(lengths[s]), None, None)
    r.expect_end("COEF chunk")
    return _read_heads(blocks, mdl) if blocks else None


@dataclass
class PendingSegments:
    """Segments whose Kt and gains are read, side by side (:func:`_read_heads`): their
    coefficients are one read of every block, left to :meth:`read`."""

    symbols: SymbolReader
    blocks: list[tuple[int, ByteReader]]
    lengths: np.ndarray
    gains: np.ndarray
    #: Kt of each segment (its coefficients are Kt x Ks); None with mask-adaptive runs (file order).
    rows: np.ndarray | None
    ks: int
    #: The number of coefficients of each segment and their tables: per segment the table of each
    #: (band, component) and where each DCT band's rows start (``band_rows``, as
    #: :meth:`SymbolReader.read_bands` takes them), or with mask-adaptive runs one per coefficient.
    counts: np.ndarray
    tables: np.ndarray
    band_rows: np.ndarray | None = None

    def read(self, segments: list) -> None:
        """Decode the coefficients and set ``segments[s]`` of each block."""
        if self.band_rows is None:
            values = self.symbols.read_each(self.counts, self.tables, "coefficients")
        elif self.counts.any():
            values = self.symbols.read_bands(self.band_rows, self.tables, "coefficients")
        else:
            values = np.zeros(0, dtype=np.int32)  # (as read_bands returns them)
        q = np.split(values, np.cumsum(self.counts)[:-1])
        self.symbols.finish("segment symbols")
        for i, (s, block) in enumerate(self.blocks):
            block.expect_end("segment")
            values = q[i] if self.rows is None else q[i].reshape(self.rows[i], self.ks)
            segments[s] = Segment(int(self.lengths[i]), self.gains[i], values)


def _read_heads(blocks: list[tuple[int, ByteReader]], mdl: dict) -> PendingSegments:
    """The segments of ``blocks`` ((index, bytes) each), side by side: their Kt and gains in one
    read of every block each, and the tables of their coefficients (§9)."""
    index = np.array([s for s, _ in blocks], dtype=np.int64)
    lengths = mdl["lengths"][index]
    tables: TableModel = mdl["tables"]
    readers = [b for _, b in blocks]
    sym = SymbolReader(readers, mdl["whole_words"])
    adaptive = mdl["flags"] & FLAG_RUNS
    if not adaptive:
        kt = sym.read_each(np.ones(len(blocks), dtype=np.int64), FIXED_TABLE, "segment header")
        for i in np.flatnonzero((kt < 0) | (kt > lengths))[:1]:
            raise readers[i].error(f"Kt = {kt[i]} out of range for a {lengths[i]}-frame segment")
    gains = sym.read_each(np.full(len(blocks), tables.n_g), mdl["t_gain"], "segment gains").reshape(-1, tables.n_g)
    for i in np.flatnonzero(np.abs(gains).max(axis=1, initial=0) > 4 * N_TABLES)[:1]:
        raise readers[i].error("segment gain out of range")
    if adaptive and mdl["cells"] is None:  # heads only (read(..., coefficients=False))
        return PendingSegments(sym, blocks, lengths, gains, None, mdl["ks"], mdl["run_counts"][index], np.zeros(0))
    if adaptive:
        cells = [mdl["cells"][s] for s in index]
        counts = np.array([len(col) for col, _ in cells], dtype=np.int64)
        coef = np.concatenate([entry_tables(tables, g, col, band) for g, (col, band) in zip(gains, cells, strict=True)])
        return PendingSegments(sym, blocks, lengths, gains, None, mdl["ks"], counts, coef)
    coef = band_tables(tables, gains)
    return PendingSegments(sym, blocks, lengths, gains, kt, mdl["ks"], kt * mdl["ks"], coef, band_rows(kt, lengths))
