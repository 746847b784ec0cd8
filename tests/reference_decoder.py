"""An independent decoder of the .bst format, written from spec/bst-format.md only.

It imports nothing from ``bstcodec``: it exists to show that the specification
is complete. It is slow (pure-Python rANS) and meant for the small files of
``spec/vectors``. ``decode(data) -> dict`` returns points (F, P, 3) in mm with
NaN for missing samples, labels, rate, first frame and units, and, when the
file holds them, ``parameters`` (§13, see :func:`read_parameters`),
``analogs`` (channels x samples float64), ``residuals`` (F x P float64) and
``camera_masks`` (F x P uint8); ``COPY`` (§17) and ``EXAC`` (§14) are applied to the points. A stored
file (§19) gives ``stored_source``, the C3D it holds, and the points and labels the ``c3d`` package reads there.
``layout`` tells how the file was coded (for the coverage checks of the
tests): (mode, coding, order, hold) per channel of ``analogs``, ``residuals`` and
``camera_masks``, and ``exact`` = (kind, positions listed). It raises
``ValueError`` for anything the spec says a decoder must refuse.

Where the spec text is ambiguous or disagrees with the library, the choice made
here is marked ``SPEC:`` in a comment.
"""

from __future__ import annotations

import itertools
import lzma
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import zstandard

SPEC = Path(__file__).resolve().parents[1] / "spec"
SIGNATURE = b"\x89BST\r\n\x1a\n"
FIXED = 48
N_TABLES = 96
N_BANDS = 29
LEVEL_LIMIT = 384
#: Chunks that appear exactly once, and chunks that appear at most once (§2).
ONCE = ("HEAD", "LABL", "MODL", "MASK", "SHAP")
AT_MOST_ONCE = ("COPY", "PARM", "ANLG", "PMET", "EXAC", "evnt")
CRITICAL = {*ONCE, "COPY", "PARM", "ANLG", "PMET", "EXAC", "CLAY", "COEF", "BEND"}
#: §4: majors read; §16: what major 2 may not hold; from major 4, HEAD's varints and SHAP's mean differences.
MAJORS = (2, 3, 4, 5, 6, 7, 8)
#: §2, §6, §8: from major 7 on, chunks carry a varint length and the file one CRC, steps are f32.
SMALL = 7
#: §2, §4, §11: from major 8 on, a chunk's type is one letter, HEAD's version two u8, stat's encoder a number.
LETTER = 8
#: §2: the letter of each chunk type from 8.0 on.
LETTERS = {
    "H": "HEAD", "L": "LABL", "M": "MODL", "K": "MASK", "S": "SHAP", "C": "COEF", "D": "COPY", "P": "PARM",
    "A": "ANLG", "R": "PMET", "v": "evnt", "O": "CLAY", "X": "EXAC", "F": "FILE", "s": "stat", "E": "BEND",
}  # fmt: skip
#: §19: the first major with FILE (a stored file).
STORED_MAJOR = 6
COMPACT = 4
#: §16: EXAC kind 3 from major 5 on.
FLOAT32_LATTICE = 5
HEAD_NUMBER_LIMIT = 2**32
#: §17: the fields of a copy.
COPY_FIELDS = 8
#: §13 evnt: the C3D header's 18 event slots.
EVENT_SLOTS = 18

# §12 channel blocks.
MAX_CHANNELS = 65536
MAX_CHANNEL_SAMPLES = 2**31
MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY = 0, 1, 2, 3
CODING_TOKENS, CODING_ZSTD, CODING_PCODEC = 0, 1, 2
#: §12: the largest hold of a channel.
MAX_HOLD = 16
#: §12: coding 2 (a Pco standalone file) from major 5 on.
PCODEC_MAJOR = 5
MAX_ORDER = 2
WORD = 2**32
HALF_WORD = 2**31
SIGN_BIT = 0x80000000
MAGNITUDE_BITS = 0x7FFFFFFF

# §13.
MAX_PARAMETER_BYTES = 2**28
MAX_DIMENSIONS = 7
PARAMETER_TYPES = {0xFF: -1, 1: 1, 2: 2, 4: 4}  # u8 read as a signed byte
TYPE_CHAR = -1
TYPE_FLOAT = 4
PMET_RESIDUALS, PMET_CAMERAS = 1, 2
MAX_CAMERA_MASK = 127

# §11 (and HEAD's units, §4).
MAX_TEXT_BYTES = 64

# §14.
KIND_LATTICE, KIND_FLOAT32, KIND_MAX_ERROR, KIND_FLOAT32_LATTICE = 0, 1, 2, 3
MAX_EXACT_INTEGER = 2**53


class Reader:
    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError("read past the end")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def remaining(self) -> int:
        return len(self.data) - self.pos

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))[0]

    def finite(self) -> float:
        """An f64 that MUST be finite."""
        value = self.unpack("d")
        if not math.isfinite(value):
            raise ValueError("non-finite f64")
        return value

    def varint(self) -> int:
        value = 0
        for i in range(9):
            byte = self.take(1)[0]
            value |= (byte & 0x7F) << (7 * i)
            if not byte & 0x80:
                if i and byte == 0:
                    raise ValueError("non-minimal varint")
                return value
        raise ValueError("varint too long")

    def text(self) -> str:
        return self.take(self.varint()).decode("utf-8")

    def done(self) -> None:
        if self.pos != len(self.data):
            raise ValueError("trailing bytes")


def _cumulative(freq: list[int]) -> tuple[list[int], list[int]]:
    cum = [0]
    for f in freq:
        cum.append(cum[-1] + f)
    return freq, cum


def tables() -> list[tuple[tuple[list[int], list[int]], tuple[list[int], list[int]]]]:
    """§3.2: per table, the zero-flag and the non-zero-token distributions (frequencies, cumulative)."""
    rows = (SPEC / "token_weights.csv").read_text().split()
    out = []
    for row in rows:
        freq = [int(v) + 1 for v in row.split(",")]
        assert sum(freq) == 1 << 24
        rest = (1 << 24) - freq[0]
        g = [(f << 24) // rest for f in freq[1:]]
        g[0] += (1 << 24) - sum(g)
        out.append((_cumulative([freq[0], rest]), _cumulative(g)))
    return out


TABLES = tables()


def table_indices(values: list[int]) -> list[int]:
    """Declared table indices, each in 0..95 whether or not a read uses it.

    SPEC: §6 says so for MODL ("all table indices in 0..95"); §7, §8, §12 and §14
    do not, for the indices a read may leave unused (t_marker when Pm = 0, an EXAC
    t_positions when n = 0, ...). The library refuses them everywhere; so does this.
    """
    if any(not 0 <= v < N_TABLES for v in values):
        raise ValueError("table index out of range")
    return values


def class_of(m: int) -> int:
    if m <= 15:
        return m
    k = m.bit_length() - 1
    return 16 + 2 * (k - 4) + ((m >> (k - 1)) & 1)


class SymbolBlock:
    """§3: rANS tokens plus an extra-bit stream, read by successive reads."""

    def __init__(self, r: Reader | None, major: int, stream: bytes | None = None):
        """The block read from ``r``, or (``r`` None) a bare rANS ``stream`` stored as 8.0 stores one."""
        if r is None or major >= LETTER:  # §3: the words' bytes, the last word's high zero bytes left out
            if r is not None:
                stream = r.take(r.varint())
            if stream and stream[-1] == 0:
                raise ValueError("rANS stream ends in a zero byte")
            stream += bytes(-len(stream) % 4)
            n = len(stream) // 4
        else:
            n = r.varint()
            stream = r.take(4 * n)
        words = list(struct.unpack(f"<{n}I", stream))
        if n and words[-1] == 0:
            raise ValueError("rANS stream ends in a zero word")
        if n == 0:
            self.head, self.stack = 0, []
        elif n == 1:
            self.head, self.stack = words[0], []
        else:
            self.head, self.stack = (words[-1] << 32) | words[-2], words[:-2]
        raw = r.take(r.varint()) if r is not None else b""
        self.bits = "".join(f"{b:08b}" for b in raw)
        self.bitpos = 0

    def symbol(self, freq: list[int], cum: list[int]) -> int:
        x = self.head & ((1 << 24) - 1)
        lo, hi = 0, len(freq) - 1
        while lo < hi:  # the token s with cum[s] <= x < cum[s+1]
            mid = (lo + hi + 1) // 2
            if cum[mid] <= x:
                lo = mid
            else:
                hi = mid - 1
        s = lo
        self.head = (self.head >> 24) * freq[s] + (x - cum[s])
        if self.head < (1 << 32) and self.stack:
            self.head = (self.head << 32) | self.stack.pop()
        return s

    def bitfield(self, k: int) -> int:
        if self.bitpos + k > len(self.bits):
            raise ValueError("extra bits exhausted")
        v = int(self.bits[self.bitpos : self.bitpos + k] or "0", 2)
        self.bitpos += k
        return v

    def read(self, n: int, t) -> list[int]:
        ts = [t] * n if isinstance(t, int) else list(t)
        if any(not 0 <= x < N_TABLES for x in ts):
            raise ValueError("table index out of range")
        order = sorted(range(n), key=lambda i: ts[i])
        runs: dict[int, list[int]] = {}
        for i in order:
            runs.setdefault(ts[i], []).append(i)
        toks = {}
        for t, run in runs.items():  # §3.5: per run (ascending t), its zero flags, then its non-zero tokens
            flags = [self.symbol(*TABLES[t][0]) for _ in run]
            for i, flag in zip(run, flags, strict=True):
                toks[i] = self.symbol(*TABLES[t][1]) + 1 if flag else 0
        out = [0] * n
        for i in order:
            tok = toks[i]
            if tok == 0:
                continue
            c = (tok + 1) // 2
            if c <= 15:
                m = c
            else:
                k = 4 + (c - 16) // 2
                m = (1 << k) + ((c - 16) % 2) * (1 << (k - 1)) + self.bitfield(k - 1)
            out[i] = -m if tok % 2 == 0 else m
        return out

    def finish(self) -> None:
        if self.head != 0 or self.stack:
            raise ValueError("rANS stream not exhausted")
        rest = self.bits[self.bitpos :]
        if len(rest) >= 8 or "1" in rest:
            raise ValueError("bad extra-bit padding")


def framing(data: bytes) -> int:
    """§2: the first major of the file's framing, told by the 4 bytes after the signature: "HEAD" for
    major 7 (4-letter types); two zero bytes last for majors 2 to 6 (u32 length, type, payload, CRC);
    else 8 (1-letter types)."""
    if data[8:12] == b"HEAD":
        return SMALL
    return 2 if data[10:12] == b"\0\0" else LETTER


def chunks(data: bytes):
    if data[:8] != SIGNATURE:
        raise ValueError("bad signature")
    kind = framing(data)
    if kind == 2:
        yield from legacy_chunks(data)
        return
    width = 1 if kind == LETTER else 4
    pos, listed = 8, []
    while True:
        ctype = data[pos : pos + width]
        if len(ctype) < width or not ctype.isalpha() or not ctype.isascii():
            raise ValueError("bad chunk")
        name = LETTERS.get(ctype.decode(), ctype.decode()) if kind == LETTER else ctype.decode()
        r = Reader(data[pos + width : pos + width + 9])
        length = r.varint()
        start = pos + width + r.pos
        if length >= 2**31 or length > len(data) - start:
            raise ValueError("bad chunk")
        listed.append((name, data[start : start + length]))
        pos = start + length
        if name == "BEND":
            if length != 4 or pos != len(data):
                raise ValueError("bad end")
            if zlib.crc32(data[: pos - 4]) != struct.unpack_from("<I", data, pos - 4)[0]:
                raise ValueError("CRC mismatch")
            yield from listed
            return


def legacy_chunks(data: bytes):
    pos = 8
    while True:
        if len(data) - pos < 12:
            raise ValueError("truncated")
        length = struct.unpack_from("<I", data, pos)[0]
        ctype = data[pos + 4 : pos + 8]
        if not ctype.isalpha() or length > len(data) - pos - 12:
            raise ValueError("bad chunk")
        payload = data[pos + 8 : pos + 8 + length]
        if zlib.crc32(ctype + payload) != struct.unpack_from("<I", data, pos + 8 + length)[0]:
            raise ValueError("CRC mismatch")
        yield ctype.decode(), payload
        pos += 12 + length
        if ctype == b"BEND":
            if length or pos != len(data):
                raise ValueError("bad end")
            return


def band(u: int, length: int) -> int:
    return 0 if u == 0 else 1 + class_of((u * 1024) // length)


def householder(coords: list[np.ndarray], d: int) -> np.ndarray:
    q = np.eye(d)
    for k, x in enumerate(coords):
        nx = np.sqrt(x @ x)
        u = x / nx if nx > 0 else np.eye(d - k)[0]
        w = u.copy()
        w[0] -= 1
        if w @ w > 0:
            t = q[:, k:]
            q[:, k:] = t - (2 / (w @ w)) * np.outer(t @ w, w)
    return q[:, : len(coords)]


def dct_basis(length: int, kt: int) -> np.ndarray:
    f = np.arange(length)[:, None]
    u = np.arange(kt)[None, :]
    theta = np.sqrt(2 / length) * np.cos(np.pi * (2 * f + 1) * u / (2 * length))
    if kt:
        theta[:, 0] = 1 / np.sqrt(length)
    return theta


# --- §12 channel blocks ---------------------------------------------------------------------------


def zstd_exact(blob: bytes, size: int) -> bytes:
    """One zstd frame that decompresses to exactly ``size`` bytes, nothing after it.

    SPEC: §12/§13 say "a zstd frame" of ``size`` bytes without saying that nothing
    may follow it inside the declared size (the library accepts trailing bytes).
    """
    try:
        out = zstandard.ZstdDecompressor().decompress(blob, max_output_size=max(size, 1), allow_extra_data=False)
    except zstandard.ZstdError as exc:
        raise ValueError(f"bad zstd frame: {exc}") from exc
    if len(out) != size:
        raise ValueError("zstd frame of the wrong size")
    return out


def unshuffle(blob: bytes, n: int, dtype: str) -> np.ndarray:
    """Undo the byte-plane shuffle of §12: byte 0 of every value, then byte 1, ..."""
    width = np.dtype(dtype).itemsize
    planes = np.frombuffer(blob, dtype=np.uint8).reshape(width, n)
    return np.ascontiguousarray(planes.T).view(dtype).reshape(n)


def wrap(x: np.ndarray) -> np.ndarray:
    """§12: ``((x + 2^31) mod 2^32) - 2^31`` on int64 (exact modulo 2^32 even after int64 wrap-around)."""
    return ((x + HALF_WORD) % WORD) - HALF_WORD


def integrate(e: np.ndarray, k: int) -> np.ndarray:
    """§12: ``k`` times replace the sequence by ``wrap`` of its running sum."""
    out = np.asarray(e, dtype=np.int64)
    for _ in range(k):
        out = wrap(np.cumsum(out, dtype=np.int64))
    return out


def ordered_to_float32(o: np.ndarray) -> np.ndarray:
    """§12 ``float32(o)``: the float32 whose bit pattern is the order-preserving integer ``o`` (int32 range)."""
    o = np.asarray(o, dtype=np.int64)
    if ((o < -HALF_WORD) | (o >= HALF_WORD)).any():
        raise ValueError("order-preserving integer outside int32")
    bits = np.where(o >= 0, o, (-o - 1) | SIGN_BIT).astype(np.uint32)
    return bits.view(np.float32)


def float32_to_ordered(f: np.ndarray) -> np.ndarray:
    """The order-preserving integer of float32 values (inverse of :func:`ordered_to_float32`)."""
    bits = np.asarray(f, dtype=np.float32).view(np.uint32).astype(np.int64)
    return np.where(bits & SIGN_BIT, -(bits & MAGNITUDE_BITS) - 1, bits)


class ChannelHeader:
    """The per-channel fields of a channel block."""

    def __init__(self, r: Reader):
        self.mode = r.unpack("B")
        if self.mode not in (MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY):
            raise ValueError("bad channel mode")
        self.scale, self.gen = r.finite(), r.finite()
        self.offset = r.unpack("q")


class ChannelBlock:
    """A decoded channel block: ``values`` (C, N) float64 and how each channel was coded."""

    def __init__(self, values: np.ndarray, layout: list[tuple[int, int, int]]):
        self.values = values
        #: (mode, coding, prediction order, hold) per channel.
        self.layout = layout


def read_channel_block(r: Reader, major: int = MAJORS[-1]) -> ChannelBlock:
    """§12: a channel block from ``r`` (which goes on after it), of a file of format ``major``."""
    n_channels, n_samples = r.varint(), r.varint()
    # SPEC: no bound ties C x N to the file size (§15): a few kB of rANS zeros can declare
    # 2^31 samples. This decoder only checks the limits the spec states.
    if n_channels > MAX_CHANNELS or n_samples >= MAX_CHANNEL_SAMPLES:
        raise ValueError("channel block too large")
    if n_channels * 17 > r.remaining():
        raise ValueError("channel headers past the end")
    heads = [ChannelHeader(r) for _ in range(n_channels)]
    sb = SymbolBlock(r, major)
    orders = sb.read(n_channels, FIXED)
    codings = sb.read(n_channels, FIXED)
    tabs = sb.read(n_channels, FIXED)
    dsizes = sb.read(n_channels, FIXED)
    _check_channel_fields(heads, orders, codings, tabs, dsizes, n_samples, major)
    holds, phases = [1] * n_channels, [0] * n_channels
    if major >= PCODEC_MAJOR:  # §12: the holds, from 5.0
        (t_hold,) = table_indices(sb.read(1, FIXED))
        holds = [h + 1 for h in sb.read(n_channels, t_hold)]
        phases = sb.read(n_channels, t_hold)
        for h, hold, phase in zip(heads, holds, phases, strict=True):
            if not 1 <= hold <= MAX_HOLD or not 0 <= phase < hold or (h.mode == MODE_RAW and hold != 1):
                raise ValueError("bad channel hold")
    # G[c]: the integers a channel stores (one per group of held samples)
    stored = [0 if n_samples == 0 else (n_samples - 1 + p) // h + 1 for h, p in zip(holds, phases, strict=True)]
    dict_channels = [c for c, h in enumerate(heads) if h.mode == MODE_DICTIONARY]
    dtables = table_indices(sb.read(len(dict_channels), FIXED))
    dictionaries = {c: integrate(sb.read(dsizes[c], t), 1) for c, t in zip(dict_channels, dtables, strict=True)}
    ints: dict[int, np.ndarray] = {}
    for c, h in enumerate(heads):
        if h.mode != MODE_RAW and codings[c] == CODING_TOKENS:
            ints[c] = integrate(sb.read(stored[c], tabs[c]), orders[c])
    sb.finish()
    out = np.empty((n_channels, n_samples), dtype=np.float64)
    for c, h in enumerate(heads):
        if h.mode == MODE_RAW:  # SPEC: order, coding and table of a raw channel are not used
            out[c] = _zstd_values(r, n_samples, "<f8")
            continue
        if codings[c] == CODING_ZSTD:
            ints[c] = integrate(_zstd_values(r, stored[c], "<i4"), orders[c])
        elif codings[c] == CODING_PCODEC:
            ints[c] = _pcodec_ints(r, stored[c], h.mode)
        per_sample = ints[c][(np.arange(n_samples) + phases[c]) // holds[c]]  # r[g(i)]
        out[c] = _samples(h, per_sample, dictionaries.get(c))
    return ChannelBlock(out, [(h.mode, codings[c], orders[c], holds[c]) for c, h in enumerate(heads)])


def _check_channel_fields(heads, orders, codings, tabs, dsizes, n_samples: int, major: int) -> None:
    for h, order, coding, table, dsize in zip(heads, orders, codings, tabs, dsizes, strict=True):
        if not 0 <= order <= MAX_ORDER or coding not in (CODING_TOKENS, CODING_ZSTD, CODING_PCODEC):
            raise ValueError("bad channel order or coding")
        pcodec_misused = major < PCODEC_MAJOR or h.mode not in (MODE_LATTICE, MODE_FLOAT32) or order != 0
        if coding == CODING_PCODEC and h.mode != MODE_RAW and pcodec_misused:  # (a raw channel's coding: unused)
            raise ValueError("pcodec codes lattice or float32 channels at order 0, from format 5.0")
        if not 0 <= table < N_TABLES or not 0 <= dsize <= n_samples:
            raise ValueError("bad channel table or dictionary size")
        if (dsize > 0) != (h.mode == MODE_DICTIONARY):
            raise ValueError("dictionary size > 0 exactly for mode 3")


def _pcodec_ints(r: Reader, n: int, mode: int) -> np.ndarray:
    """§12 coding 2: a Pco standalone file of exactly n int32 (mode 0) or float32 numbers (mode 1)."""
    import pcodec.standalone  # (Pco's own decoder: its format is Pco's specification)

    blob = r.take(r.varint())
    numbers = np.empty(n, dtype=np.int32 if mode == MODE_LATTICE else np.float32)
    try:
        progress = pcodec.standalone.simple_decompress_into(bytes(blob), numbers)
    except BaseException as exc:  # (a Rust panic is a BaseException)
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise ValueError(f"bad pcodec file: {exc}") from exc
    if progress.n_processed != n or not progress.finished:
        raise ValueError("pcodec file does not hold exactly N numbers")
    return numbers.astype(np.int64) if mode == MODE_LATTICE else float32_to_ordered(numbers)


def _zstd_values(r: Reader, n: int, dtype: str) -> np.ndarray:
    size = r.varint()
    blob = zstd_exact(r.take(size), n * np.dtype(dtype).itemsize)
    return unshuffle(blob, n, dtype)


def _samples(h: ChannelHeader, ints: np.ndarray, dictionary: np.ndarray | None) -> np.ndarray:
    """The sample formulas of §12, each step in binary64."""
    if h.mode == MODE_LATTICE:
        # SPEC: "each step in binary64" read literally: f64(r) - f64(offset). The library
        # subtracts in int64 first; they differ only when |offset| > 2^53.
        return ((ints.astype(np.float64) - np.float64(h.offset)) * h.scale) * h.gen
    if h.mode == MODE_DICTIONARY:
        if ((ints < 0) | (ints >= len(dictionary))).any():
            raise ValueError("dictionary index out of range")
        ints = dictionary[ints]
    return (ordered_to_float32(ints).astype(np.float64) * h.scale) * h.gen


# --- §13 PARM, ANLG, PMET ------------------------------------------------------------------------


def read_parameters(payload: bytes) -> list[dict]:
    """§13 ``PARM`` as JSON-friendly groups, in file order.

    Each group is ``{"name", "description", "locked", "parameters"}`` and each
    parameter ``{"name", "type", "description", "locked", "value"}`` plus, for
    non-char types, ``"dimensions"``. ``value`` is the list of strings (char)
    or the flat list of numbers in stored order (first dimension fastest).
    """
    r = Reader(payload)
    size = r.varint()
    if size > MAX_PARAMETER_BYTES:
        raise ValueError("parameter blob too large")
    blob = Reader(zstd_exact(r.take(r.remaining()), size))
    groups = []
    for _ in range(blob.varint()):
        name, description, locked = blob.text(), blob.text(), _flag(blob)
        params = [_read_parameter(blob) for _ in range(blob.varint())]
        groups.append({"name": name, "description": description, "locked": locked, "parameters": params})
    blob.done()
    return groups


def _flag(r: Reader) -> bool:
    """A ``locked`` byte. SPEC: values other than 0 and 1 are not forbidden; read as true."""
    return r.unpack("B") != 0


def _read_parameter(r: Reader) -> dict:
    name = r.text()
    code = r.unpack("B")
    if code not in PARAMETER_TYPES:
        raise ValueError("bad parameter type")
    kind = PARAMETER_TYPES[code]
    out = {"name": name, "type": kind, "description": r.text(), "locked": _flag(r)}
    if kind == TYPE_CHAR:
        n = r.varint()
        if n > r.remaining():
            raise ValueError("strings past the end")
        out["value"] = [r.text() for _ in range(n)]
        return out
    ndim = r.varint()
    if ndim > MAX_DIMENSIONS:
        raise ValueError("too many dimensions")
    dims = [r.varint() for _ in range(ndim)]
    count = math.prod(dims)
    if 8 * count > r.remaining():
        raise ValueError("parameter values past the end")
    fmt = "d" if kind == TYPE_FLOAT else "q"
    out["dimensions"] = dims
    out["value"] = [r.unpack(fmt) for _ in range(count)]
    return out


def read_analogs(payload: bytes, n_frames: int, major: int = MAJORS[-1]) -> ChannelBlock:
    """§13 ``ANLG``: (channels, samples), samples a multiple of F."""
    r = Reader(payload)
    out = read_channel_block(r, major)
    r.done()
    if out.values.shape[1] % n_frames:
        raise ValueError("analog samples are not a multiple of F")
    return out


def read_point_meta(payload: bytes, n_frames: int, n_markers: int, major: int = MAJORS[-1]) -> tuple[dict, dict]:
    """§13 ``PMET``: ``residuals`` (F, P) float64 and/or ``camera_masks`` (F, P) uint8, when present.

    Also returns the layout (§12) of each part's channel block.
    """
    r = Reader(payload)
    contents = r.unpack("B")
    if contents & ~(PMET_RESIDUALS | PMET_CAMERAS):
        raise ValueError("bad PMET contents")
    # SPEC: "absent residuals are -1 for missing samples and 0 otherwise" is read as what a
    # C3D writer puts in place of an absent part; only the parts present are returned.
    out, layout = {}, {}
    for bit, key in ((PMET_RESIDUALS, "residuals"), (PMET_CAMERAS, "camera_masks")):
        if contents & bit:
            br = Reader(r.take(r.varint()))
            block = read_channel_block(br, major)
            br.done()
            if block.values.shape != (n_markers, n_frames):
                raise ValueError("PMET block is not P channels of F samples")
            out[key] = block.values.T.copy()
            layout[key] = block.layout
    r.done()
    if "camera_masks" in out:  # SPEC: "integers 0..127" taken as a MUST
        masks = out["camera_masks"]
        if not ((masks >= 0) & (masks <= MAX_CAMERA_MASK) & (masks == np.floor(masks))).all():
            raise ValueError("camera masks are not integers 0..127")
        out["camera_masks"] = masks.astype(np.uint8)
    return out, layout


# --- §17 COPY ----------------------------------------------------------------------------------------


def apply_copies(
    payload: bytes, points: np.ndarray, valid: np.ndarray, major: int = MAJORS[-1]
) -> tuple[np.ndarray, np.ndarray]:
    """§17: the points with every copy filled in, and the validity including the copied samples."""
    n_frames, n_markers = valid.shape
    r = Reader(payload)
    step = r.finite()
    if not step > 0:
        raise ValueError("copy step")
    sb = SymbolBlock(r, major)
    (n,) = sb.read(1, FIXED)
    if not 1 <= n <= n_frames * n_markers:
        raise ValueError("copy count")
    tabs = table_indices(sb.read(COPY_FIELDS, FIXED))
    fields = []
    for t in tabs:
        deltas, value = sb.read(n, t), 0
        column = []
        for x in deltas:
            value += x
            column.append(value)
        fields.append(column)
    sb.finish()
    r.done()
    out, filled = points.copy(), valid.copy()
    total = 0
    for c in range(n):
        dst = fields[0][c]
        src, lag, start, count = fields[1][c] + dst, fields[2][c], fields[3][c], fields[4][c]
        offset = np.array([fields[5 + a][c] for a in range(3)], dtype=np.float64) * step
        total += count
        if not (0 <= dst < n_markers and 0 <= src < n_markers and count >= 1 and total <= n_frames * n_markers):
            raise ValueError("copy markers or count")
        if not (start >= 0 and start + count <= n_frames and start + lag >= 0 and start + lag + count <= n_frames):
            raise ValueError("copy frames")
        if not np.isfinite(offset).all():
            raise ValueError("copy offset")
        rows, src_rows = slice(start, start + count), slice(start + lag, start + lag + count)
        if filled[rows, dst].any() or not valid[src_rows, src].all():
            raise ValueError("copy destination not missing, copied twice, or source not valid")
        out[rows, dst] = points[src_rows, src] + offset
        filled[rows, dst] = True
    return out, filled


# --- §14 EXAC --------------------------------------------------------------------------------------


def apply_exact(
    payload: bytes, points: np.ndarray, valid: np.ndarray, mm_per_unit: float, major: int = MAJORS[-1]
) -> tuple[np.ndarray, tuple[int, int]]:
    """§14: the points (F, P, 3 mm) with ``EXAC`` applied, and (kind, n positions listed).

    ``valid`` is the (F, P) mask of §7; ``major`` the file's format major (§16).
    """
    r = Reader(payload)
    kind = r.unpack("B")
    escapes, kind = kind >= 0x80, kind & 0x7F  # §14: bit 7, residuals escaped after the symbol block
    if kind not in (KIND_LATTICE, KIND_FLOAT32, KIND_MAX_ERROR, KIND_FLOAT32_LATTICE):
        raise ValueError("bad EXAC kind")
    if (escapes and kind == KIND_MAX_ERROR) or (kind == KIND_FLOAT32_LATTICE and major < FLOAT32_LATTICE):
        raise ValueError("bad EXAC kind")
    q = r.finite()
    if kind != KIND_FLOAT32 and not q > 0:
        raise ValueError("EXAC step must be > 0")
    # SPEC: "in frame order, then marker order" read as frame-major (all markers of frame 0 first).
    frames, markers = np.nonzero(valid)
    n_valid = len(frames)
    sb = SymbolBlock(r, major)
    n, t_positions, t_tables = sb.read(3, FIXED)
    table_indices([t_positions, t_tables])
    limit = n_valid if kind == KIND_MAX_ERROR else 3 * n_valid
    if not 0 <= n <= limit:
        raise ValueError("too many EXAC positions")
    positions = _positions(sb.read(n, t_positions), limit)
    tabs = np.array(table_indices(sb.read(3 * points.shape[1], t_tables)), dtype=np.int64).reshape(-1, 3)
    decoded = points[frames, markers]  # (V, 3) mm
    if kind == KIND_MAX_ERROR:
        # SPEC: §14 says "x + c q (times mm_per_unit)" with x in the source's units; the
        # library (and its encoder, whose q = 2 bound / sqrt(3) is in mm) corrects in mm. The
        # vector max-error-metres tells them apart; this follows the library.
        corr = np.array(sb.read(3 * n, tabs[markers[positions]].reshape(-1).tolist()), dtype=np.float64)
        decoded[positions] = decoded[positions] + corr.reshape(n, 3) * q
    else:
        e = np.array(sb.read(3 * n_valid, tabs[markers].reshape(-1).tolist()), dtype=np.int64)
        sb.finish()
        if escapes:
            count, at = r.varint(), -1
            if not 1 <= count <= 3 * n_valid:
                raise ValueError("bad EXAC escape count")
            for _ in range(count):
                at += 1 + r.varint()
                z = r.varint()
                if at >= 3 * n_valid or e[at] != 0 or z >= 2**35:
                    raise ValueError("bad EXAC escape")
                e[at] = z // 2 if z % 2 == 0 else -(z + 1) // 2
        ties = np.zeros(3 * n_valid, dtype=bool)
        ties[positions] = True
        decoded = _lossless(kind, decoded / mm_per_unit, q, ties.reshape(n_valid, 3), e.reshape(n_valid, 3))
        decoded = decoded * mm_per_unit
    if kind == KIND_MAX_ERROR:
        sb.finish()
    r.done()
    out = points.copy()
    out[frames, markers] = decoded
    return out, (kind, n)


def _positions(gaps: list[int], limit: int) -> np.ndarray:
    """Positions ``p[j] = p[j-1] + 1 + g[j]`` (``p[-1] = -1``), each below ``limit``."""
    # SPEC: §14 does not say g >= 0 (§6 does for marker gaps); negative gaps would list a
    # sample twice or out of order, so they are refused.
    if any(g < 0 for g in gaps):
        raise ValueError("negative position gap")
    positions = np.cumsum(np.array(gaps, dtype=np.int64) + 1) - 1
    if len(positions) and positions[-1] >= limit:
        raise ValueError("EXAC position out of range")
    return positions


def _lossless(kind: int, x: np.ndarray, q: float, ties: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Kinds 0, 1 and 3: prediction (rounded down at ties) plus the integer residuals."""
    if kind in (KIND_LATTICE, KIND_FLOAT32_LATTICE):
        nearest = np.floor(x / q + 0.5)
        down = np.floor(x / q)
        prediction = np.where(ties, down, nearest)
        # SPEC: §14 sets no range for the lattice integers; beyond 2^53 they are not exact
        # (and a tiny q overflows int64): refused here.
        if not (np.abs(prediction) < MAX_EXACT_INTEGER).all():
            raise ValueError("lattice prediction out of range")
        lattice = (prediction.astype(np.int64) + e).astype(np.float64) * q
        if kind == KIND_LATTICE:
            return lattice
        with np.errstate(over="ignore"):  # (beyond float32: inf, which the caller refuses)
            return lattice.astype(np.float32).astype(np.float64)  # IEEE round-half-even
    with np.errstate(over="ignore"):  # SPEC: x beyond the float32 range is not covered
        nearest = x.astype(np.float32)  # IEEE round-half-even
    down = np.where(nearest.astype(np.float64) > x, np.nextafter(nearest, np.float32(-np.inf)), nearest)
    prediction = float32_to_ordered(np.where(ties, down, nearest))
    return ordered_to_float32(prediction + e).astype(np.float64)


# --- §4-§10 and the whole file --------------------------------------------------------------------


def _head_number(r: Reader) -> float:
    """§4: a HEAD number stored as a varint, 1 .. 2^32 - 1."""
    value = r.varint()
    if not 1 <= value < HEAD_NUMBER_LIMIT:
        raise ValueError("bad HEAD number")
    return float(value)


def read_labels(payload: bytes, n_markers: int, major: int) -> list[str]:
    """§5: the P labels, a text list or front codes in a packed string (before 6.0: one zstd frame)."""
    r = Reader(payload)
    if major < 6:
        size = r.varint()
        blob = zstandard.ZstdDecompressor().decompress(r.take(len(r.data) - r.pos), max_output_size=size)
        if len(blob) != size:
            raise ValueError("labels size")
        coding = 0
    else:
        coding = r.unpack("B")
        blob = _packed(r)
        r.done()
    if coding not in (0, 1, 2) or (coding == 2 and major < SMALL):
        raise ValueError("unknown label coding")
    lr = Reader(blob)
    codes = [lr.varint() for _ in range(n_markers)] if coding == 2 else None
    if coding == 2:  # §5: the codes, then every suffix ended by a newline
        rest = lr.take(lr.remaining())
        if rest and not rest.endswith(b"\n"):
            raise ValueError("label suffixes must end with a newline")
        suffixes = rest.split(b"\n")[:-1] if rest else []
        if len(suffixes) != sum(1 for c in codes if c):
            raise ValueError("label suffixes do not match the codes")
        suffixes.reverse()
    labels, prev = [], b""
    for i in range(n_markers):
        if coding == 0:
            label = lr.take(lr.varint())
        else:
            c = lr.varint() if codes is None else codes[i]
            if c == 0:
                digits = len(prev) - len(prev.rstrip(b"0123456789"))
                if not digits:
                    raise ValueError("next number after a label without a trailing number")
                label = prev[:-digits] + str(int(prev[-digits:]) + 1).zfill(digits).encode()
            else:
                if c - 1 > len(prev):
                    raise ValueError("shared prefix longer than the previous label")
                label = prev[: c - 1] + (lr.take(lr.varint()) if codes is None else suffixes.pop())
        if len(label) > 4096:
            raise ValueError("label too long")
        labels.append(label.decode("utf-8"))  # (UnicodeDecodeError is a ValueError)
        prev = label
    lr.done()
    return labels


def _head(payload: bytes, file_size: int, kind: int) -> tuple:
    """§4 HEAD: (major, F, P, rate, first frame, mm per unit, units); ``kind``: the file's framing (§2)."""
    r = Reader(payload)
    major, _minor = (r.unpack("B"), r.unpack("B")) if kind == LETTER else (r.unpack("H"), r.unpack("H"))
    if major not in MAJORS:
        raise ValueError("unsupported version")
    if kind != (LETTER if major >= LETTER else SMALL if major >= SMALL else 2):
        raise ValueError("framing of another major")
    if major >= COMPACT:
        n_frames, n_markers, flags = r.varint(), r.varint(), r.unpack("B")
        known = 63 if major >= LETTER else 15 if major >= SMALL else 7
        unit = (flags >> 4) & 3  # §4 (8.0): 1 mm, 2 m, 3 cm, neither the scale nor the name stored
        if flags & ~known or flags & 9 == 9 or (unit and flags & 2) or n_frames >= HEAD_NUMBER_LIMIT:
            raise ValueError("bad HEAD")
        rate = _head_number(r) if flags & 1 else r.unpack("f" if flags & 8 else "d")
        if flags & 4:
            z = r.varint()
            first_frame = z // 2 if z % 2 == 0 else -(z + 1) // 2
        else:
            first_frame = r.unpack("q")
        if unit:
            units, mm_per_unit = {1: ("mm", 1.0), 2: ("m", 1000.0), 3: ("cm", 10.0)}[unit]
        else:
            mm_per_unit = _head_number(r) if flags & 2 else r.unpack("d")
    else:
        n_frames, n_markers, unit = r.unpack("I"), r.unpack("I"), 0
        rate, first_frame, mm_per_unit = r.unpack("d"), r.unpack("q"), r.unpack("d")
    if not (math.isfinite(rate) and rate > 0 and math.isfinite(mm_per_unit) and mm_per_unit > 0):
        raise ValueError("bad rate or units")
    if not unit:
        units = r.text()
    r.done()
    if n_frames < 1 or n_markers > 65535 or 3 * n_frames * n_markers > 65536 * file_size + 2**20:
        raise ValueError("bad sizes")
    return major, n_frames, n_markers, rate, first_frame, mm_per_unit, units


def _mask(payload: bytes, n_frames: int, pm: int, major: int) -> np.ndarray:
    """§7 MASK: the (F, Pm) valid samples; an empty payload (8.0) means all of them."""
    if major >= LETTER and not payload:
        return np.ones((n_frames, pm), dtype=bool)
    r = Reader(payload)
    sb = SymbolBlock(r, major)
    t_count, t_valid, t_gap = table_indices(sb.read(3, FIXED))
    counts = [c + 1 for c in sb.read(pm, t_count)]
    if any(c > n_frames + 1 for c in counts):
        raise ValueError("run count")
    last_valid = [(c - 1) % 2 == 0 for c in counts]
    nv = sum((c + 1) // 2 - lv for c, lv in zip(counts, last_valid, strict=True))
    ng = sum(c // 2 - (1 - lv) for c, lv in zip(counts, last_valid, strict=True))
    valid_runs = iter(sb.read(nv, t_valid))
    gap_runs = iter(g + 1 for g in sb.read(ng, t_gap))
    sb.finish()
    r.done()
    mask = np.zeros((n_frames, pm), dtype=bool)
    for i, c in enumerate(counts):
        runs = [next(valid_runs) if j % 2 == 0 else next(gap_runs) for j in range(c - 1)]
        if any(x < 0 for x in runs) or any(x < 1 for x in runs[1:]):
            raise ValueError("bad run")
        runs.append(n_frames - sum(runs))
        if runs[-1] < 1:
            raise ValueError("runs exceed F")
        f = 0
        for j, run in enumerate(runs):
            mask[f : f + run, i] = j % 2 == 0
            f += run
    return mask


def decode(data: bytes) -> dict:
    listed = list(chunks(data))
    if len(listed) > 1 and listed[1][0] == "FILE":
        return decode_stored(listed, len(data), framing(data))
    parts = _chunk_parts(data)

    major, n_frames, n_markers, rate, first_frame, mm_per_unit, units = _head(
        parts["HEAD"][0], len(data), framing(data)
    )
    if major == 2 and "COPY" in parts:
        raise ValueError("COPY in a 2.x file")
    if "COPY" in parts and "EXAC" in parts:
        raise ValueError("COPY and EXAC together")

    labels = read_labels(parts["LABL"][0], n_markers, major)  # §5

    r = Reader(parts["MODL"][0])  # §6
    kind, flags = r.unpack("B"), r.unpack("B")
    if kind != 0 or flags & ~(7 if major >= SMALL else 3):
        raise ValueError("bad model kind or flags")
    stride = 3 if flags & 4 else 1  # §6: levels predicted from the row 3 above (7.0 flag bit 2)
    adaptive = bool(flags & 2)
    step = r.unpack("f" if major >= SMALL else "d")
    if not (math.isfinite(step) and step > 0):
        raise ValueError("bad coefficient step")
    sb = SymbolBlock(r, major)
    pm, ks, ns, n_p, n_g, t_marker, t_length, t_p, t_b, t_gain = sb.read(10, FIXED)
    table_indices([t_marker, t_length, t_p, t_b, t_gain])
    d = 3 * pm
    if not (0 <= pm <= n_markers and 0 <= ks <= d and 1 <= ns <= n_frames and 1 <= n_p <= 29 and 1 <= n_g <= 29):
        raise ValueError("bad model header")
    gaps = sb.read(pm, t_marker)
    modelled, prev = [], -1
    for g in gaps:
        if g < 0:
            raise ValueError("bad marker gap")
        prev += 1 + g
        modelled.append(prev)
    if modelled and modelled[-1] >= n_markers:
        raise ValueError("marker index")
    lengths = sb.read(ns, t_length)
    if min(lengths) < 1 or sum(lengths) != n_frames:
        raise ValueError("segment lengths")
    dp = sb.read(ks * n_p, t_p)
    level_p = np.array(dp, dtype=np.int64).reshape(ks, n_p)
    for k in range(stride, ks):
        level_p[k] += level_p[k - stride]
    level_p += FIXED
    level_b = np.cumsum(np.array(sb.read(N_BANDS, t_b), dtype=np.int64))
    if np.abs(level_p).max(initial=0) > LEVEL_LIMIT or np.abs(level_b).max(initial=0) > LEVEL_LIMIT:
        raise ValueError("levels")
    sb.finish()
    r.done()

    mask = _mask(parts["MASK"][0], n_frames, pm, major)

    r = Reader(parts["SHAP"][0])  # §8
    kind = r.unpack("B")
    if major >= SMALL:  # f32 steps, none for the identity basis
        mean_step, basis_step = r.unpack("f"), (1.0 if kind == 0 else r.unpack("f"))
    else:
        mean_step, basis_step = r.unpack("d"), r.unpack("d")
    sb = SymbolBlock(r, major)
    (t_mean,) = table_indices(sb.read(1, FIXED))
    m = sb.read(d, t_mean)
    if major >= COMPACT:  # differences from the previous marker's same axis
        for i in range(3, d):
            m[i] += m[i - 3]
    mean = np.array(m, dtype=np.float64) * mean_step
    if adaptive and kind != 0:
        raise ValueError("mask-adaptive runs need the identity basis")
    if kind == 0:
        if ks != d:
            raise ValueError("identity needs Ks = D")
        basis = np.eye(d)
    elif kind in (1, 2, 3):
        if kind == 3 and major == 2:
            raise ValueError("shape kind 3 in a 2.x file")
        groups = [(pm, ks)]  # (markers, columns) per group
        owner = [0]  # the group whose stored block each group uses
        if kind in (2, 3):
            (n_groups,) = sb.read(1, FIXED)
            if not 2 <= n_groups <= pm:
                raise ValueError("group count")
            markers, cols = sb.read(n_groups, FIXED), sb.read(n_groups, FIXED)
            if min(markers) < 1 or sum(markers) != pm or sum(cols) != ks:
                raise ValueError("group sizes")
            if any(not 0 <= c <= 3 * n for n, c in zip(markers, cols, strict=True)):
                raise ValueError("group columns")
            groups = list(zip(markers, cols, strict=True))
            owner = list(range(n_groups))
            if kind == 3:
                src = sb.read(n_groups, FIXED)
                owner = [g - v for g, v in enumerate(src)]
                for g, o in enumerate(owner):
                    if src[g] < 0 or o < 0 or src[o] != 0 or markers[o] != markers[g] or cols[g] > cols[o]:
                        raise ValueError("group source")
        stored = [g for g, o in enumerate(owner) if o == g]
        n_stored = sum(groups[g][1] for g in stored)
        if major >= LETTER:  # exponents and scales (table + 4 x exponent) as deltas, each with its table
            t_exp, t_scale = table_indices(sb.read(2, FIXED))
            exps = list(itertools.accumulate(sb.read(n_stored, t_exp)))
            scales = list(itertools.accumulate(sb.read(n_stored, t_scale)))
            tabs = [c - 4 * e for c, e in zip(scales, exps, strict=True)]
        else:
            exps = sb.read(n_stored, FIXED)
            tabs = sb.read(n_stored, FIXED)
        if any(abs(e) > 60 for e in exps):
            raise ValueError("exponent")
        tabs = table_indices(tabs)
        sizes = [3 * groups[g][0] - j for g in stored for j in range(groups[g][1])]
        values = sb.read(sum(sizes), [t for t, n in zip(tabs, sizes, strict=True) for _ in range(n)])
        coords, pos = [], 0
        for k, n in enumerate(sizes):
            coords.append(np.array(values[pos : pos + n], dtype=np.float64) * (basis_step * 2.0 ** exps[k]))
            pos += n
        blocks, pos = {}, 0
        for g in stored:  # stored blocks, their columns in group order
            n, c = groups[g]
            blocks[g] = householder(coords[pos : pos + c], 3 * n)
            pos += c
        basis = np.zeros((d, ks))  # block diagonal: group g's rows 3 M[g].., columns K[g]..
        row = col = 0
        for (n, c), o in zip(groups, owner, strict=True):
            basis[row : row + 3 * n, col : col + c] = blocks[o][:, :c]
            row, col = row + 3 * n, col + c
    else:
        raise ValueError("shape kind")
    sb.finish()
    r.done()

    starts = [sum(lengths[:s]) for s in range(ns)]
    coefs: dict[int, tuple[int, list[int]]] = {}
    for payload in parts.get("COEF", []):  # §9
        r = Reader(payload)
        first_seg, count = r.varint(), r.varint()
        if first_seg + count > ns:
            raise ValueError("segment index")
        for s in range(first_seg, first_seg + count):
            if s in coefs:
                raise ValueError("segment twice")
            br = Reader(r.take(r.varint()))
            sb = SymbolBlock(br, major)
            if adaptive:
                coefs[s] = _run_segment(sb, n_g, t_gain, mask[starts[s] : starts[s] + lengths[s]], level_p, level_b)
                sb.finish()
                br.done()
                continue
            (kt,) = sb.read(1, FIXED)
            if not 0 <= kt <= lengths[s]:
                raise ValueError("Kt")
            gains = sb.read(n_g, t_gain)
            if any(abs(g) > LEVEL_LIMIT for g in gains):
                raise ValueError("gain")
            tabs = []
            for u in range(kt):
                b = band(u, lengths[s])
                for k in range(ks):
                    t = level_p[k][(b * n_p) // 29] + level_b[b] + gains[(b * n_g) // 29]
                    tabs.append(min(max(int(t), 0), 95))
            coefs[s] = (kt, sb.read(kt * ks, tabs))
            sb.finish()
            br.done()
        r.done()
    if sorted(coefs) != list(range(ns)):
        raise ValueError("missing segments")

    points = np.full((n_frames, n_markers, 3), np.nan)  # §10
    start = 0
    for s, length in enumerate(lengths):
        if adaptive:
            for k, a, n, q in coefs[s]:
                x = dct_basis(n, n) @ (np.array(q, dtype=np.float64) * step) + mean[k]
                points[start + a : start + a + n, modelled[k // 3], k % 3] = x
            start += length
            continue
        kt, q = coefs[s]
        c = np.array(q, dtype=np.float64).reshape(kt, ks) * step
        x = dct_basis(length, kt) @ c @ basis.T + mean
        for i, m in enumerate(modelled):
            ok = mask[start : start + length, i]
            points[start : start + length, m][ok] = x[:, 3 * i : 3 * i + 3][ok]
        start += length
    valid = np.zeros((n_frames, n_markers), dtype=bool)
    valid[:, modelled] = mask
    if "COPY" in parts:  # §17
        points, valid = apply_copies(parts["COPY"][0], points, valid, major)
    exact = None
    if "EXAC" in parts:  # §14
        points, exact = apply_exact(parts["EXAC"][0], points, valid, mm_per_unit, major)
    if not np.isfinite(points[valid]).all():
        raise ValueError("not finite")
    out = _result(points, labels, rate, first_frame, units, mm_per_unit)
    out.update(_extras(parts, n_frames, n_markers, major))
    if exact is not None:
        out["layout"]["exact"] = exact
    return out


def _segment_runs(seg_mask: np.ndarray) -> list[tuple[int, int, int]]:
    """§9.2: (column k, first frame a, length n) of every run of a segment, in file order."""
    out = []
    for k in range(3 * seg_mask.shape[1]):
        f, length = 0, len(seg_mask)
        while f < length:
            if not seg_mask[f, k // 3]:
                f += 1
                continue
            a = f
            while f < length and seg_mask[f, k // 3]:
                f += 1
            out.append((k, a, f - a))
    return out


def _run_segment(sb: SymbolBlock, n_g: int, t_gain: int, seg_mask, level_p, level_b) -> list:
    """§9 with mask-adaptive runs: gains, then the coefficients of each run (§9.1 tables with band(u, n))."""
    gains = sb.read(n_g, t_gain)
    if any(abs(g) > LEVEL_LIMIT for g in gains):
        raise ValueError("gain")
    n_p = level_p.shape[1]
    runs = _segment_runs(seg_mask)
    tabs = []
    for k, _, n in runs:
        for u in range(n):
            b = band(u, n)
            t = level_p[k][(b * n_p) // 29] + level_b[b] + gains[(b * n_g) // 29]
            tabs.append(min(max(int(t), 0), 95))
    values = sb.read(len(tabs), tabs)
    out, pos = [], 0
    for k, a, n in runs:
        out.append((k, a, n, values[pos : pos + n]))
        pos += n
    return out


def _chunk_parts(data: bytes) -> dict[str, list[bytes]]:
    """Chunk payloads by type, with the chunk-level rules of §2 checked."""
    parts: dict[str, list[bytes]] = {}
    first = None
    for ctype, payload in chunks(data):
        first = first or ctype
        if ctype[0].isupper() and ctype not in CRITICAL:
            raise ValueError(f"unknown critical chunk {ctype}")
        parts.setdefault(ctype, []).append(payload)
    if first != "HEAD":
        raise ValueError("HEAD is not first")
    for name in ONCE:
        if len(parts.get(name, [])) != 1:
            raise ValueError(f"{name} must appear once")
    for name in AT_MOST_ONCE:
        if len(parts.get(name, [])) > 1:
            raise ValueError(f"{name} must appear at most once")
    return parts


def _extras(parts: dict[str, list[bytes]], n_frames: int, n_markers: int, major: int) -> dict:
    """The §13 chunks present in the file, and the layout of their channel blocks."""
    out: dict = {"layout": {}}
    if "PARM" in parts:
        out["parameters"] = read_parameters(parts["PARM"][0])
    if "ANLG" in parts:
        block = read_analogs(parts["ANLG"][0], n_frames, major)
        out["analogs"] = block.values
        out["layout"]["analogs"] = block.layout
    if "PMET" in parts:
        meta, layout = read_point_meta(parts["PMET"][0], n_frames, n_markers, major)
        out.update(meta)
        out["layout"].update(layout)
    if "evnt" in parts:
        out["header_events"] = read_header_events(parts["evnt"][0])
    if "CLAY" in parts:
        out["source_layout"] = read_source_layout(parts["CLAY"][0], n_frames, n_markers)
    if "stat" in parts:
        out["stats"] = read_stats(parts["stat"][-1], major)
    return out


def _packed(r: Reader) -> bytes:
    """§18 packed string: u8 method (0 stored, 1 zstd, 2 raw LZMA2 with a 2^23-byte dictionary), size, length."""
    method, size, length = r.unpack("B"), r.varint(), r.varint()
    blob = r.take(length)
    if method == 0 and length == size:
        return blob
    if method == 1:
        return zstd_exact(blob, size)
    if method == 2 and size <= (1 << 16) * (length + 1):
        d = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=[{"id": lzma.FILTER_LZMA2, "dict_size": 1 << 23}])
        out = d.decompress(blob, max_length=size)
        if len(out) == size and d.eof and not d.unused_data:
            return out
    if method == 3 and size <= 4096:
        return text_model(blob, size)
    raise ValueError("bad packed string")


def text_model(stream: bytes, size: int) -> bytes:
    """§3.6: ``size`` bytes of the order-3 context model, decoded from the rANS ``stream``."""
    sb = SymbolBlock(None, LETTER, stream)
    counts: dict[bytes, dict[int, int]] = {}  # context (its k bytes, k = 0 .. 3) -> byte -> count
    out = b""
    for i in range(size):
        excluded: set[int] = set()
        byte = None
        for k in range(min(3, i), -1, -1):
            seen = counts.get(out[i - k : i], {})
            offered = sorted(x for x in seen if x not in excluded)
            if not offered:
                continue
            total = sum(seen[x] for x in offered) + len(offered)
            freq = [(seen[x] << 24) // total for x in offered]
            freq.append((1 << 24) - sum(freq))  # the escape, last
            s = sb.symbol(freq, list(itertools.accumulate(freq, initial=0))[:-1])
            if s < len(offered):
                byte = offered[s]
                break
            excluded.update(offered)
        if byte is None:
            rest = [x for x in range(256) if x not in excluded]
            freq = [(1 << 24) // len(rest)] * len(rest)
            freq[-1] += (1 << 24) - sum(freq)
            byte = rest[sb.symbol(freq, list(itertools.accumulate(freq, initial=0))[:-1])]
        for k in range(min(3, i) + 1):
            seen = counts.setdefault(out[i - k : i], {})
            seen[byte] = seen.get(byte, 0) + 1
            if sum(seen.values()) > 1 << 13:
                for x in seen:
                    seen[x] = (seen[x] + 1) // 2
        out += bytes([byte])
    sb.finish()
    return out


def _planes(blob: bytes, n: int, width: int) -> np.ndarray:
    """§18 byte planes: byte k of word i at k n + i."""
    if len(blob) != n * width:
        raise ValueError("byte planes of the wrong size")
    b = np.frombuffer(blob, dtype=np.uint8).reshape(width, n).astype(np.uint64)
    return sum(b[k] << np.uint64(8 * k) for k in range(width)) if width else np.zeros(n, dtype=np.uint64)


def read_source_layout(payload: bytes, n_frames: int, n_markers: int) -> dict:
    """§18 ``CLAY``: the stored parts of the source C3D's layout (the prediction needs a C3D writer)."""
    r = Reader(payload)
    out = {"flags": r.unpack("B"), "processor": r.unpack("B"), "storage": r.unpack("B"), "analog_words": r.varint()}
    if out["flags"] & ~3 or out["processor"] not in (84, 85, 86) or out["storage"] not in (0, 1):
        raise ValueError("bad CLAY header")
    width = 2 if out["storage"] == 0 else 4
    out["prefix"], out["tail"] = _packed(r), _packed(r)
    fields = _planes(_packed(r), n_frames * n_markers, 2).reshape(n_markers, n_frames).T
    if out["storage"] == 1 and (fields > 0xFF00).any():
        raise ValueError("float field above 0xFF00")
    out["fields"] = fields.astype(np.uint16)
    out["hidden_mode"] = r.unpack("B")
    if out["hidden_mode"] not in (0, 1, 2) or (out["hidden_mode"] == 2 and out["flags"] & 1):
        raise ValueError("bad hidden mode")
    hidden = _packed(r) if out["hidden_mode"] != 2 else b""
    if len(hidden) % (3 * width):
        raise ValueError("hidden words are not three per missing sample")
    out["hidden"] = _planes(hidden, len(hidden) // width, width)
    e = Reader(_packed(r))
    n_words = n_frames * (4 * n_markers + out["analog_words"])
    count = e.varint()
    if count > n_words:
        raise ValueError("too many exceptions")
    positions = _positions([e.varint() for _ in range(count)], n_words)
    out["exceptions"] = (positions, _planes(e.take(count * width), count, width))
    e.done()
    r.done()
    return out


def read_stats(payload: bytes, major: int = MAJORS[-1]) -> dict:
    """§11 ``stat``: model and rule (from 8.0 with the spike flag and whether the encoder is bstcodec in
    one byte), alpha (from 7.0 only for rule 1), three f32, two varints, the encoder's name and (from
    4.0) the worst sample: ``worst_marker`` and ``worst_frame`` are -1 when not recorded."""
    r = Reader(payload)
    kinds = spike = 0
    if major >= LETTER:
        kinds = r.unpack("B")
        if kinds & ~31:
            raise ValueError("unknown stat kinds")
        out = {"model": kinds & 1, "rule": (kinds >> 1) & 3}
        spike = (kinds >> 3) & 1
    else:
        out = {"model": r.unpack("B"), "rule": r.unpack("B")}
    if out["model"] > 1 or out["rule"] > 3:
        raise ValueError("unknown model or rule in stat")
    out["alpha"] = r.unpack("f") if major < SMALL or out["rule"] == 1 else 0.0
    for name in ("rmse_mm", "max_error_mm", "target_rmse_mm"):
        out[name] = r.unpack("f")
    out.update(target_bytes=r.varint(), source_bytes=r.varint())
    text = r.text()
    if len(text.encode()) > MAX_TEXT_BYTES:
        raise ValueError("encoder name too long")
    out["encoder"] = ("bstcodec " if kinds & 16 else "") + text
    out.update(worst_marker=-1, worst_frame=-1, worst_spike=False)
    marker = frame = -1
    if r.remaining():  # SPEC: absent before 4.0
        marker, frame = r.varint() - 1, r.varint()
        if major < LETTER:
            spike = r.unpack("B")
    if spike > 1 or (marker < 0 and (frame > 0 or spike)):
        raise ValueError("bad worst sample in stat")
    if marker >= 0:
        out.update(worst_marker=marker, worst_frame=frame, worst_spike=bool(spike))
    r.done()
    return out


def read_header_events(payload: bytes) -> dict:
    """§13 ``evnt``: u16 key, u16 count, 18 x (f32 time, u8 display flag, 4-byte label)."""
    r = Reader(payload)
    out = {"key": r.unpack("H"), "count": r.unpack("H"), "times": [], "display": [], "labels": []}
    for _ in range(EVENT_SLOTS):
        out["times"].append(r.unpack("f"))
        out["display"].append(r.unpack("B"))
        out["labels"].append(r.take(4).decode("latin-1"))
    r.done()
    return out


def _result(points, labels, rate, first_frame, units, mm_per_unit) -> dict:
    """What :func:`decode` returns of every file."""
    return {
        "points": points,
        "labels": labels,
        "rate": rate,
        "first_frame": first_frame,
        "units": units,
        "mm_per_unit": mm_per_unit,
    }


def decode_stored(listed: list[tuple[str, bytes]], file_size: int, kind: int) -> dict:
    """§19 a stored file: HEAD, FILE, ancillary chunks, BEND. ``stored_source`` is the C3D file; its
    values are read with the ``c3d`` package (the C3D format defines them, not this one)."""
    if listed[0][0] != "HEAD" or any(t[0].isupper() for t, _ in listed[2:-1]):
        raise ValueError("a stored file is HEAD, FILE, ancillary chunks, BEND")
    major, n_frames, n_markers, rate, first_frame, mm_per_unit, units = _head(listed[0][1], file_size, kind)
    if major < STORED_MAJOR:
        raise ValueError("FILE before 6.0")
    r = Reader(listed[1][1])
    kind = r.unpack("B")
    if kind == 0:
        source = _packed(r)
    elif kind == 1:
        prefix, width, n = r.varint(), r.unpack("B"), r.varint()
        if width not in (2, 4):
            raise ValueError("bad FILE word size")
        blob = _packed(r)
        end = prefix + width * n
        if end > len(blob):
            raise ValueError("FILE data section past the end")
        words = _planes(blob[prefix:end], n, width).astype(f"<u{width}")
        source = blob[:prefix] + words.tobytes() + blob[end:]
    else:
        raise ValueError("unknown FILE filter")
    r.done()
    points, labels, c3d_rate, c3d_first, c3d_units = _c3d_points(source, mm_per_unit)
    if (points.shape[:2], c3d_rate, c3d_first, c3d_units) != ((n_frames, n_markers), rate, first_frame, units):
        raise ValueError("the stored C3D does not hold HEAD's frames, markers, rate, first frame and units")
    return {**_result(points, labels, rate, first_frame, units, mm_per_unit), "stored_source": source, "layout": {}}


def _c3d_points(source: bytes, mm_per_unit: float) -> tuple:
    """(F, P, 3) points in mm (NaN where the residual is negative), labels, rate, first frame (from 0)
    and units (POINT:UNITS, "mm" when empty), read by the ``c3d`` package."""
    import io
    import warnings

    import c3d

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = c3d.Reader(io.BytesIO(source))
            frames = [np.asarray(p, dtype=np.float64) for _, p, _ in reader.read_frames()]
            labels = [str(label).strip() for label in reader.point_labels]
            units = reader.get("POINT:UNITS")
            units = (units.string_value.strip() if units is not None else "") or "mm"
            rate, first = float(reader.point_rate), int(reader.first_frame) - 1  # (header word 4 counts from 1)
    except Exception as exc:  # noqa: BLE001 - whatever the c3d package cannot read is refused
        raise ValueError(f"the stored file is not a readable C3D: {exc}") from exc
    if not frames:
        raise ValueError("the stored C3D holds no frame")
    pts = np.stack(frames)
    xyz = pts[:, :, :3] * mm_per_unit
    xyz[pts[:, :, 3] < 0] = np.nan
    return xyz, labels, rate, first, units
