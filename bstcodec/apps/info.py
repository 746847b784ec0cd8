"""What a ``.bst`` file holds: the summary behind ``bstc info`` and ``bstc verify``."""

from __future__ import annotations

import math

import numpy as np

from .. import source
from ..format import bitstream, layoutchunk, stored, values
from ..format.values import GROUPED_KINDS, SHAPE_SHARED, SHAPE_STORED
from ..model import copies
from ..motion import XYZ

#: Bytes of one float32 coordinate, the reference for compression ratios.
FLOAT32_BYTES = 4


def summary(data: bytes) -> dict:
    """Return a JSON-ready description of a file (parses and checks every chunk; reads the segments'
    heads, not their coefficients)."""
    if stored.is_stored(data):
        return _stored_summary(data)
    parsed = bitstream.read(data, coefficients=False)
    coded = parsed.coded
    h = coded.header
    adaptive = bool(coded.flags & values.FLAG_RUNS)
    shapes = parsed.coefficient_shapes
    # With mask-adaptive runs, a segment's coefficients are one per valid coordinate: Kt is its length.
    kts = np.array([seg.length if adaptive else q[0] for seg, q in zip(coded.segments, shapes, strict=True)], np.int64)
    n_coefs = sum(math.prod(q) for q in shapes)
    n_samples = h.n_frames * h.n_markers
    chunk_bytes: dict[str, int] = {}
    for chunk in parsed.chunks:
        chunk_bytes[chunk.type] = chunk_bytes.get(chunk.type, 0) + chunk.framed
    kt_max = int(kts.max()) if kts.size else 0
    ks = coded.ks
    repeated = copies.of_file(parsed)
    n_copied = int(repeated.count.sum()) if repeated is not None else 0
    out = {
        **_head_fields(data, h),
        "missing_fraction": 1 - (int(coded.mask.sum()) + n_copied) / n_samples if n_samples else 0.0,
        "copies": len(repeated) if repeated is not None else 0,
        "copied_samples": n_copied,
        "model": "paper" if coded.flags & values.FLAG_PAPER else "auto",
        "shape_basis": _basis_name(coded.shape),
        "mask_adaptive_runs": adaptive,
        "ks": ks,
        "kt_max": kt_max,
        "kt_mean": float(kts.mean()) if kts.size else 0.0,
        "alpha": ks / (ks + kt_max) if ks + kt_max else 0.0,
        "segments": len(coded.segments),
        "segment_frames": int(coded.segment_lengths.max()),
        "coefficients": int(n_coefs),
        "coef_step_mm": coded.coef_step,
        "mean_step_mm": coded.shape.mean_step,
        "chunks": chunk_bytes,
        "ratio_float32": n_samples * XYZ * FLOAT32_BYTES / len(data),
    }
    if coded.shape.kind in (SHAPE_STORED, *GROUPED_KINDS) and ks:
        steps = np.ldexp(coded.shape.basis_step, coded.shape.basis_exp)
        out["basis_step_range"] = [float(steps.min()), float(steps.max())]
    st = coded.stats
    if st is not None:
        out["encoder"] = st.encoder
        out["rmse_mm"] = st.rmse_mm
        out["max_error_mm"] = st.max_error_mm
        if st.rule:
            out["rule"] = st.rule + (f" {st.alpha:g}" if st.rule == "alpha" else "")
        if st.target_rmse_mm:
            out["target_rmse_mm"] = st.target_rmse_mm
        if st.target_bytes:
            out["target_bytes"] = st.target_bytes
        if st.source_bytes:
            out["source_bytes"] = st.source_bytes
            out["ratio_source"] = st.source_bytes / len(data)
        if 0 <= st.worst_marker < h.n_markers and 0 <= st.worst_frame < h.n_frames:
            out["worst_marker"] = st.worst_marker
            out["worst_label"] = coded.labels[st.worst_marker]
            out["worst_frame"] = st.worst_frame
            out["worst_spike"] = st.worst_spike
    out["source_c3d"] = _source_c3d(parsed)
    if parsed.unknown:
        out["unknown_chunks"] = parsed.unknown
    return out


def _head_fields(data: bytes, h: values.Header) -> dict:
    """The file's size and what its HEAD says."""
    return {
        "bytes": len(data),
        "format_version": f"{h.format_major}.{h.format_minor}",
        "frames": h.n_frames,
        "markers": h.n_markers,
        "rate_hz": h.rate,
        "duration_s": h.n_frames / h.rate,
        "first_frame": h.first_frame,
        "units": h.units,
    }


def _stored_summary(data: bytes) -> dict:
    """:func:`summary` of a stored file (FILE): its HEAD and what its C3D holds."""
    h, source_bytes, chunks = stored.open_file(data)
    motion = source.stored_recording(h, source_bytes)
    n_samples = h.n_frames * h.n_markers
    n_source = len(source_bytes)
    chunk_bytes = {c.type: c.framed for c in chunks}
    return {
        **_head_fields(data, h),
        "missing_fraction": 1 - int(np.isfinite(motion.points).all(axis=2).sum()) / n_samples,
        "model": "stored",
        "rmse_mm": 0.0,
        "max_error_mm": 0.0,
        "source_c3d": "byte for byte",
        "chunks": chunk_bytes,
        "ratio_float32": n_samples * XYZ * FLOAT32_BYTES / len(data),
        "source_bytes": n_source,
        "ratio_source": n_source / len(data),
    }


def _source_c3d(parsed) -> str:
    """What the file gives back of a source C3D: "byte for byte", "layout" (lossy coordinates) or "none"."""
    layout = next((c for c in parsed.chunks if c.type == layoutchunk.LAYOUT), None)
    if layout is None or not layout.payload:
        return "none"
    return "byte for byte" if layout.payload[0] & layoutchunk.FLAG_EXACT else "layout"


def _basis_name(shape) -> str:
    if shape.kind in GROUPED_KINDS:
        shared = ", shared by subjects with one marker set" if shape.kind == SHAPE_SHARED else ""
        return f"pca per subject ({'+'.join(str(int(n)) for n in shape.group_markers)} markers{shared})"
    return "pca" if shape.kind == SHAPE_STORED else "identity"


_SOURCE_WORDS = {
    "byte for byte": "reproduced byte for byte (verified when encoded)",
    "layout": "layout kept: only the points' x, y, z words differ from the source",
    "none": "not reproduced byte for byte (no source layout)",
}


def render(info: dict, name: str) -> str:
    """Human-readable lines for ``bstc info``."""
    lines = [
        f"file      {name}: {info['bytes']} bytes, .bst format {info['format_version']}",
        f"motion    {info['frames']} frames x {info['markers']} markers @ {info['rate_hz']:g} Hz "
        f"({info['duration_s']:.2f} s), first frame {info['first_frame']}, units {info['units']}",
        f"missing   {100 * info['missing_fraction']:.1f} % of samples"
        + (
            f"; {info['copied_samples']} samples copied from other markers or frames ({info['copies']} copies)"
            if info.get("copies")
            else ""
        ),
    ]
    if info["model"] == "stored":
        lines.append("model     none: the source file itself, LZMA2-coded (FILE), smaller than the model's file")
    else:
        lines += _model_lines(info)
    if "rmse_mm" in info:
        target = f" (target RMSE {info['target_rmse_mm']:g} mm)" if "target_rmse_mm" in info else ""
        if "target_bytes" in info:
            target = f" (target size {info['target_bytes']} bytes)"
        lines.append(f"error     3D RMSE {info['rmse_mm']:.4g} mm, max {info['max_error_mm']:.4g} mm{target}")
        if "worst_marker" in info:
            where = worst_line(info["worst_label"], info["worst_marker"], info["worst_frame"], info["worst_spike"])
            lines.append(f"worst     {where}")
    lines.append(f"source    C3D {_SOURCE_WORDS[info['source_c3d']]}")
    lines.append("chunks    " + ", ".join(f"{k} {v}" for k, v in info["chunks"].items()))
    ratio = f"ratio     {info['ratio_float32']:.1f}x float32 points"
    if "ratio_source" in info:
        ratio += f", {info['ratio_source']:.1f}x the source file ({info['source_bytes']} bytes)"
    lines.append(ratio)
    return "\n".join(lines)


def _model_lines(info: dict) -> list[str]:
    """The model and steps lines of :func:`render` (a file coded by the model)."""
    return [
        f"model     {info['model']}: {info['shape_basis']} shape basis Ks = {info['ks']}, "
        f"{info['segments']} DCT segment(s) of <= {info['segment_frames']} frames"
        + (" (DCT of each valid run)" if info["mask_adaptive_runs"] else "")
        + ", "
        f"Kt <= {info['kt_max']} (mean {info['kt_mean']:.1f}), alpha = {info['alpha']:.3f}, "
        f"{info['coefficients']} coefficients",
        f"steps     coefficients {info['coef_step_mm']:.4g} mm, mean {info['mean_step_mm']:.4g} mm"
        + (
            f", basis {info['basis_step_range'][0]:.3g}..{info['basis_step_range'][1]:.3g}"
            if "basis_step_range" in info
            else ""
        ),
    ]


def worst_line(label: str, marker: int, frame: int, spike: bool) -> str:
    """Where the largest error is (``bstc info``, ``demo``, ``encode -v``; the frame 0-based, as
    ``--frames`` counts), and why when the source has an isolated spike there
    (:class:`bstcodec.motion.WorstSample`)."""
    where = f"{label.strip() or f'marker {marker}'}, frame {frame}"
    if not spike:
        return where
    return (
        f"{where}: an isolated spike of the source (one frame far from both neighbours: a tracking "
        "glitch?) that the model does not follow; --max-error (e.g. 5mm) keeps such samples"
    )
