"""bstcodec ``--lossless`` against the per-stream peer of issue 27, on every C3D file given.

For each C3D file (a folder: every ``*.c3d`` under it, ``formats/`` included):

- bstcodec: the whole ``.bst`` of ``bstcodec.encode(bstcodec.read(path), lossless=True)``, as
  ``bstc encode --lossless`` makes it (the reader captures the source's layout, the CLAY chunk),
  and whether decoding it and writing the C3D (``bstcodec.io.c3d.write_c3d``) gives the source
  file back byte for byte;
- the per-stream peer: the data section's words as stored (``bstcodec.io.c3draw.parse``; int16
  for an integer C3D, float32 for a float one, a DEC float as the IEEE float four times its value,
  its 16-bit halves put back in order) cut into series: each coordinate series (one marker axis
  over the frames) and each analog channel's words over time, each coded by the smaller of pcodec
  (``pcodec.standalone.simple_compress``, compression level 12) and xz -9e, summed by stream;
  every other byte (header, parameter section, each point's 4th word in file order, the bytes
  after the data) as one blob by xz -9e; the peer is the smaller of the sum of the three streams
  and xz -9e of the whole file;
- xz -9e and zstd -19 of the whole file, for reference.

The .bst's chunks (``bstcodec.format.container.iter_chunks``, their framing included) are
counted by stream: points = MODL, MASK, SHAP, COEF, COPY, EXAC; analogs = ANLG; rest = every
other chunk (HEAD, LABL, CLAY, PARM, PMET, evnt, stat, BEND) and the 8-byte signature, so that
the three add up to the whole file.

    python tools/lossless_bench.py                          # ../shared/data/mocap -> docs/bench/lossless.md
    python tools/lossless_bench.py --quick --out /tmp/l.md  # a few small files
    python tools/lossless_bench.py a.c3d dir/ --out l.md

The table goes to standard output and to ``--out``; the timings (seconds per file) to standard error.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import lzma
import math
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pcodec
import pcodec.standalone
import zstandard

import bstcodec
from bstcodec.format.container import SIGNATURE, iter_chunks
from bstcodec.format.stored import is_stored
from bstcodec.io import c3d, c3draw

REPO = Path(__file__).resolve().parents[1]
#: The team's shared recordings (top level and ``formats/``).
DEFAULT_DATA = REPO.parent / "shared" / "data" / "mocap"
DEFAULT_OUT = REPO / "docs" / "bench" / "lossless.md"
#: --quick: at most this many files, the smallest, each at most QUICK_BYTES.
QUICK_FILES = 3
QUICK_BYTES = 100_000

PCODEC_LEVEL = 12
XZ_PRESET = 9 | lzma.PRESET_EXTREME
ZSTD_LEVEL = 19
#: xz's smallest dictionary (LZMA2 accepts no smaller).
XZ_MIN_DICT = 4096

#: .bst chunk types by stream (any other chunk counts as "rest").
POINT_CHUNKS = frozenset({"MODL", "MASK", "SHAP", "COEF", "COPY", "EXAC"})
ANALOG_CHUNKS = frozenset({"ANLG"})
LAYOUT_CHUNK = "CLAY"
#: A stored file's one chunk besides HEAD and BEND: the source itself (spec §19).
STORED_CHUNK = "FILE"
STREAMS = ("points", "analogs", "rest")


def xz9e(data: bytes) -> int:
    """Bytes of ``xz -9e`` (XZ format, LZMA2 preset 9e) of ``data``.

    The dictionary is cut to the input's size (a power of two, at least 4 KiB): the stream is
    the same length as with preset 9e's 64 MiB, without allocating it for every small series.
    """
    dict_size = min(max(XZ_MIN_DICT, 1 << max(len(data) - 1, 1).bit_length()), 64 << 20)
    filters = [{"id": lzma.FILTER_LZMA2, "preset": XZ_PRESET, "dict_size": dict_size}]
    return len(lzma.compress(data, format=lzma.FORMAT_XZ, filters=filters))


def zstd19(data: bytes) -> int:
    return len(zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data))


def pco(series: np.ndarray) -> int:
    """Bytes of pcodec's standalone format of a 1-D series at compression level 12."""
    config = pcodec.ChunkConfig(compression_level=PCODEC_LEVEL)
    return len(pcodec.standalone.simple_compress(np.ascontiguousarray(series), config))


@dataclass
class StreamPeer:
    """The peer's bytes for one stream of series, and how many series pcodec won."""

    nbytes: int = 0
    series: int = 0
    pcodec_wins: int = 0

    def add(self, series: np.ndarray) -> None:
        by_pco, by_xz = pco(series), xz9e(series.tobytes())
        self.nbytes += min(by_pco, by_xz)
        self.series += 1
        self.pcodec_wins += by_pco < by_xz


@dataclass
class Peer:
    points: StreamPeer
    analogs: StreamPeer
    rest: int
    xz_whole: int
    zstd_whole: int

    @property
    def streams(self) -> dict[str, int]:
        return {"points": self.points.nbytes, "analogs": self.analogs.nbytes, "rest": self.rest}

    @property
    def per_stream(self) -> int:
        return sum(self.streams.values())

    @property
    def total(self) -> int:
        return min(self.per_stream, self.xz_whole)


def values_as_stored(raw: c3draw.RawC3D) -> np.ndarray:
    """(F, W) data words as the numbers they store: int16, or float32 (DEC: four times the value)."""
    words = raw.words()
    if raw.integer:
        return words.view(np.int16)
    if raw.processor == c3draw.PROCESSOR_DEC:  # the two 16-bit halves in IEEE order: a bijection
        words = ((words & 0xFFFF) << 16) | (words >> 16)
    return words.astype(np.uint32).view(np.float32)


def analog_series(analog: np.ndarray, channels: int) -> list[np.ndarray]:
    """Each channel's words over time from the (F, A) analog words of the frames (A = samples x channels);
    each column when A is not a multiple of ``channels``."""
    n_frames, n_words = analog.shape
    if channels <= 0 or n_words % channels:
        return [analog[:, j] for j in range(n_words)]
    by_sample = analog.reshape(n_frames * (n_words // channels), channels)
    return [by_sample[:, j] for j in range(channels)]


def peer_of(data: bytes, analog_channels: int) -> Peer:
    """The per-stream peer of a C3D file's bytes (``analog_channels``: ANALOG:USED)."""
    raw = c3draw.parse(data)
    values = values_as_stored(raw)
    n_point_words = c3draw.POINT_WORDS * raw.n_points
    points, analogs = StreamPeer(), StreamPeer()
    for j in range(n_point_words):
        if j % c3draw.POINT_WORDS != c3draw.POINT_WORDS - 1:
            points.add(np.ascontiguousarray(values[:, j]))
    for series in analog_series(values[:, n_point_words:], analog_channels):
        analogs.add(np.ascontiguousarray(series))
    stored = raw.words().astype(c3draw.word_dtype(raw.processor, raw.integer))
    fourth = np.ascontiguousarray(stored[:, c3draw.POINT_WORDS - 1 : n_point_words : c3draw.POINT_WORDS]).tobytes()
    rest = xz9e(raw.prefix + fourth + raw.tail)
    return Peer(points, analogs, rest, xz9e(data), zstd19(data))


def bst_streams(bst: bytes) -> tuple[dict[str, int], int]:
    """The .bst's bytes by stream (framing included; the three add up to ``len(bst)``) and CLAY's (or,
    in a stored file, FILE's: the whole source, in "rest")."""
    sizes = dict.fromkeys(STREAMS, 0)
    sizes["rest"] = len(SIGNATURE)
    clay = 0
    for chunk in iter_chunks(bst):
        size = chunk.framed
        stream = "points" if chunk.type in POINT_CHUNKS else "analogs" if chunk.type in ANALOG_CHUNKS else "rest"
        sizes[stream] += size
        clay += size if chunk.type in (LAYOUT_CHUNK, STORED_CHUNK) else 0
    return sizes, clay


@dataclass
class Row:
    name: str
    c3d_bytes: int
    frames: int
    markers: int
    analog_channels: int
    integer: bool
    peer: Peer
    bst: int | None  # None: the encoder refused
    bst_streams: dict[str, int] | None
    clay: int | None
    identical: bool | None
    note: str
    seconds: dict[str, float]
    stored: bool = False  # the .bst is a stored file (FILE)

    @property
    def ratio(self) -> float | None:
        return self.peer.total / self.bst if self.bst else None

    def losing_stream(self) -> str | None:
        """The stream where the .bst exceeds the peer most (bytes), or None when it exceeds none."""
        if self.bst_streams is None:
            return None
        excess = {s: self.bst_streams[s] - self.peer.streams[s] for s in STREAMS}
        worst = max(excess, key=excess.get)
        return worst if excess[worst] > 0 else None


def measure(path: Path, name: str) -> Row:
    """Encode, decode and compare one file, and code its streams with the peers.

    Raises
    ------
    bstcodec.BstError
        When the reader refuses the file.
    """
    seconds = {}
    data = path.read_bytes()
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.TruncatedInputWarning)
        motion = bstcodec.read(path)
    used = motion.extras.parameters.get("ANALOG", {}).get("USED", {}).get("value", [0])
    analog_channels = int(np.asarray(used).ravel()[0]) if np.asarray(used).size else 0
    bst = streams = clay = identical = None
    note = ""
    try:
        bst = bstcodec.encode(motion, lossless=True, source_bytes=len(data))
    except bstcodec.BstError as exc:
        note = f"--lossless refused: {exc}"
    seconds["encode"] = time.perf_counter() - start
    if bst is not None:
        streams, clay = bst_streams(bst)
        start = time.perf_counter()
        try:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "decoded.c3d"
                c3d.write_c3d(bstcodec.decode(bst), out)
                identical = out.read_bytes() == data
        except bstcodec.BstError as exc:
            identical, note = False, f"decode failed: {exc}"
        seconds["decode"] = time.perf_counter() - start
    start = time.perf_counter()
    peer = peer_of(data, analog_channels)
    seconds["peer"] = time.perf_counter() - start
    raw = c3draw.parse(data)
    return Row(
        name, len(data), raw.n_frames, raw.n_points, analog_channels, raw.integer, peer,
        None if bst is None else len(bst), streams, clay,
        identical, note, seconds, bst is not None and is_stored(bst),
    )  # fmt: skip


def c3d_files(paths: Sequence[Path]) -> list[tuple[Path, str]]:
    """(file, name) of every C3D given: a folder's files under it (name: relative path, no suffix)."""
    found = []
    for p in paths:
        if p.is_dir():
            for f in sorted(p.rglob("*"), key=lambda f: (len(f.relative_to(p).parts), str(f).lower())):
                if f.is_file() and f.suffix.lower() == ".c3d":
                    found.append((f, f.relative_to(p).with_suffix("").as_posix()))
        else:
            found.append((p, p.stem))
    return found


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _yes(b: bool | None) -> str:
    return "-" if b is None else "yes" if b else "no"


HEADER = [
    "recording", "storage", "F x P, analog ch.", "C3D bytes", "xz -9e whole", "zstd -19 whole", "peer (per stream)",
    "bstcodec --lossless", "peer / bstcodec", "byte-identical", "points: peer", "points: bst", "analogs: peer",
    "ANLG", "rest: peer", "rest: bst", "of which CLAY or FILE",
]  # fmt: skip


def table_row(r: Row) -> list[str]:
    st = r.bst_streams or {}
    peer = f"{r.peer.total}" + (" (xz whole)" if r.peer.xz_whole < r.peer.per_stream else "")
    dash = "-"
    return [
        r.name, "int16" if r.integer else "float32", f"{r.frames} x {r.markers}, {r.analog_channels}", str(r.c3d_bytes),
        str(r.peer.xz_whole), str(r.peer.zstd_whole), peer, dash if r.bst is None else str(r.bst), _ratio(r.ratio),
        _yes(r.identical), str(r.peer.points.nbytes), str(st.get("points", dash)), str(r.peer.analogs.nbytes),
        str(st.get("analogs", dash)), str(r.peer.rest), str(st.get("rest", dash)), _layout_cell(r),
    ]  # fmt: skip


def _layout_cell(r: Row) -> str:
    """CLAY's bytes, or FILE's with "(stored)" when the .bst is a stored file."""
    if not r.clay:
        return "-"
    return f"{r.clay} (stored)" if r.stored else str(r.clay)


def summary(rows: list[Row]) -> dict:
    """Geometric mean of peer/bstcodec over the files encoded, how many the .bst is no larger than the
    peer, the worst file."""
    coded = [r for r in rows if r.bst is not None]
    geo = math.exp(sum(math.log(r.ratio) for r in coded) / len(coded)) if coded else None
    worst = min(coded, key=lambda r: r.ratio) if coded else None
    return {
        "files": len(rows),
        "encoded": len(coded),
        "geomean": geo,
        "no_larger": sum(r.bst <= r.peer.total for r in coded),
        "identical": sum(bool(r.identical) for r in rows),
        "worst": worst,
    }


def report(rows: list[Row], skipped: list[str], command: str) -> list[str]:
    versions = ", ".join(
        f"{pkg} {importlib.metadata.version(pkg)}" for pkg in ("bstcodec", "pcodec", "zstandard", "numpy")
    )
    lines = [
        "# bstcodec --lossless against the per-stream peer (issue 27)",
        "",
        f"`{command}` — {versions}, liblzma {lzma_version()}.",
        "",
        "Bytes. Peer: each coordinate series and each analog channel (the words as stored, int16 or float32) "
        f"by the smaller of pcodec (standalone, level {PCODEC_LEVEL}) and xz -9e, summed; header + parameter "
        "section + the points' 4th words + the bytes after the data by xz -9e as one blob (rest); the smaller of "
        "their sum and xz -9e of the whole file. bstcodec: the whole `--lossless` .bst (`bstc encode --lossless`); "
        "its points = MODL, MASK, SHAP, COEF, COPY, EXAC chunks, analogs = ANLG, rest = every other chunk "
        "(CLAY: the source layout, header, parameters, 4th words, tail) and the signature; a stored file (FILE, "
        "spec §19: the source itself, LZMA2-coded, written when smaller than the model's file) is all rest. "
        "Byte-identical: "
        "decoded and written as C3D, the file equals the source. peer / bstcodec > 1: bstcodec is smaller.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += ["| " + " | ".join(table_row(r)) + " |" for r in rows]
    s = summary(rows)
    lines.append("")
    if s["geomean"] is not None:
        w = s["worst"]
        lose = w.losing_stream()
        why = ""
        if w.peer.xz_whole < w.peer.per_stream:
            why += f"; the peer is xz -9e of the whole file, {w.peer.xz_whole} against {w.peer.per_stream} per stream"
        if lose is not None:
            why += f"; its {lose} take {w.bst_streams[lose]} bytes against the peer's {w.peer.streams[lose]}"
        lines.append(
            f"Geometric mean of peer / bstcodec over {s['encoded']} files: {s['geomean']:.3f}; "
            f"the .bst is no larger than the peer on {s['no_larger']} of {s['encoded']}; "
            f"byte-identical: {s['identical']} of {s['files']}; "
            f"worst: {w.name} ({w.ratio:.3f}{why})."
        )
    losing = [r for r in rows if r.bst is not None and r.bst > r.peer.total]
    lines += ["", "Where the .bst is larger than the peer:" + ("" if losing else " nowhere.")]
    if losing:
        lines += ["", *(f"- {r.name} ({r.ratio:.3f}): {why_larger(r)}" for r in losing)]
    notes = [f"- {r.name}: {r.note}" for r in rows if r.note] + [f"- skipped {line}" for line in skipped]
    if notes:
        lines += ["", *notes]
    return lines


def why_larger(r: Row) -> str:
    """The streams of ``r`` where the .bst exceeds the peer, and pcodec's share of the peer's series."""
    parts = []
    if r.peer.xz_whole < r.peer.per_stream:
        parts.append(f"the peer is xz -9e of the whole file ({r.peer.xz_whole} bytes, {r.peer.per_stream} per stream)")
    for stream in STREAMS:
        bst, peer = r.bst_streams[stream], r.peer.streams[stream]
        if bst > peer:
            coded = getattr(r.peer, stream)
            won = ""
            if isinstance(coded, StreamPeer):
                won = f", pcodec smaller than xz on {coded.pcodec_wins} of {coded.series} series"
            parts.append(f"{stream} {bst} bytes against {peer} ({bst / peer:.2f}x{won})")
    return "; ".join(parts)


def lzma_version() -> str:
    try:
        import ctypes.util

        lib = ctypes.CDLL(ctypes.util.find_library("lzma") or "liblzma.so.5")
        lib.lzma_version_string.restype = ctypes.c_char_p
        return lib.lzma_version_string().decode()
    except (OSError, AttributeError):
        return "?"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path, help=f"C3D files or folders (default {DEFAULT_DATA})")
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="markdown report (default docs/bench/lossless.md)"
    )
    parser.add_argument(
        "--quick", action="store_true", help=f"only the {QUICK_FILES} smallest files of at most {QUICK_BYTES} bytes"
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    files = c3d_files(args.paths or [DEFAULT_DATA])
    if not files:
        print("no C3D files found", file=sys.stderr)
        return 2
    if args.quick:
        small = [(f, n) for f, n in files if f.stat().st_size <= QUICK_BYTES]
        files = sorted(small, key=lambda fn: fn[0].stat().st_size)[:QUICK_FILES]
    rows, skipped = [], []
    for path, name in files:
        try:
            row = measure(path, name)
        except bstcodec.BstError as exc:
            message = str(exc).removeprefix(f"{path}: ")
            skipped.append(f"{name}: the reader refuses it ({message})")
            print(f"skipped {name}: the reader refuses it ({message})", file=sys.stderr)
            continue
        rows.append(row)
        timing = ", ".join(f"{k} {v:.1f} s" for k, v in row.seconds.items())
        print(f"{name}: {timing}", file=sys.stderr)
    command = " ".join(["python tools/lossless_bench.py", *argv])
    text = "\n".join(report(rows, skipped, command)) + "\n"
    print(text, end="")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
