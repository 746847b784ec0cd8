"""What a ``.bst`` file stores about the points: the format's numbers and the values of its chunks.

The format's version, chunk types, kinds and flags, the limits a decoder enforces before it
allocates (``spec/bst-format.md`` §4-§11, §15), and the values the chunks carry: :class:`Header`
(``HEAD``), :class:`Shape` (``SHAP``), :class:`Segment` (one segment of ``COEF``), :class:`Stats`
(``stat``) and :class:`Coded`, all of them together. :mod:`.bitstream` writes and reads them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass

import numpy as np

from ..coding.tablemodel import TableModel
from ..model import runs
from ..model.bases import block_diagonal, householder_basis
from ..motion import XYZ

FORMAT_MAJOR = 8
#: Majors this decoder reads: 3.0 only adds to 2.0 (the COPY chunk, SHAP kind 3), so 2.x files decode unchanged;
#: 4.0 changes the layout of HEAD and the mean of SHAP (COMPACT_MAJOR) and adds CLAY (LAYOUT_MAJOR);
#: 5.0 adds EXAC kind 3 (FLOAT32_LATTICE_MAJOR); 6.0 the stored file (FILE, format/stored.py);
#: 7.0 frames chunks with one CRC for the file and stores the points' steps as f32 (SMALL_MAJOR);
#: 8.0 stores each chunk's type as one letter, symbol blocks' rANS words as bytes, HEAD's version as two
#: bytes and common units as a code, stat's kinds in one byte, SHAP's basis exponents and tables as deltas,
#: an all-valid MASK as nothing, and packed strings (the labels) with a text model (LETTER_MAJOR).
READABLE_MAJORS = (2, 3, 4, 5, 6, 7, 8)
FORMAT_MINOR = 0
#: The major that added COPY and SHAP kind 3 (a 2.x file holds neither).
SHARED_MAJOR = 3
#: From this major on, HEAD holds varints (HEAD_* flags) and SHAP the mean as differences between markers.
COMPACT_MAJOR = 4
#: The first major with CLAY (the source C3D's layout).
LAYOUT_MAJOR = 4
#: The first major with EXAC kind 3 (float32 values of integers times a quantum).
FLOAT32_LATTICE_MAJOR = 5
#: From this major on, chunks are framed with a varint length and one CRC-32 for the whole file
#: (format/container.py), MODL and SHAP store their steps as f32, and an identity SHAP no basis step.
SMALL_MAJOR = 7
#: From this major on, a chunk's type is one letter (format/container.py), a symbol block stores its
#: rANS words as bytes, and the other 8.0 changes above hold.
LETTER_MAJOR = 8


def whole_words(major: int) -> bool:
    """Whether the symbol blocks of a file of ``major`` store whole rANS words (before 8.0; spec §3)."""
    return major < LETTER_MAJOR


#: HEAD flags (major >= COMPACT_MAJOR): the rate, the millimetres per unit are whole numbers stored as
#: varints (else f64); the first frame is a zigzag varint (else i64).
HEAD_INTEGER_RATE = 1
HEAD_INTEGER_SCALE = 2
HEAD_VARINT_FIRST = 4
HEAD_FLAGS = HEAD_INTEGER_RATE | HEAD_INTEGER_SCALE | HEAD_VARINT_FIRST
#: From SMALL_MAJOR on: a rate that is not a whole number but a float32 is stored as an f32.
HEAD_F32_RATE = 8
#: From LETTER_MAJOR on: HEAD flag bits 4-5 name common units (code 1 to 3; 0: the units and the
#: millimetres per unit are stored), which then store neither.
HEAD_UNIT_SHIFT = 4
HEAD_UNIT_MASK = 3 << HEAD_UNIT_SHIFT
HEAD_UNITS = {1: ("mm", 1.0), 2: ("m", 1000.0), 3: ("cm", 10.0)}
#: Whole numbers below this are stored as varints in HEAD (exact in f64).
HEAD_INTEGER_LIMIT = 1 << 32
#: Zigzag first frames below this magnitude are stored as varints (the varint holds 63 bits).
HEAD_FIRST_LIMIT = 1 << 62

#: Chunk types (upper-case first letter: critical; lower case: ancillary).
LABELS = "LABL"
MODEL = "MODL"
MASK = "MASK"
SHAPE = "SHAP"
COEFFICIENTS = "COEF"
COPY = "COPY"
STATS = "stat"

MODEL_BILINEAR = 0
SHAPE_IDENTITY = 0
SHAPE_STORED = 1
#: A stored basis per group of consecutive markers (block diagonal): e.g. one per subject.
SHAPE_GROUPED = 2
#: As SHAPE_GROUPED, but a group may reuse an earlier group's basis (subjects with one marker set).
SHAPE_SHARED = 3
GROUPED_KINDS = (SHAPE_GROUPED, SHAPE_SHARED)
#: MODL flag: the coefficients are the paper's rectangular Ks x Kt block (informative).
FLAG_PAPER = 1
#: MODL flag: mask-adaptive DCT runs (identity shape basis only; :mod:`bstcodec.model.runs`).
FLAG_RUNS = 2
#: MODL flag (from SMALL_MAJOR on): each component's table levels are predicted from the row
#: AXIS_STRIDE above (the same axis of the previous marker, for the identity basis), not the one above.
FLAG_AXIS_LEVELS = 4
AXIS_STRIDE = 3

#: Largest marker count (C3D stores it in 16 bits).
MAX_MARKERS = 65535
#: Largest frame count (the HEAD field is u32).
MAX_FRAMES = 2**32 - 1
#: A file may not declare more decoded coordinates than this many per byte it holds...
MAX_EXPANSION = 1 << 16
#: ...plus this allowance, so that tiny files of small recordings always decode.
EXPANSION_ALLOWANCE = 1 << 20
#: Largest magnitude of a quantiser step exponent (steps are ldexp(step, e)).
MAX_STEP_EXPONENT = 60
#: Longest label in UTF-8 bytes.
MAX_LABEL_BYTES = 1 << 12
#: Longest unit name.
MAX_UNITS_BYTES = 64
#: Rebuilding a D x Ks basis costs D Ks^2 operations: at most this much per byte of the file, plus the allowance.
BASIS_WORK_PER_BYTE = 1 << 12
BASIS_WORK_ALLOWANCE = 1 << 28
#: Segments per COEF chunk written by this encoder (readers accept any split).
SEGMENTS_PER_CHUNK = 4096
#: Coefficient bytes per segment from which a reader decodes them while another thread reads the
#: mask and shape (:func:`_coef_beside`): the decoding kernel (which releases the GIL) then outweighs
#: the Python work around it, which contends for the GIL. 8 KiB take about a millisecond; a 1092-frame
#: file of 23 segments, 750 bytes each, decoded 25 % slower with the coefficients in another thread.
BACKGROUND_SEGMENT_BYTES = 8192

STATS_MODELS = ("auto", "paper")
STATS_RULES = ("", "alpha", "search", "fixed")


@dataclass
class Header:
    """``HEAD``: what the recording is."""

    n_frames: int
    n_markers: int
    rate: float
    first_frame: int = 0
    units: str = "mm"
    mm_per_unit: float = 1.0
    #: The file's format version (an encoder writes FORMAT_MAJOR.FORMAT_MINOR).
    format_minor: int = FORMAT_MINOR
    format_major: int = FORMAT_MAJOR


@dataclass
class Shape:
    """``SHAP``: mean shape and shape basis.

    The mean is ``mean_q * mean_step``; stored basis column j has Householder
    coordinates ``basis_q[j] * ldexp(basis_step, basis_exp[j])`` (d - j' values,
    d and j' the dimension and the column index within its group). A
    ``SHAPE_STORED`` basis is one group of every marker; ``SHAPE_GROUPED`` has
    ``group_markers[g]`` consecutive markers and ``group_ks[g]`` columns per group.
    ``SHAPE_SHARED`` adds ``group_source[g]``: 0 when group g stores its basis,
    s > 0 when it uses the first ``group_ks[g]`` columns of group g - s's.
    """

    kind: int
    mean_step: float
    mean_q: np.ndarray
    basis_step: float = 1.0
    basis_exp: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    basis_q: list[np.ndarray] = field(default_factory=list)
    group_markers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    group_ks: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    group_source: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def mean(self) -> np.ndarray:
        return self.mean_q * self.mean_step

    def groups(self, dim: int) -> list[tuple[int, int, int, int]]:
        """(first row, rows, first column, columns) of each block of a stored basis."""
        if self.kind in GROUPED_KINDS:
            rows, cols = XYZ * np.asarray(self.group_markers, dtype=np.int64), np.asarray(self.group_ks)
        else:
            rows, cols = np.array([dim]), np.array([len(self.basis_exp)])
        r0 = np.concatenate([[0], np.cumsum(rows)[:-1]])
        c0 = np.concatenate([[0], np.cumsum(cols)[:-1]])
        return [(int(a), int(b), int(c), int(d)) for a, b, c, d in zip(r0, rows, c0, cols, strict=True)]

    def sources(self) -> np.ndarray:
        """Per block, the block whose stored columns it uses (itself unless ``SHAPE_SHARED`` says otherwise)."""
        n = len(self.group_markers) if self.kind in GROUPED_KINDS else 1
        own = np.arange(n, dtype=np.int64)
        return own - self.group_source if self.kind == SHAPE_SHARED else own

    def stored(self, dim: int) -> list[tuple[int, int, int, int]]:
        """(rows, first stored column, columns, block index) of each block that stores its columns."""
        out, first = [], 0
        for i, ((_, rows, _, k), src) in enumerate(zip(self.groups(dim), self.sources(), strict=True)):
            if src == i:
                out.append((rows, first, k, i))
                first += k
        return out

    def column_sizes(self, dim: int) -> np.ndarray:
        """Householder coordinates of each stored column: its block's rows minus its index in the block."""
        parts = [rows - np.arange(k) for rows, _, k, _ in self.stored(dim)]
        return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)

    def basis(self, dim: int) -> np.ndarray:
        """The D x Ks orthonormal shape basis (identity for ``SHAPE_IDENTITY``, block diagonal when grouped)."""
        if self.kind == SHAPE_IDENTITY:
            return np.eye(dim)
        steps = np.ldexp(self.basis_step, self.basis_exp.astype(np.int64))
        coords = [q * s for q, s in zip(self.basis_q, steps, strict=True)]
        if self.kind == SHAPE_STORED:
            return householder_basis(coords, dim)
        own = {i: householder_basis(coords[c0 : c0 + k], rows) for rows, c0, k, i in self.stored(dim)}
        blocks = [own[int(src)][:, :k] for (_, _, _, k), src in zip(self.groups(dim), self.sources(), strict=True)]
        return block_diagonal(blocks)


@dataclass
class Segment:
    """One DCT segment: its length, table gains and quantised coefficients.

    ``q`` is Kt x Ks, or with mask-adaptive runs the segment's coefficients in
    file order (:mod:`bstcodec.model.runs`).
    """

    length: int
    gains: np.ndarray
    q: np.ndarray | None


@dataclass
class Stats:
    """``stat`` (ancillary): how the file was made and the error it achieves."""

    model: str = "auto"
    rule: str = ""
    alpha: float = 0.0
    rmse_mm: float = 0.0
    max_error_mm: float = 0.0
    target_rmse_mm: float = 0.0
    target_bytes: int = 0
    source_bytes: int = 0
    encoder: str = ""
    #: The sample of the largest error: its marker (index in the labels) and frame (0-based, in the
    #: file's frames), -1 when not recorded (a file before 4.0, or written block by block), and
    #: whether the source sample there is an isolated spike the decoded one does not follow
    #: (:class:`bstcodec.motion.WorstSample`).
    worst_marker: int = -1
    worst_frame: int = -1
    worst_spike: bool = False


@dataclass
class Coded:
    """Every value a ``.bst`` file stores about the points.

    Segment s has coefficients ``segments[s].q * coef_step`` (Kt_s x Ks); the
    decoded points of the modelled markers are ``mean + Θ_s C_s Bᵀ`` per segment.
    """

    header: Header
    labels: list[str]
    modelled: np.ndarray
    mask: np.ndarray
    coef_step: float
    ks: int
    shape: Shape
    tables: TableModel
    segments: list[Segment]
    flags: int = 0
    stats: Stats | None = None
    #: Set by a block-wise encoder: the gains table and the already-built COEF payloads.
    gain_table_index: int | None = None
    coef_payloads: list[bytes] | None = None
    #: Set by :func:`write`: the serialised points chunks (``coded`` is not changed after writing).
    chunk_cache: list[tuple[str, bytes]] | None = field(default=None, repr=False, compare=False)
    #: Mask-adaptive runs: the layout of all segments (built once, by the encoder or on first use).
    layout_cache: runs.Layout | None = field(default=None, repr=False, compare=False)
    #: Set by an encoder: the payloads its candidates share (one mask, one label list), by chunk
    #: type, filled on first write (:func:`core_chunks`).
    shared_chunks: dict[str, bytes] | None = field(default=None, repr=False, compare=False)
    #: Set by an encoder: the decoder's reconstruction of the modelled markers
    #: (:func:`bstcodec.model.bilinear.synthesize_modelled`, all segments), computed once and not changed.
    synthesis: np.ndarray | None = field(default=None, repr=False, compare=False)
    #: The shape basis (:meth:`Shape.basis`), built once, by the reader or on first use.
    basis_cache: np.ndarray | None = field(default=None, repr=False, compare=False)

    def shape_basis(self) -> np.ndarray:
        """The D x Ks shape basis (:meth:`Shape.basis`), built once."""
        if self.basis_cache is None:
            self.basis_cache = self.shape.basis(self.dim)
        return self.basis_cache

    def runs_layout(self) -> runs.Layout:
        """The layout of every segment's coefficients with mask-adaptive runs (:mod:`bstcodec.model.runs`)."""
        if self.layout_cache is None:
            self.layout_cache = runs.layout(self.mask, self.segment_lengths)
        return self.layout_cache

    @property
    def n_modelled(self) -> int:
        return len(self.modelled)

    @property
    def dim(self) -> int:
        return XYZ * self.n_modelled

    @property
    def segment_lengths(self) -> np.ndarray:
        return np.array([s.length for s in self.segments], dtype=np.int64)

    def segment_starts(self) -> np.ndarray:
        lengths = self.segment_lengths
        return np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)


def same_values(a: object, b: object) -> bool:
    """Whether two values built or parsed by this module hold the same numbers.

    Dataclasses compare field by field (the fields marked ``compare=False``, caches, are
    skipped), arrays by shape and value, lists item by item, numbers and strings with ``==``.
    """
    if is_dataclass(a) or is_dataclass(b):
        return type(a) is type(b) and all(
            same_values(getattr(a, f.name), getattr(b, f.name)) for f in fields(a) if f.compare
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    if isinstance(a, list) or isinstance(b, list):
        return type(a) is type(b) and len(a) == len(b) and all(map(same_values, a, b))
    return bool(a == b)
