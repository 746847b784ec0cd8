"""Round-trip a synthetic long recording block by block and report time and peak memory.

    python tools/long_recording.py --frames 720000 --markers 60 --dir /tmp/long

Writes a memory-mapped (F, P, 3) float64 recording (smooth trajectories with
gaps), encodes it at --rmse through ``bstcodec.encode`` (block-wise above
``bstcodec.model.stream.STREAM_FRAMES`` frames), decodes it with
``bstcodec.model.stream.decode_to_npy`` and checks the 3D RMSE and the missing
samples. Each phase runs in its own process so that its peak RSS
(``resource.getrusage``) is its own; the report compares it with the data size.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Chunk of frames written at a time when generating the recording.
GENERATE_FRAMES = 1 << 15
SEED = 720
RATE_HZ = 200.0
GAPS_PER_S = 0.05
GAP_MEAN_S = 0.5
NOISE_MM = 0.3


def _gaps(rng: np.random.Generator, frames: int, markers: int) -> np.ndarray:
    """Occlusions as in real captures: a few per marker per minute, lasting GAP_MEAN_S on average."""
    starts = rng.random((frames, markers)) < GAPS_PER_S / RATE_HZ
    length = np.maximum(1, rng.exponential(GAP_MEAN_S * RATE_HZ, size=(frames, markers))).astype(np.int64)
    end = np.where(starts, np.arange(frames)[:, None] + length, -1)
    return np.maximum.accumulate(end, axis=0) > np.arange(frames)[:, None]


def generate(path: Path, frames: int, markers: int) -> None:
    """A walking-like recording: a body translating with periodic limb motion, noise and gaps."""
    rng = np.random.default_rng(SEED)
    base = rng.normal(0, 300, size=(markers, 3))
    amp = rng.uniform(10, 80, size=(markers, 3))
    freq = rng.uniform(0.5, 2.5, size=(markers, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(markers, 3))
    out = np.lib.format.open_memmap(str(path), mode="w+", dtype=np.float64, shape=(frames, markers, 3))
    for a in range(0, frames, GENERATE_FRAMES):
        b = min(a + GENERATE_FRAMES, frames)
        t = (np.arange(a, b) / RATE_HZ)[:, None, None]
        pts = base + amp * np.sin(2 * np.pi * freq * t + phase)
        pts[..., 0] += 3000.0 * np.sin(2 * np.pi * t[:, :, 0] / 60.0)
        pts += rng.normal(0, NOISE_MM, size=pts.shape)
        pts[_gaps(rng, b - a, markers)] = np.nan
        out[a:b] = pts
    out.flush()


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _traced(fn) -> tuple[object, float]:
    """Run ``fn`` and return (result, peak traced allocations in MiB: numpy arrays and Python objects).

    RSS also counts the pages of the memory-mapped input and output files, which
    the OS can drop at will; tracemalloc counts what the codec allocates.
    """
    import tracemalloc

    tracemalloc.start()
    out = fn()
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return out, peak


def phase_encode(src: Path, dst: Path, rmse: float) -> dict:
    import bstcodec

    points = np.load(src, mmap_mode="r")
    motion = bstcodec.Motion(points, [f"M{i}" for i in range(points.shape[1])], RATE_HZ)
    start = time.perf_counter()
    data, peak = _traced(lambda: bstcodec.encode(motion, rmse=rmse))
    dst.write_bytes(data)
    return {
        "seconds": time.perf_counter() - start,
        "bytes": len(data),
        "peak_alloc_mb": peak,
        "peak_rss_mb": _peak_mb(),
    }


def phase_decode(src: Path, dst: Path) -> dict:
    from bstcodec.model import stream

    start = time.perf_counter()
    _, peak = _traced(lambda: stream.decode_to_npy(src.read_bytes(), dst))
    return {"seconds": time.perf_counter() - start, "peak_alloc_mb": peak, "peak_rss_mb": _peak_mb()}


def phase_check(original: Path, decoded: Path) -> dict:
    a, b = np.load(original, mmap_mode="r"), np.load(decoded, mmap_mode="r")
    sq, n, same_missing = 0.0, 0, True
    for s in range(0, a.shape[0], GENERATE_FRAMES):
        x, y = np.asarray(a[s : s + GENERATE_FRAMES]), np.asarray(b[s : s + GENERATE_FRAMES])
        valid = np.isfinite(x).all(axis=2)
        same_missing &= bool(np.array_equal(valid, np.isfinite(y).all(axis=2)))
        d = x[valid] - y[valid]
        sq += float(np.sum(d * d))
        n += int(valid.sum())
    return {"rmse_mm": (sq / n) ** 0.5, "same_missing": same_missing, "peak_rss_mb": _peak_mb()}


def run_phase(args: list[str]) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--phase", *args], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=720_000)
    parser.add_argument("--markers", type=int, default=60)
    parser.add_argument("--rmse", type=float, default=2.0)
    parser.add_argument("--dir", type=Path, default=Path("/tmp/bstc-long"))
    parser.add_argument("--phase", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.phase:
        kind, *paths = args.phase
        if kind == "encode":
            result = phase_encode(Path(paths[0]), Path(paths[1]), float(paths[2]))
        elif kind == "decode":
            result = phase_decode(Path(paths[0]), Path(paths[1]))
        else:
            result = phase_check(Path(paths[0]), Path(paths[1]))
        print(json.dumps(result))
        return 0
    args.dir.mkdir(parents=True, exist_ok=True)
    src, bst, out = args.dir / "long.npy", args.dir / "long.bst", args.dir / "long_decoded.npy"
    generate(src, args.frames, args.markers)
    data_mb = args.frames * args.markers * 3 * 8 / 2**20
    enc = run_phase(["encode", str(src), str(bst), str(args.rmse)])
    dec = run_phase(["decode", str(bst), str(out)])
    chk = run_phase(["check", str(src), str(out)])
    from bstcodec.model import stream

    block_mb = stream.BLOCK_FRAMES * args.markers * 3 * 8 / 2**20
    report = {
        "frames": args.frames,
        "markers": args.markers,
        "data_mb": data_mb,
        "block_mb": block_mb,
        "bound_mb": stream.MEMORY_BLOCKS * block_mb + stream.MASK_BYTES * args.frames * args.markers / 2**20,
        "encode": enc,
        "decode": dec,
        "check": chk,
        "ratio": args.frames * args.markers * 12 / enc["bytes"],
    }
    print(json.dumps(report, indent=1))
    return 0 if chk["rmse_mm"] <= args.rmse and chk["same_missing"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
