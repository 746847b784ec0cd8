"""The figures of ``bstc study`` (:mod:`bstcodec.apps.study`): matplotlib, Agg canvas, no pyplot.

Per recording the basis-pair grid (paper Figs. 1-3), the α sweep (Fig. 5) and RMSE per byte; over the
recordings α_opt against N and Fig. 4. Only this module imports matplotlib (the ``plot`` extra), and
only when a figure is drawn.
"""

from __future__ import annotations

import math

import numpy as np

from .study_experiments import (
    ALPHA_2080,
    FLOAT32_BYTES,
    PAIRS,
    PAPER_PCA_DCT_RANGE,
    PAPER_PCA_PCA_ALPHA,
    SWEEP_EXPONENTS,
    SWEEP_NS,
    SWEEP_PAIRS,
    RecordingStudy,
    float32_bytes,
    rule_config,
)
from .study_report import configurations

#: Smallest RMSE drawn on the logarithmic axes (1 µm); exact models sit on it.
DISPLAY_FLOOR_MM = 1e-3
#: Figure resolution.
FIGURE_DPI = 110


# --------------------------------------------------------------------------- figures


def _figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=FIGURE_DPI, layout="constrained")


PAIR_TITLES = {"pca-pca": "a) PCA-PCA", "pca-dct": "b) PCA-DCT", "dct-pca": "c) DCT-PCA", "dct-dct": "d) DCT-DCT"}
PAIR_STYLES = {"pca-pca": ("C0", "-"), "pca-dct": ("C1", "--"), "dct-pca": ("C2", ":"), "dct-dct": ("C3", "-.")}


def grid_figure(study: RecordingStudy):
    """Paper Figs. 1-3: RMSE over Ks x Kt, one panel per pair, each with its own (log) colour scale."""
    from matplotlib.colors import LogNorm

    fig = _figure(10, 8)
    axes = fig.subplots(2, 2)
    for ax, pair in zip(axes.ravel(), PAIRS, strict=True):
        rmse = np.maximum(study.grid[pair], DISPLAY_FLOOR_MM)
        kt, ks = rmse.shape
        mesh = ax.pcolormesh(
            np.arange(1, ks + 1),
            np.arange(1, kt + 1),
            rmse,
            shading="nearest",
            norm=LogNorm(vmin=rmse.min(), vmax=max(rmse.max(), rmse.min() * (1 + 1e-9))),
        )
        fig.colorbar(mesh, ax=ax, label="RMSE (mm)")
        ax.set(
            title=f"{PAIR_TITLES[pair]}  ({rmse.min():.3g}–{rmse.max():.3g} mm)",
            xlabel="Ks (shape)",
            ylabel="Kt (trajectory)",
        )
    fig.suptitle(f"{study.name}: bilinear model RMSE by basis pair (shape-temporal)")
    return fig


def sweep_figure(study: RecordingStudy):
    """Paper Fig. 5: RMSE against α for each N, PCA-PCA solid, PCA-DCT dashed, α_opt marked."""
    ns = study.ns
    fig = _figure(3.2 * max(len(ns), 1), 3.6)
    axes = np.atleast_1d(fig.subplots(1, max(len(ns), 1)))
    for ax, n in zip(axes, ns, strict=True):
        ax.axvspan(*PAPER_PCA_DCT_RANGE, color="0.9", label="paper PCA-DCT α_opt")
        for pair in SWEEP_PAIRS:
            s = study.sweep(pair, n)
            colour, style = PAIR_STYLES[pair]
            ax.plot(
                s.alpha, np.maximum(s.rmse, DISPLAY_FLOOR_MM), style, color=colour, marker=".", ms=3, label=pair.upper()
            )
            opt = s.optimum()
            ax.axvline(opt["alpha"], color=colour, ls=":", lw=1)
            ax.plot(opt["alpha"], max(opt["rmse_mm"], DISPLAY_FLOOR_MM), "o", color=colour, mfc="none")
            rule = s.at(rule_config(n, study.n_frames, study.dim, ALPHA_2080)[0])
            ax.plot(rule["alpha"], max(rule["rmse_mm"], DISPLAY_FLOOR_MM), "x", color=colour)
        ax.set(yscale="log", xlim=(0, 1), xlabel="α = Ks/(Ks+Kt)", title=f"N = 2^{round(math.log2(n))}")
    axes[0].set_ylabel("RMSE (mm)")
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{study.name}: α sweep (o α_opt, x 20-80)")
    return fig


def _pareto(points: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left envelope of (cost, rmse): the least RMSE reachable at each cost."""
    p = np.array(sorted(points))
    keep = p[:, 1] < np.minimum.accumulate(np.r_[np.inf, p[:-1, 1]])
    return p[keep, 0], p[keep, 1]


def bytes_figure(study: RecordingStudy):
    """RMSE per coefficient beside RMSE per byte, best configurations of each pair."""
    f, d = study.n_frames, study.dim
    fig = _figure(11, 4.2)
    ax_n, ax_b = fig.subplots(1, 2, sharey=True)
    for pair, configs in configurations(study).items():
        colour, style = PAIR_STYLES[pair]
        rmse = [max(r, DISPLAY_FLOOR_MM) for r in configs.values()]
        costs = {
            ax_n: [ks * kt for ks, kt in configs],
            ax_b: [float32_bytes(pair, ks, kt, f, d) for ks, kt in configs],
        }
        for ax, cost in costs.items():
            ax.plot(
                *_pareto(list(zip(cost, rmse, strict=True))), style, color=colour, marker=".", ms=4, label=pair.upper()
            )
    codec = [(c["bytes"], c["rmse_mm"]) for c in study.codec.values() if "bytes" in c]
    if codec:
        ax_b.plot(*zip(*codec, strict=True), "*", color=PAIR_STYLES["pca-dct"][0], ms=9, label=".bst (PCA-DCT α_opt)")
    ax_b.axvline(FLOAT32_BYTES * f * d, color="0.5", lw=1, label="raw float32 data")
    ax_n.set(
        xscale="log",
        yscale="log",
        xlabel="coefficients N = Ks·Kt",
        ylabel="RMSE (mm)",
        title="per coefficient (paper's view)",
    )
    ax_b.set(xscale="log", xlabel="bytes (float32, bases included)", title="per byte")
    ax_b.legend(fontsize="small")
    fig.suptitle(f"{study.name}: least RMSE of each pair among the evaluated (Ks, Kt) (grid, sweeps, Ks = Kt, 20-80)")
    return fig


def alpha_figure(summaries: list[dict]):
    """α_opt against N for every recording, with the paper's claims."""
    fig = _figure(7, 4.2)
    ax = fig.subplots()
    ax.axhspan(*PAPER_PCA_DCT_RANGE, color="0.9", label="paper PCA-DCT (0.1, 0.3)")
    ax.axhline(PAPER_PCA_PCA_ALPHA, color="0.6", lw=1, label="paper PCA-PCA 0.5")
    ax.axhline(ALPHA_2080, color="0.6", ls="--", lw=1, label="20-80 rule")
    for k, pair in enumerate(SWEEP_PAIRS):
        colour, _ = PAIR_STYLES[pair]
        for i, s in enumerate(summaries):
            ns = [int(n) for n in s["alpha_opt"][pair]]
            jitter = (i - (len(summaries) - 1) / 2) * 0.04 + (k - 0.5) * 0.12
            ax.plot(
                np.log2(ns) + jitter,
                list(s["alpha_opt"][pair].values()),
                "o" if k else "s",
                color=colour,
                ms=4,
                alpha=0.7,
                label=pair.upper() if i == 0 else None,
            )
    ax.set(
        xticks=SWEEP_EXPONENTS,
        xticklabels=[f"2^{e}" for e in SWEEP_EXPONENTS],
        xlabel="N",
        ylabel="α_opt",
        ylim=(0, 1),
        title=f"α_opt over {len(summaries)} recording(s)",
    )
    ax.legend(fontsize="small", loc="upper right")
    return fig


def fig4_figure(summaries: list[dict], agg: dict):
    """Paper Fig. 4: PCA-DCT RMSE relative to PCA-PCA at α_opt and with 20-80, per N."""
    fig = _figure(7, 4.2)
    ax = fig.subplots()
    labels = [n for n in map(str, SWEEP_NS) if n in agg["fig4"]] + ["mean"]
    x = np.arange(len(labels))
    for k, (key, name) in enumerate((("opt", "α_opt"), ("20-80", "20-80"))):
        means = [agg["fig4"].get(n, {}).get(key) for n in labels]
        ax.bar(x + (k - 0.5) * 0.38, [m or 0.0 for m in means], 0.38, label=f"PCA-DCT at {name}", color=f"C{k + 1}")
        for s in summaries:
            vals = [s["fig4"].get(n, {}).get(key) for n in labels]
            ax.plot(x + (k - 0.5) * 0.38, [np.nan if v is None else v for v in vals], "k.", ms=3)
    ax.axhline(1.0, color="0.3", lw=1)
    ax.set(
        xticks=x,
        xticklabels=[f"2^{round(math.log2(int(n)))}" if n != "mean" else n for n in labels],
        yscale="log",
        ylabel="RMSE relative to PCA-PCA at α_opt",
        title=f"Fig. 4: mean over {len(summaries)} recording(s) (dots: each recording)",
    )
    ax.legend(fontsize="small")
    return fig
