"""Find marker trajectories that repeat another marker's at a time lag (up to a translation).

A recording assembled from overlapping windows of one capture holds the same
motion twice; byte-matching compressors (xz, zstd) find such copies, a
bilinear model does not. For every marker j this reports the marker i and lag
L >= 1 frame (or any lag for i != j) whose velocities match j's over the
longest stretch:

    python tools/find_copies.py /work/shared/data/mocap/kinematics_tennis_serve_2players.c3d
    python tools/find_copies.py FILE --sizes 0.5,1,2   # .bst bytes with and without the copies

``--sizes`` encodes the points (extras dropped) as they are and with the copied
samples made missing: what the copies cost a bilinear file.

Velocities are compared, so a constant offset between the copies does not
matter; a match needs at least MIN_OVERLAP frames and an RMS velocity
difference below TOLERANCE_MM per frame over the whole overlap of the two
markers at that lag (a copy of part of the overlap is not reported).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bstcodec  # noqa: E402

#: Shortest stretch (frames) reported as a copy, and the RMS velocity mismatch (mm/frame) allowed.
MIN_OVERLAP = 50
TOLERANCE_MM = 1e-3


def _correlate(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """sum_t a[..., t + lag] * b[..., t] for lag = -(n-1) .. n-1 (last axis), by FFT."""
    size = 1 << (2 * n - 1).bit_length()
    spec = np.fft.rfft(a, size) * np.conj(np.fft.rfft(b, size))
    full = np.fft.irfft(spec, size)
    return np.concatenate([full[..., size - n + 1 :], full[..., :n]], axis=-1)


def find_copies(points: np.ndarray) -> list[tuple[int, int, int, int, float]]:
    """(copy marker j, source marker i, lag L, overlap frames, RMS velocity mismatch) per copied marker.

    ``points[t + L, i] - points[t, j]`` is constant over the overlap.
    """
    v = np.diff(points, axis=0)  # (F-1, P, 3)
    ok = np.isfinite(v).all(axis=2)
    v = np.where(ok[..., None], v, 0.0).transpose(1, 2, 0)  # (P, 3, T)
    w = ok.T.astype(np.float64)  # (P, T)
    sq = (v * v).sum(axis=1)  # (P, T)
    n = v.shape[2]
    lags = np.arange(-(n - 1), n)
    found = []
    for j in range(v.shape[0]):
        cross = _correlate(v, v[j][None], n).sum(axis=1)  # (P, lags): sum_t v_i(t+L) . v_j(t)
        overlap = _correlate(w, w[j][None], n)
        own = _correlate(w, sq[j][None], n)  # sum over the overlap of |v_j|^2
        other = _correlate(sq, w[j][None], n)  # ... of |v_i|^2
        with np.errstate(invalid="ignore", divide="ignore"):
            mismatch = np.sqrt(np.maximum(own + other - 2 * cross, 0.0) / overlap)
        overlap = np.rint(overlap)
        usable = (overlap >= MIN_OVERLAP) & (mismatch < TOLERANCE_MM)
        usable[j, lags <= 0] = False  # a marker trivially matches itself; a self-repeat counts once
        usable[j + 1 :] = False  # a pair of copies counts once: as the later marker's
        if not usable.any():
            continue
        i, k = np.unravel_index(np.argmax(np.where(usable, overlap, -1)), usable.shape)
        found.append((j, int(i), int(lags[k]), int(overlap[i, k]), float(mismatch[i, k])))
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, help="a recording bstcodec reads (C3D, TRC, ...)")
    parser.add_argument("--sizes", help="comma-separated RMSE targets (mm) to encode at")
    args = parser.parse_args()
    motion = bstcodec.read(args.path)
    copies = find_copies(motion.points)
    valid = int(bstcodec.valid_mask(motion.points).sum())
    labels = motion.labels
    for j, i, lag, frames, rms in copies:
        shift = f"{lag:+d} frames (+ a constant)"
        print(f"{labels[j]!r} = {labels[i]!r} {shift}, over {frames} frames, RMS {rms:.1e} mm/frame")
    copied = sum(frames for _, _, _, frames, _ in copies)
    print(
        f"{len(copies)} of {motion.n_markers} markers repeat another marker's motion: "
        f"about {copied} of {valid} valid samples ({100 * copied / max(valid, 1):.0f} %) are copies"
    )
    if args.sizes:
        without = motion.points.copy()
        for j, _, lag, frames, _ in copies:  # the copy's overlap: its first frames for a positive lag
            rows = slice(0, frames + 1) if lag > 0 else slice(motion.n_frames - frames - 1, None)
            without[rows, j] = np.nan
        for target in (float(t) for t in args.sizes.split(",")):
            full = len(bstcodec.encode(bstcodec.Motion(motion.points, motion.labels, motion.rate), rmse=target))
            free = len(bstcodec.encode(bstcodec.Motion(without, motion.labels, motion.rate), rmse=target))
            print(f"@ {target:g} mm: {full} B as recorded, {free} B with the copied samples missing")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
