"""An independent decoder of the .bst format, written from spec/bst-format.md only.

It imports nothing from ``bstcodec``: it exists to show that the specification
is complete. It is slow (pure-Python rANS) and meant for the small files of
``spec/vectors``. ``decode(data) -> dict`` returns points (F, P, 3) in mm with
NaN for missing samples, labels, rate, first frame and units; it raises
``ValueError`` for anything the spec says a decoder must refuse.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import zstandard

SPEC = Path(__file__).resolve().parents[1] / "spec"
SIGNATURE = b"\x89BST\r\n\x1a\n"
FIXED = 48
N_BANDS = 29
LEVEL_LIMIT = 384


class Reader:
    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError("read past the end")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))[0]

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


def tables() -> list[tuple[list[int], list[int]]]:
    rows = (SPEC / "token_weights.csv").read_text().split()
    out = []
    for row in rows:
        freq = [int(v) + 1 for v in row.split(",")]
        assert sum(freq) == 1 << 24
        cum = [0]
        for f in freq:
            cum.append(cum[-1] + f)
        out.append((freq, cum))
    return out


TABLES = tables()


def class_of(m: int) -> int:
    if m <= 15:
        return m
    k = m.bit_length() - 1
    return 16 + 2 * (k - 4) + ((m >> (k - 1)) & 1)


class SymbolBlock:
    """§3: rANS tokens plus an extra-bit stream, read by successive reads."""

    def __init__(self, r: Reader):
        n = r.varint()
        words = list(struct.unpack(f"<{n}I", r.take(4 * n)))
        if n and words[-1] == 0:
            raise ValueError("rANS stream ends in a zero word")
        if n == 0:
            self.head, self.stack = 0, []
        elif n == 1:
            self.head, self.stack = words[0], []
        else:
            self.head, self.stack = (words[-1] << 32) | words[-2], words[:-2]
        raw = r.take(r.varint())
        self.bits = "".join(f"{b:08b}" for b in raw)
        self.bitpos = 0

    def token(self, t: int) -> int:
        freq, cum = TABLES[t]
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
        if any(not 0 <= x < 96 for x in ts):
            raise ValueError("table index out of range")
        order = sorted(range(n), key=lambda i: ts[i])
        toks = {i: self.token(ts[i]) for i in order}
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


def chunks(data: bytes):
    if data[:8] != SIGNATURE:
        raise ValueError("bad signature")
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


def decode(data: bytes) -> dict:
    parts: dict[str, list[bytes]] = {}
    first = None
    for ctype, payload in chunks(data):
        first = first or ctype
        if ctype[0].isupper() and ctype not in {"HEAD", "LABL", "MODL", "MASK", "SHAP", "COEF", "BEND"}:
            raise ValueError(f"unknown critical chunk {ctype}")
        parts.setdefault(ctype, []).append(payload)
    if first != "HEAD":
        raise ValueError("HEAD is not first")
    for name in ("HEAD", "LABL", "MODL", "MASK", "SHAP"):
        if len(parts.get(name, [])) != 1:
            raise ValueError(f"{name} must appear once")

    r = Reader(parts["HEAD"][0])  # §4
    major, _minor = r.unpack("H"), r.unpack("H")
    if major != 1:
        raise ValueError("unsupported version")
    n_frames, n_markers = r.unpack("I"), r.unpack("I")
    rate, first_frame, mm_per_unit = r.unpack("d"), r.unpack("q"), r.unpack("d")
    units = r.text()
    r.done()
    if n_frames < 1 or n_markers > 65535 or 3 * n_frames * n_markers > 65536 * len(data) + 2**20:
        raise ValueError("bad sizes")

    r = Reader(parts["LABL"][0])  # §5
    size = r.varint()
    blob = zstandard.ZstdDecompressor().decompress(r.take(len(r.data) - r.pos), max_output_size=size)
    if len(blob) != size:
        raise ValueError("labels size")
    lr = Reader(blob)
    labels = [lr.text() for _ in range(n_markers)]
    lr.done()

    r = Reader(parts["MODL"][0])  # §6
    if r.unpack("B") != 0 or r.unpack("B") & ~1:
        raise ValueError("bad model kind or flags")
    step = r.unpack("d")
    sb = SymbolBlock(r)
    pm, ks, ns, n_p, n_g, t_marker, t_length, t_p, t_b, t_gain = sb.read(10, FIXED)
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
    level_p = np.cumsum(np.array(dp, dtype=np.int64).reshape(ks, n_p), axis=0) + FIXED
    level_b = np.cumsum(np.array(sb.read(N_BANDS, t_b), dtype=np.int64))
    if np.abs(level_p).max(initial=0) > LEVEL_LIMIT or np.abs(level_b).max(initial=0) > LEVEL_LIMIT:
        raise ValueError("levels")
    sb.finish()
    r.done()

    r = Reader(parts["MASK"][0])  # §7
    sb = SymbolBlock(r)
    t_count, t_valid, t_gap = sb.read(3, FIXED)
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

    r = Reader(parts["SHAP"][0])  # §8
    kind = r.unpack("B")
    mean_step, basis_step = r.unpack("d"), r.unpack("d")
    sb = SymbolBlock(r)
    (t_mean,) = sb.read(1, FIXED)
    mean = np.array(sb.read(d, t_mean), dtype=np.float64) * mean_step
    if kind == 0:
        if ks != d:
            raise ValueError("identity needs Ks = D")
        basis = np.eye(d)
    elif kind == 1:
        exps = sb.read(ks, FIXED)
        if any(abs(e) > 60 for e in exps):
            raise ValueError("exponent")
        tabs = sb.read(ks, FIXED)
        sizes = [d - k for k in range(ks)]
        values = sb.read(sum(sizes), [t for t, n in zip(tabs, sizes, strict=True) for _ in range(n)])
        coords, pos = [], 0
        for k, n in enumerate(sizes):
            coords.append(np.array(values[pos : pos + n], dtype=np.float64) * (basis_step * 2.0 ** exps[k]))
            pos += n
        basis = householder(coords, d)
    else:
        raise ValueError("shape kind")
    sb.finish()
    r.done()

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
            sb = SymbolBlock(br)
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
        kt, q = coefs[s]
        c = np.array(q, dtype=np.float64).reshape(kt, ks) * step
        x = dct_basis(length, kt) @ c @ basis.T + mean
        for i, m in enumerate(modelled):
            ok = mask[start : start + length, i]
            points[start : start + length, m][ok] = x[:, 3 * i : 3 * i + 3][ok]
        start += length
    if not np.isfinite(points[~np.isnan(points)]).all():
        raise ValueError("not finite")
    return {
        "points": points,
        "labels": labels,
        "rate": rate,
        "first_frame": first_frame,
        "units": units,
        "mm_per_unit": mm_per_unit,
    }
