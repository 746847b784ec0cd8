"""The tables of ``bstc study`` (:mod:`bstcodec.apps.study`): ``summary.json``, the CSV files, ``summary.md``.

From a :class:`~.study_experiments.RecordingStudy`: the summary of one recording (α_opt, the paper's
Fig. 4 ratios, the checks of its claims, the bytes at α_opt), their aggregate over recordings, and the
text of each file. Needs nothing beyond numpy (no matplotlib).
"""

from __future__ import annotations

import math

import numpy as np

from .study_experiments import (
    ALPHA_2080,
    EXACT_RMSE_MM,
    FLOAT32_BYTES,
    PAIRS,
    PAPER_PCA_DCT_RANGE,
    PAPER_PCA_PCA_ALPHA,
    SWEEP_NS,
    SWEEP_PAIRS,
    RecordingStudy,
    float32_bytes,
    rule_config,
    stored_numbers,
)

#: Tolerance on |α_opt - 0.5| for "PCA-PCA optimum at 0.5" (α is quantised by integer Ks, Kt).
PCA_PCA_ALPHA_TOL = 0.05
#: Relative RMSE difference under which two basis pairs count as equally good.
COMPARE_RTOL = 1e-9
#: Significant digits of the floats in ``summary.json`` and the CSV files.
JSON_DIGITS = 6
CSV_DIGITS = 9


# --------------------------------------------------------------------------- summaries


def _round(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{JSON_DIGITS}g}")


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > EXACT_RMSE_MM else None


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def fig4_ratios(study: RecordingStudy) -> dict:
    """Per N: PCA-DCT RMSE relative to PCA-PCA at α_opt, with the 20-80 rule, and 20-80 vs α_opt."""
    out: dict = {}
    for n in study.ns:
        pp, pd = study.sweep("pca-pca", n), study.sweep("pca-dct", n)
        ref = pp.optimum()["rmse_mm"]
        opt = pd.optimum()["rmse_mm"]
        rule = pd.at(rule_config(n, study.n_frames, study.dim, ALPHA_2080)[0])["rmse_mm"]
        out[str(n)] = {"opt": _ratio(opt, ref), "20-80": _ratio(rule, ref), "20-80_vs_opt": _ratio(rule, opt)}
    out["mean"] = {k: _mean([v[k] for v in out.values()]) for k in ("opt", "20-80", "20-80_vs_opt")}
    return out


def _geomean_ratio(a: np.ndarray, b: np.ndarray) -> float:
    """Geometric mean of a / b over a grid (exact entries clipped at ``EXACT_RMSE_MM``)."""
    return float(np.exp(np.mean(np.log(np.maximum(a, EXACT_RMSE_MM) / np.maximum(b, EXACT_RMSE_MM)))))


def paper_checks(study: RecordingStudy) -> dict:
    """Numbers behind the paper's claims for one recording."""
    g = study.grid
    kt, ks = g["pca-pca"].shape
    k = min(kt, ks)
    sym = g["pca-pca"][:k, :k]
    asym = float(np.max(np.abs(sym - sym.T) / np.maximum(sym, EXACT_RMSE_MM)))
    dct_shape = {t: _geomean_ratio(g[f"dct-{t}"], g[f"pca-{t}"]) for t in ("pca", "dct")}
    blocked = {t: _geomean_ratio(study.blocked_grid[f"dctb-{t}"], g[f"pca-{t}"]) for t in ("pca", "dct")}
    tied = 1.0 + COMPARE_RTOL  # equal models (e.g. Kt = 1: the DC vector alone) differ only by rounding
    pca_wins = float(
        np.mean(
            np.concatenate(
                [(g["pca-pca"] <= g["dct-pca"] * tied).ravel(), (g["pca-dct"] <= g["dct-dct"] * tied).ravel()]
            )
        )
    )
    alpha_pd = {str(s.n): s.optimum()["alpha"] for s in study.sweeps["pca-dct"]}
    alpha_pp = {str(s.n): s.optimum()["alpha"] for s in study.sweeps["pca-pca"]}
    lo, hi = PAPER_PCA_DCT_RANGE
    return {
        "pca_pca_grid_max_asymmetry": asym,
        "pca_pca_alpha_at_half": {n: abs(a - PAPER_PCA_PCA_ALPHA) <= PCA_PCA_ALPHA_TOL for n, a in alpha_pp.items()},
        "pca_dct_alpha_in_paper_range": {n: lo < a < hi for n, a in alpha_pd.items()},
        "dct_shape_rmse_ratio_geomean": dct_shape,
        "dct_blocked_shape_rmse_ratio_geomean": blocked,
        "pca_shape_better_fraction": pca_wins,
        "max_rel_diff_all_entries_vs_valid_rmse": study.all_entries_gap,
    }


def bytes_views(study: RecordingStudy) -> dict:
    """Per N, PCA-PCA and PCA-DCT at their α_opt: RMSE, coefficients and bytes."""
    f, d = study.n_frames, study.dim
    out: dict = {}
    for n in study.ns:
        row = {}
        for pair in SWEEP_PAIRS:
            opt = study.sweep(pair, n).optimum()
            coefs, basis = stored_numbers(pair, opt["ks"], opt["kt"], f, d)
            row[pair] = {
                "ks": opt["ks"],
                "kt": opt["kt"],
                "rmse_mm": opt["rmse_mm"],
                "coefficients": coefs,
                "basis_numbers": basis,
                "bytes_float32": float32_bytes(pair, opt["ks"], opt["kt"], f, d),
            }
        if n in study.codec:
            row["pca-dct"]["codec"] = study.codec[n]
        out[str(n)] = row
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _round(float(x))
    return x


def recording_summary(study: RecordingStudy) -> dict:
    """The ``summary.json`` of one recording."""
    optima = {pair: {str(s.n): s.optimum() for s in study.sweeps[pair]} for pair in SWEEP_PAIRS}
    rules = {
        pair: {str(s.n): s.at(rule_config(s.n, study.n_frames, study.dim, ALPHA_2080)[0]) for s in study.sweeps[pair]}
        for pair in SWEEP_PAIRS
    }
    g = study.grid
    return _jsonable(
        {
            "recording": study.name,
            "path": study.path,
            "frames": study.n_frames,
            "markers": study.n_markers,
            "modelled_markers": study.n_modelled,
            "rate_hz": study.rate,
            "missing_fraction": study.missing,
            "rank": study.rank,
            "alpha_opt": {pair: {n: o["alpha"] for n, o in optima[pair].items()} for pair in SWEEP_PAIRS},
            "optimum": optima,
            "rule_20_80": rules,
            "fig4": fig4_ratios(study),
            "grid": {
                pair: {
                    "rmse_1x1_mm": float(v[0, 0]),
                    "rmse_max_mm": float(v[-1, -1]),
                    "ks_max": v.shape[1],
                    "kt_max": v.shape[0],
                }
                for pair, v in g.items()
            },
            "bytes": bytes_views(study),
            "checks": paper_checks(study),
            "timings_s": study.timings,
        }
    )


def _geomean_of(checks: list[dict], key: str) -> dict:
    return {t: float(np.exp(np.mean(np.log([c[key][t] for c in checks])))) for t in ("pca", "dct")}


def _stats(values: list) -> dict | None:
    """Mean, median, range and count of the defined values (None when there is none)."""
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    return {
        "mean": float(np.mean(vals)),
        "median": float(np.median(vals)),
        "min": min(vals),
        "max": max(vals),
        "recordings": len(vals),
    }


FIG4_KEYS = ("opt", "20-80", "20-80_vs_opt")


def aggregate(summaries: list[dict]) -> dict:
    """Aggregate over recordings: α_opt statistics per N, mean Fig. 4 ratios, check counts."""
    stats = {
        pair: {
            str(n): st
            for n in SWEEP_NS
            if (st := _stats([s["alpha_opt"][pair].get(str(n)) for s in summaries])) is not None
        }
        for pair in SWEEP_PAIRS
    }
    fig4_stats: dict = {}
    for n in [*map(str, SWEEP_NS), "mean"]:
        rows = [s["fig4"][n] for s in summaries if n in s["fig4"]]
        if rows:
            fig4_stats[n] = {k: _stats([r[k] for r in rows]) for k in FIG4_KEYS}
    checks = [s["checks"] for s in summaries]
    in_range = [v for c in checks for v in c["pca_dct_alpha_in_paper_range"].values()]
    at_half = [v for c in checks for v in c["pca_pca_alpha_at_half"].values()]
    return _jsonable(
        {
            "recordings": len(summaries),
            "alpha_opt": {pair: {n: st["mean"] for n, st in by_n.items()} for pair, by_n in stats.items()},
            "alpha_opt_stats": stats,
            "fig4": {n: {k: st and st["mean"] for k, st in row.items()} for n, row in fig4_stats.items()},
            "fig4_stats": fig4_stats,
            "checks": {
                "pca_dct_alpha_in_paper_range": f"{sum(in_range)} of {len(in_range)}",
                "pca_pca_alpha_at_half": f"{sum(at_half)} of {len(at_half)}",
                "dct_shape_rmse_ratio_geomean": _geomean_of(checks, "dct_shape_rmse_ratio_geomean"),
                "dct_blocked_shape_rmse_ratio_geomean": _geomean_of(checks, "dct_blocked_shape_rmse_ratio_geomean"),
                "pca_shape_better_fraction_min": min(c["pca_shape_better_fraction"] for c in checks),
                "max_rel_diff_all_entries_vs_valid_rmse": max(
                    c["max_rel_diff_all_entries_vs_valid_rmse"] for c in checks
                ),
            },
            "timings_s": {"total": sum(s["timings_s"].get("total", 0.0) for s in summaries)},
        }
    )


# --------------------------------------------------------------------------- files


def _fmt(x: float) -> str:
    return f"{x:.{CSV_DIGITS}g}"


def grid_csv(study: RecordingStudy) -> str:
    lines = ["basis,Ks,Kt,rmse_mm"]
    for pair in PAIRS:
        rmse = study.grid[pair]
        for ks in range(1, rmse.shape[1] + 1):
            for kt in range(1, rmse.shape[0] + 1):
                lines.append(f"{pair},{ks},{kt},{_fmt(rmse[kt - 1, ks - 1])}")
    return "\n".join(lines) + "\n"


def sweep_csv(study: RecordingStudy) -> str:
    lines = ["basis,N,Ks,Kt,n_coefs,alpha,rmse_mm,optimal,rule_20_80"]
    for pair in SWEEP_PAIRS:
        for s in study.sweeps[pair]:
            opt_ks = s.optimum()["ks"]
            rule_ks = rule_config(s.n, study.n_frames, study.dim, ALPHA_2080)[0]
            for ks, kt, a, r in zip(s.ks.tolist(), s.kt.tolist(), s.alpha.tolist(), s.rmse.tolist(), strict=True):
                lines.append(
                    f"{pair},{s.n},{ks},{kt},{ks * kt},{_fmt(a)},{_fmt(r)},{int(ks == opt_ks)},{int(ks == rule_ks)}"
                )
    return "\n".join(lines) + "\n"


def configurations(study: RecordingStudy) -> dict[str, dict[tuple[int, int], float]]:
    """Every evaluated (Ks, Kt) -> RMSE per pair: the grid, the sweeps, PCA-PCA's Ks = Kt = m."""
    out: dict[str, dict[tuple[int, int], float]] = {pair: {} for pair in PAIRS}
    for pair, rmse in study.grid.items():
        for kt in range(rmse.shape[0]):
            for ks in range(rmse.shape[1]):
                out[pair][(ks + 1, kt + 1)] = float(rmse[kt, ks])
    for pair, sweeps in study.sweeps.items():
        for s in sweeps:
            out[pair].update(zip(zip(s.ks.tolist(), s.kt.tolist(), strict=True), s.rmse.tolist(), strict=True))
    for pair, extra in study.extra_configs.items():
        out[pair].update({(ks, kt): r for ks, kt, r in extra})
    return out


def bytes_csv(study: RecordingStudy) -> str:
    f, d = study.n_frames, study.dim
    codec_at = {}
    for n, c in study.codec.items():
        if "bytes" in c:
            opt = study.sweep("pca-dct", n).optimum()
            codec_at[(opt["ks"], opt["kt"])] = c
    lines = ["basis,Ks,Kt,n_coefs,basis_numbers,bytes_float32,rmse_mm,codec_bytes,codec_rmse_mm"]
    for pair, configs in configurations(study).items():
        for (ks, kt), rmse in sorted(configs.items()):
            coefs, basis = stored_numbers(pair, ks, kt, f, d)
            c = codec_at.get((ks, kt)) if pair == "pca-dct" else None
            tail = f"{c['bytes']},{_fmt(c['rmse_mm'])}" if c else ","
            lines.append(f"{pair},{ks},{kt},{coefs},{basis},{FLOAT32_BYTES * (coefs + basis)},{_fmt(rmse)},{tail}")
    return "\n".join(lines) + "\n"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _num(x: float | None, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}g}"


def _alpha_rows(s: dict) -> list[list[str]]:
    rows = []
    for n in map(str, SWEEP_NS):
        if n not in s["alpha_opt"]["pca-dct"]:
            continue
        o_pp, o_pd = s["optimum"]["pca-pca"][n], s["optimum"]["pca-dct"][n]
        f4 = s["fig4"][n]
        rows.append(
            [
                n,
                f"{o_pp['alpha']:.3f} ({o_pp['ks']}x{o_pp['kt']})",
                _num(o_pp["rmse_mm"]),
                f"{o_pd['alpha']:.3f} ({o_pd['ks']}x{o_pd['kt']})",
                _num(o_pd["rmse_mm"]),
                f"{o_pd['near_optimal_alpha'][0]:.2f}–{o_pd['near_optimal_alpha'][1]:.2f}",
                _num(s["rule_20_80"]["pca-dct"][n]["rmse_mm"]),
                _num(f4["opt"]),
                _num(f4["20-80"]),
                _num(f4["20-80_vs_opt"]),
            ]
        )
    return rows


def _codec_cell(codec: dict | None) -> str:
    if codec is None:
        return "–"
    if "bytes" not in codec:
        return "coder failed"
    return f"{codec['bytes']} ({_num(codec['rmse_mm'])} mm)"


def _bytes_rows(s: dict) -> list[list[str]]:
    rows = []
    for n, row in s["bytes"].items():
        pp, pd = row["pca-pca"], row["pca-dct"]
        rows.append(
            [
                n,
                _num(pp["rmse_mm"]),
                str(pp["bytes_float32"]),
                _num(pd["rmse_mm"]),
                str(pd["bytes_float32"]),
                _codec_cell(pd.get("codec")),
            ]
        )
    return rows


def summary_md(summaries: list[dict], agg: dict, command: str) -> str:
    """The report's ``summary.md``: aggregate first, then one section per recording."""
    lines = [
        "# bstc study report",
        "",
        f"Command: `{command}`",
        "",
        "3D RMSE in mm over the valid samples; bases fitted on the mean-centred S, mean added back. "
        "Pairs are shape-temporal. α = Ks / (Ks + Kt).",
        "",
    ]
    lines += [
        f"## Aggregate over {agg['recordings']} recording(s)",
        "",
        "α_opt per N: mean (median, min–max, recordings). Fig. 4 ratios: mean (median) over recordings; "
        "PCA-PCA at its α_opt is the reference, undefined where PCA-PCA is exact.",
        "",
    ]
    rows = []
    for n in [str(n) for n in SWEEP_NS if str(n) in agg["alpha_opt_stats"]["pca-dct"]] + ["mean"]:
        cells = [n]
        for pair in SWEEP_PAIRS:
            st = agg["alpha_opt_stats"][pair].get(n)
            cells.append(
                f"{st['mean']:.3f} ({st['median']:.3f}, {st['min']:.3f}–{st['max']:.3f}, {st['recordings']})"
                if st
                else ""
            )
        f4 = agg["fig4_stats"].get(n, {})
        cells += [f"{_num(f4[k]['mean'])} ({_num(f4[k]['median'])})" if f4.get(k) else "–" for k in FIG4_KEYS]
        rows.append(cells)
    lines += _table(
        [
            "N",
            "α_opt PCA-PCA",
            "α_opt PCA-DCT",
            "PCA-DCT/PCA-PCA at α_opt",
            "PCA-DCT 20-80/PCA-PCA α_opt",
            "PCA-DCT 20-80/α_opt",
        ],
        rows,
    )
    c = agg["checks"]
    ratios = c["dct_shape_rmse_ratio_geomean"]
    blocked = c["dct_blocked_shape_rmse_ratio_geomean"]
    lines += [
        "",
        f"- PCA-DCT α_opt in the paper's (0.1, 0.3): {c['pca_dct_alpha_in_paper_range']} (recording, N) cases",
        f"- PCA-PCA α_opt within ±{PCA_PCA_ALPHA_TOL} of 0.5: {c['pca_pca_alpha_at_half']} cases",
        f"- DCT instead of PCA as shape basis multiplies the grid RMSE by {ratios['pca']:.3g}"
        f" (PCA trajectories) and {ratios['dct']:.3g} (DCT trajectories), geometric means over the grid;"
        f" with the coordinates blocked by axis (x..., y..., z...) {blocked['pca']:.3g} and {blocked['dct']:.3g}",
        f"- PCA shape at least as good as DCT shape in ≥ {100 * c['pca_shape_better_fraction_min']:.1f} % of the grid"
        " of every recording",
        f"- Largest relative difference between the all-entries (Parseval) and the valid-sample RMSE on a grid:"
        f" {100 * c['max_rel_diff_all_entries_vs_valid_rmse']:.1f} %",
        f"- Total time {agg['timings_s']['total']:.1f} s",
        "",
    ]
    for s in summaries:
        lines += [
            f"## {s['recording']}",
            "",
            f"{s['frames']} frames at {s['rate_hz']:g} Hz, {s['modelled_markers']} modelled markers of "
            f"{s['markers']}, {100 * s['missing_fraction']:.1f} % missing samples, rank {s['rank']}; "
            f"{s['timings_s']['total']:.2f} s.",
            "",
        ]
        lines += _table(
            [
                "N",
                "PCA-PCA α_opt (Ks x Kt)",
                "RMSE",
                "PCA-DCT α_opt (Ks x Kt)",
                "RMSE",
                "near-opt α",
                "RMSE 20-80",
                "Fig.4 opt",
                "Fig.4 20-80",
                "20-80/opt",
            ],
            _alpha_rows(s),
        )
        lines += ["", "Cost at α_opt (float32 bytes with bases; real .bst for PCA-DCT):", ""]
        lines += _table(
            ["N", "PCA-PCA RMSE", "PCA-PCA bytes", "PCA-DCT RMSE", "PCA-DCT bytes", ".bst bytes"], _bytes_rows(s)
        )
        g = s["grid"]
        lines += [
            "",
            "Grid RMSE at Ks = Kt = 1 and at the largest Ks, Kt: "
            + ", ".join(f"{p} {_num(g[p]['rmse_1x1_mm'])} → {_num(g[p]['rmse_max_mm'])}" for p in PAIRS),
            "",
        ]
    return "\n".join(lines)
