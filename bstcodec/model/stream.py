"""Long recordings in bounded memory: block-wise encoding and decoding.

Above :data:`STREAM_FRAMES` frames, :func:`bstcodec.encode` works on blocks of
:data:`BLOCK_FRAMES` frames: a first pass accumulates the mean and the scatter
matrix (so the PCA basis is the recording's), the plan (segment length, step,
Ks, coefficient tables) is solved on one representative block, and a second
pass codes every block with that plan, checking the error on the valid samples
of the whole recording (and tightening the step if needed). Peak memory is
about :data:`MEMORY_BLOCKS` arrays of one block (BLOCK_FRAMES x 3P float64)
plus :data:`MASK_BYTES` bytes per (frame, marker) for the validity mask, and
the compressed output; the recording itself may be a memory-mapped array
(``numpy.load(..., mmap_mode="r")``). Measured with ``tools/long_recording.py``.

:func:`iter_decode` and :func:`decode_to_npy` decode block by block likewise.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..coding.entropy import best_table
from ..errors import UsageError
from ..format import bitstream
from ..format.values import Coded, Header, Segment
from ..motion import XYZ, Motion, valid_mask
from . import bilinear
from .bases import pca_of_scatter
from .budget import TARGET_MARGIN, ModelChoice, Solver
from .encoder import finish, prepare, reconstruct
from .quantisation import stored_step

#: Frames per block: a multiple of every segment length the solver chooses (<= 2048).
BLOCK_FRAMES = 1 << 13
#: Recordings longer than this are encoded block-wise.
STREAM_FRAMES = 1 << 18
#: Peak memory: MEMORY_BLOCKS arrays of one block (BLOCK_FRAMES x 3P float64) plus
#: MASK_BYTES bytes per (frame, marker) sample (tools/long_recording.py checks it).
MEMORY_BLOCKS = 32
MASK_BYTES = 4
#: Second passes at a finer step if the whole recording misses the target.
ERROR_ROUNDS = 3
#: A missed target shrinks the step by this much beyond the measured ratio.
STEP_SHRINK = 0.98


def block_bounds(n_frames: int, block: int = BLOCK_FRAMES) -> list[tuple[int, int]]:
    return [(a, min(a + block, n_frames)) for a in range(0, n_frames, block)]


def _markers(points: np.ndarray, bounds) -> tuple[np.ndarray, np.ndarray, int]:
    """Modelled markers, each marker's mean valid position, and the valid sample count."""
    p = points.shape[1]
    seen = np.zeros(p, dtype=bool)
    total = np.zeros((p, XYZ))
    count = np.zeros(p)
    for a, b in bounds:
        block = np.asarray(points[a:b], dtype=np.float64)
        valid = valid_mask(block)
        seen |= valid.any(axis=0)
        total += np.where(valid[..., None], block, 0.0).sum(axis=0)
        count += valid.sum(axis=0)
    fallback = total / np.maximum(count, 1)[:, None]
    return np.flatnonzero(seen), fallback, int(count.sum())


def _block(points, a, b, modelled, fallback) -> bilinear.Analysis:
    return bilinear.analyse(np.asarray(points[a:b], dtype=np.float64), modelled, fallback)


def _mean_and_pca(points, bounds, modelled, fallback):
    """The recording's mean and PCA from shifted running sums (one pass)."""
    shift = fallback[modelled].reshape(-1)
    d = len(shift)
    total = np.zeros(d)
    scatter = np.zeros((d, d))
    n = 0
    for a, b in bounds:
        x = _block(points, a, b, modelled, fallback).x - shift
        total += x.sum(axis=0)
        scatter += x.T @ x
        n += len(x)
    mean_shifted = total / n
    scatter -= n * np.outer(mean_shifted, mean_shifted)
    return mean_shifted + shift, pca_of_scatter(scatter)


def encode_blocks(motion: Motion, rmse: float, header: Header, choice: ModelChoice) -> Coded:
    """Code ``motion`` (any length) block by block under a 3D RMSE budget."""
    if choice.kind != "auto":
        raise UsageError(f"recordings over {STREAM_FRAMES} frames are coded with the auto model only")
    points = motion.points
    bounds = block_bounds(motion.n_frames)
    modelled, fallback, n_valid = _markers(points, bounds)
    if not len(modelled):
        raise UsageError("no valid sample in the recording")
    mean, pca = _mean_and_pca(points, bounds, modelled, fallback)
    target = rmse * rmse * n_valid * (1 - TARGET_MARGIN)

    sample = _block(points, *bounds[0], modelled, fallback).with_model(mean, pca)
    sample_header = Header(sample.n_frames, motion.n_markers, motion.rate)
    # Blocks share one table model and basis and write their own COEF chunks: dense segments, one basis,
    # and coefficients (a first block at rest must not make the others the mean alone), uniform
    # segments (the first block's lengths fit no other).
    block_choice = replace(choice, runs=False, groups=False, mean_alone=False, adaptive=False)
    planned = Solver(sample, sample_header, motion.labels, block_choice).solve_rmse(rmse)
    first = planned.coded
    plan = planned.plan.replace(components=first.ks)
    step, reference = first.coef_step, first.shape.basis_step
    t_gain = best_table(np.concatenate([s.gains for s in first.segments]))
    target_all = target / max(sample.valid_coords.mean(), 1e-12)

    for _ in range(ERROR_ROUNDS):
        error, payloads, segments, masks = 0.0, [], [], []
        for a, b in bounds:
            block = _block(points, a, b, modelled, fallback).with_model(mean, pca)
            stage = prepare(block, plan, reference, target_all, mean_step=first.shape.mean_step)
            coded = finish(stage, step, sample_header, motion.labels, tables=first.tables)
            error += block.squared_error(reconstruct(coded))
            payloads.append(bitstream.coef_payload(first.tables, t_gain, len(segments), coded.segments))
            segments += [Segment(s.length, s.gains, None) for s in coded.segments]
            masks.append(block.valid)
        if error <= target:
            break
        step = stored_step(step * STEP_SHRINK * math.sqrt(target / error))
    return Coded(
        header=header,
        labels=motion.labels,
        modelled=modelled,
        mask=np.concatenate(masks),
        coef_step=step,
        ks=first.ks,
        shape=stage.shape,
        tables=first.tables,
        segments=segments,
        gain_table_index=t_gain,
        coef_payloads=payloads,
    )


def iter_decode(data: bytes, block: int = BLOCK_FRAMES) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (first frame, (frames, P, 3) points) for consecutive runs of segments."""
    parsed = bitstream.read(data, frames=slice(0, 1))
    if any(c.type in ("EXAC", "COPY") for c in parsed.chunks):
        raise UsageError("block-wise decoding does not apply the exact (lossless or max-error) layer or copies")
    coded = parsed.coded
    starts = coded.segment_starts()
    first = 0
    while first < len(coded.segments):
        stop = int(np.searchsorted(starts, starts[first] + block, side="left"))
        stop = max(stop, first + 1)
        segments = range(first, min(stop, len(coded.segments)))
        bitstream.decode_segments(parsed, segments)
        yield int(starts[first]), bilinear.synthesize(coded, segments)
        first = segments.stop


def measure(points: np.ndarray, data: bytes) -> tuple[float, float]:
    """(3D RMSE, max error) in mm of the decoded ``data`` against ``points``, block by block."""
    sq, n, worst = 0.0, 0, 0.0
    for start, decoded in iter_decode(data):
        original = np.asarray(points[start : start + len(decoded)], dtype=np.float64)
        valid = valid_mask(original)
        d = decoded[valid] - original[valid]
        dist = np.sum(d * d, axis=1)
        sq += float(dist.sum())
        n += len(dist)
        worst = max(worst, float(np.sqrt(dist.max(initial=0.0))))
    return (math.sqrt(sq / n) if n else 0.0), worst


def decode_to_npy(data: bytes, path: str | Path) -> None:
    """Decode into an (F, P, 3) float64 ``.npy`` file (mm, NaN missing), block by block."""
    parsed = bitstream.read(data, frames=slice(0, 1))
    h = parsed.coded.header
    out = np.lib.format.open_memmap(str(path), mode="w+", dtype=np.float64, shape=(h.n_frames, h.n_markers, XYZ))
    for start, points in iter_decode(data):
        out[start : start + len(points)] = points
    out.flush()
    del out
