"""``bstc study``: the paper's experiments, checked against direct reconstructions."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from bstcodec.apps import study, study_report
from bstcodec.apps import study_experiments as experiments
from bstcodec.apps.cli import main
from bstcodec.errors import DataLossWarning, InputError
from bstcodec.io import read
from bstcodec.model import bases
from bstcodec.model.bilinear import analyse
from bstcodec.motion import Motion, rmse_3d, valid_mask

#: Relative agreement required between the study and a direct reconstruction.
#: The dual PCA (eigh of the 3P x 3P scatter) loses a little on rank-deficient data.
RTOL = 1e-6
#: Absolute slack (mm) for configurations that reproduce the data exactly.
ATOL_MM = 1e-7


# --------------------------------------------------------------------------- independent reference


class Direct:
    """Independent reference: Θ (Θᵀ S B) Bᵀ + mean with every basis an explicit matrix.

    Shape PCA from :func:`bases.pca`, trajectory PCA from the eigenvectors of the
    F x F matrix S Sᵀ, DCTs from :func:`bases.dct_matrix`; the error is measured
    by :func:`rmse_3d` on the valid samples of the original points.
    """

    def __init__(self, points: np.ndarray):
        self.points = points
        self.a = analyse(points, smooth=False)  # the study fills gaps linearly
        self.xc = self.a.x - self.a.mean
        self.shape_pca = bases.pca(self.xc)[1]
        energy, vectors = np.linalg.eigh(self.xc @ self.xc.T)
        self.trajectory_pca = vectors[:, np.argsort(energy)[::-1]]

    def rmse(self, pair: str, ks: int, kt: int) -> float:
        f, d = self.xc.shape
        shape, temporal = pair.split("-")
        if shape == "pca":
            b = self.shape_pca[:, :ks]
        elif shape == "dctb":  # DCT over the coordinates blocked by axis: column 3p + c is row c·P + p
            marker, axis = np.divmod(np.arange(d), 3)
            b = bases.dct_matrix(d, min(ks, d))[axis * (d // 3) + marker]
        else:
            b = bases.dct_matrix(d, min(ks, d))
        theta = self.trajectory_pca[:, :kt] if temporal == "pca" else bases.dct_matrix(f, min(kt, f))
        recon = theta @ (theta.T @ self.xc @ b) @ b.T + self.a.mean
        out = np.full(self.points.shape, np.nan)
        out[:, self.a.modelled] = recon.reshape(f, -1, 3)
        return rmse_3d(self.points, out, valid_mask(self.points))


def synthetic(frames: int = 64, markers: int = 9, gaps: bool = True, seed: int = 0) -> np.ndarray:
    """Smooth marker trajectories with noise; gaps of several kinds when asked."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)[:, None]
    d = markers * 3
    x = (
        rng.normal(0, 200, (1, d))
        + 60 * np.sin(2 * np.pi * t * rng.uniform(0.5, 3, (1, d)) + rng.uniform(0, 6, (1, d)))
        + 20 * t * rng.normal(0, 1, (1, d))
        + rng.normal(0, 2, (frames, d))
    )
    points = x.reshape(frames, markers, 3)
    if gaps:
        points[10:25, 2] = np.nan  # a gap inside
        points[frames - 20 :, 5] = np.nan  # a gap at the end
        points[:, 7] = np.nan  # a marker never seen (not modelled)
        points[rng.random((frames, markers)) < 0.05] = np.nan  # scattered dropouts
    return points


def motion_of(points: np.ndarray) -> Motion:
    return Motion(points, [f"m{i}" for i in range(points.shape[1])], 100.0)


@pytest.fixture(scope="module")
def small_points() -> np.ndarray:
    from bstcodec.io.samples import SMALL_SAMPLE

    return read(SMALL_SAMPLE).points


def _check_grid(points: np.ndarray, step: int = 1) -> None:
    result = experiments.study_recording(motion_of(points), "t", "t", with_codec=False)
    direct = Direct(points)
    for pair in experiments.PAIRS + experiments.BLOCKED_PAIRS:
        grid = result.grid[pair] if pair in result.grid else result.blocked_grid[pair]
        for kt in range(1, grid.shape[0] + 1, step):
            for ks in range(1, grid.shape[1] + 1, step):
                ref = direct.rmse(pair, ks, kt)
                assert grid[kt - 1, ks - 1] == pytest.approx(ref, rel=RTOL, abs=ATOL_MM), (pair, ks, kt)


# --------------------------------------------------------------------------- grid (paper Figs. 1-3)


def test_grid_matches_direct_reconstruction_on_small_sample(small_points):
    assert small_points.shape[:2] == (29, 54)
    _check_grid(small_points, step=2)


@pytest.mark.parametrize("gaps", [True, False])
def test_grid_matches_direct_reconstruction_on_synthetic(gaps):
    _check_grid(synthetic(gaps=gaps))


def test_grid_is_capped_by_frames_and_coordinates():
    points = synthetic(frames=12, markers=3, gaps=False)  # F = 12, 3P = 9
    result = experiments.study_recording(motion_of(points), "t", "t", with_codec=False)
    assert result.grid["pca-dct"].shape == (12, 9)
    # the full DCT in time and the full shape space reproduce the data
    assert result.grid["dct-dct"][-1, -1] < ATOL_MM


def test_pca_pca_is_the_truncated_svd_of_rank_min_ks_kt():
    prep = experiments.prepare(synthetic())
    table = experiments.coefficient_table(prep, "pca-pca")
    grid = experiments.grid_errors(prep, "pca-pca", table)
    ranked = experiments.rank_errors(prep, prep.rank)
    k = np.arange(grid.shape[0])[:, None], np.arange(grid.shape[1])[None, :]
    np.testing.assert_allclose(grid, ranked[np.minimum(*k) + 1], rtol=1e-9)
    np.testing.assert_allclose(grid, grid.T, rtol=1e-12)


def test_dual_trajectory_pca_spans_the_f_by_f_eigenvectors():
    prep = experiments.prepare(synthetic(gaps=False))
    energy, vectors = np.linalg.eigh(prep.xc @ prep.xc.T)
    top = vectors[:, np.argsort(energy)[::-1][: prep.rank]]
    np.testing.assert_allclose(prep.u.T @ prep.u, np.eye(prep.rank), atol=1e-9)
    np.testing.assert_allclose(prep.u @ prep.u.T, top @ top.T, atol=1e-8)


# --------------------------------------------------------------------------- α sweep (paper Fig. 5)


def test_sweep_configurations_follow_section_3_3():
    ks, kt = experiments.sweep_configs(1024, 300, 60)
    assert (ks[0], ks[-1]) == (math.ceil(1024 / 300), 60)
    np.testing.assert_array_equal(kt, np.floor(1024 / ks + 0.5))
    ks, kt = experiments.sweep_configs(4, 300, 60)
    np.testing.assert_array_equal(ks, [1, 2, 3, 4])
    np.testing.assert_array_equal(kt, [4, 2, 1, 1])
    assert experiments.sweep_ns(100, 30) == [4, 32, 1024]
    assert experiments.rule_config(1024, 300, 60, 0.2) == (16, 64)  # eq. 11: round(sqrt(1024/4)) = 16


def test_sweep_matches_direct_reconstruction():
    points = synthetic(frames=80, markers=8)
    result = experiments.study_recording(motion_of(points), "t", "t", with_codec=False)
    direct = Direct(points)
    for pair in experiments.SWEEP_PAIRS:
        for s in result.sweeps[pair]:
            for i in range(0, len(s.ks), 4):
                ref = direct.rmse(pair, int(s.ks[i]), int(s.kt[i]))
                assert s.rmse[i] == pytest.approx(ref, rel=RTOL, abs=ATOL_MM), (pair, s.n, s.ks[i])


def test_sweep_properties():
    points = synthetic(frames=200, markers=12, gaps=False)  # 3P = 36 >= sqrt(1024)
    result = experiments.study_recording(motion_of(points), "t", "t", with_codec=False)
    assert result.ns == [4, 32, 1024]
    for pair in experiments.SWEEP_PAIRS:
        for s in result.sweeps[pair]:
            assert np.all((s.alpha > 0) & (s.alpha < 1))
            opt = s.optimum()
            assert opt["rmse_mm"] == pytest.approx(s.rmse.min())
            lo, hi = opt["near_optimal_alpha"]
            assert lo <= opt["alpha"] <= hi
            rule = s.at(experiments.rule_config(s.n, result.n_frames, result.dim, experiments.ALPHA_2080)[0])
            assert opt["rmse_mm"] <= rule["rmse_mm"]
    # PCA-PCA on gap-free data is Eckart-Young: the optimum is Ks = Kt = sqrt(N)
    for n in (4, 1024):
        assert result.sweep("pca-pca", n).optimum()["alpha"] == pytest.approx(0.5)
    # the grid and the sweep agree where they overlap (N = 4)
    s = result.sweep("pca-dct", 4)
    for ks, kt, r in zip(s.ks, s.kt, s.rmse, strict=True):
        assert r == pytest.approx(result.grid["pca-dct"][kt - 1, ks - 1], rel=1e-9)


def test_fig4_ratios_and_bytes_model():
    points = synthetic(frames=200, markers=12)
    result = experiments.study_recording(motion_of(points), "t", "t", with_codec=False)
    f4 = study_report.fig4_ratios(result)
    for n in result.ns:
        assert f4[str(n)]["20-80"] >= f4[str(n)]["opt"] > 0  # 20-80 is never better than α_opt
    f, d = 200, 36
    assert experiments.stored_numbers("pca-pca", 3, 5, f, d) == (15, d + d * 3 + f * 5)
    assert experiments.stored_numbers("pca-dct", 3, 5, f, d) == (15, d + d * 3)
    assert experiments.stored_numbers("dct-pca", 3, 5, f, d) == (15, d + f * 5)
    assert experiments.stored_numbers("dct-dct", 3, 5, f, d) == (15, d)
    assert experiments.float32_bytes("dct-dct", 3, 5, f, d) == 4 * (15 + d)


def test_codec_bytes_measure_a_real_file():
    motion = motion_of(synthetic(frames=120, markers=8))
    prep = experiments.prepare(motion.points)
    table = experiments.coefficient_table(prep, "pca-dct")
    model = float(prep.rmse(experiments.config_errors(prep, "pca-dct", table, np.array([4]), np.array([20]))[0]))
    result = experiments.codec_bytes(motion, 4, 20, model)
    assert result["bytes"] > 0
    assert model <= result["rmse_mm"] <= result["target_rmse_mm"]


def test_too_short_recording_is_an_input_error():
    with pytest.raises(InputError, match="at least"):
        experiments.prepare(synthetic(frames=1, markers=3, gaps=False))
    with pytest.raises(InputError, match="valid sample"):
        experiments.prepare(np.full((10, 2, 3), np.nan))


# --------------------------------------------------------------------------- command


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _stub_figures(monkeypatch) -> None:
    """Replace figure rendering (about a second each) where the figures are not under test."""
    monkeypatch.setattr(study, "_write_figure", lambda path, fig, force: path.write_bytes(b"png"))


def test_command_writes_the_report_and_refuses_to_overwrite(tmp_path, small_sample, capsys, monkeypatch):
    out = tmp_path / "report"
    assert main(["study", str(small_sample), "--out", str(out), "-q"]) == 0
    rec = out / small_sample.stem
    for name in study.RECORDING_FILES:
        assert (rec / name).stat().st_size > 0, name
    for name in study.REPORT_FILES:
        assert (out / name).stat().st_size > 0, name
    grid = _read_csv(rec / "grid.csv")
    assert list(grid[0]) == ["basis", "Ks", "Kt", "rmse_mm"]
    assert {r["basis"] for r in grid} == set(experiments.PAIRS)
    assert len(grid) == 4 * 20 * 20
    sweep = _read_csv(rec / "sweep.csv")
    assert {r["basis"] for r in sweep} == {"pca-pca", "pca-dct"}
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["alpha_opt"]) == {"pca-pca", "pca-dct"}
    assert set(summary["alpha_opt"]["pca-dct"]) == {"4", "32", "1024"}  # 29 x 156 < 2^15
    per = summary["per_recording"][0]
    assert per["alpha_opt"] == summary["alpha_opt"]
    assert "fig4" in per and "timings_s" in per
    for row in per["bytes"].values():  # the real coder was asked at every α_opt of PCA-DCT
        assert set(row["pca-dct"]["codec"]) & {"bytes", "error"}
    assert _read_csv(rec / "bytes.csv")[0].keys() >= {"basis", "Ks", "Kt", "bytes_float32", "rmse_mm", "codec_bytes"}
    assert "## optotrak" in (out / "summary.md").read_text()

    assert (rec / "grid.png").read_bytes().startswith(b"\x89PNG")

    capsys.readouterr()
    assert main(["study", str(small_sample), "--out", str(out), "--no-codec"]) == 4
    assert "already exists" in capsys.readouterr().err
    _stub_figures(monkeypatch)
    assert main(["study", str(small_sample), "--out", str(out), "--no-codec", "-f"]) == 0
    assert capsys.readouterr().out.startswith("optotrak: 29 frames x 52 markers")


def test_command_aggregates_several_recordings(tmp_path, small_sample, monkeypatch):
    _stub_figures(monkeypatch)
    other = tmp_path / "synthetic.c3d"
    from bstcodec.io import write

    write(motion_of(synthetic(frames=150, markers=10)), other)
    out = tmp_path / "report"
    assert main(["study", str(small_sample), str(other), str(small_sample), "--out", str(out), "--no-codec", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recordings"] == 3
    assert [s["recording"] for s in summary["per_recording"]] == ["optotrak", "synthetic", "optotrak-2"]
    stats = summary["alpha_opt_stats"]["pca-dct"]["4"]
    assert stats["recordings"] == 3 and stats["min"] <= summary["alpha_opt"]["pca-dct"]["4"] <= stats["max"]


#: ``bstc`` in a process where matplotlib cannot be imported, as after the README's first command
#: (``pip install .``, no extras): ``None`` in sys.modules makes every ``import matplotlib...`` fail.
_NO_MATPLOTLIB = (
    "import sys; sys.modules['matplotlib'] = None; from bstcodec.apps.cli import main; raise SystemExit(main())"
)


def test_command_without_matplotlib_writes_the_tables_and_says_how_to_get_the_figures(tmp_path, small_sample):
    """Without matplotlib: the tables, one line saying how to get the figures, exit 0 (issue 25)."""
    tomllib = pytest.importorskip("tomllib")
    out = tmp_path / "report"
    cmd = [sys.executable, "-c", _NO_MATPLOTLIB, "study", str(small_sample), "--out", str(out), "--no-codec"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    rec = out / small_sample.stem
    tables = [rec / f for f in study.RECORDING_FILES] + [out / f for f in study.REPORT_FILES]
    tables = [p for p in tables if p.suffix != ".png"]
    assert {p.suffix for p in tables} == {".csv", ".json", ".md"}
    for path in tables:
        assert path.stat().st_size > 0, path
    assert len(_read_csv(rec / "grid.csv")) == 4 * 20 * 20
    assert json.loads((out / "summary.json").read_text())["recordings"] == 1
    assert not list(out.rglob("*.png"))
    assert done.stdout.startswith(f"{small_sample.stem}: 29 frames x ")
    hint = [line for line in done.stderr.splitlines() if "matplotlib" in line or "figures" in line]
    assert len(hint) == 1, done.stderr  # (the sample's own truncation warning may stand beside it)
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    extras = pyproject["project"]["optional-dependencies"]
    named = [e for e in extras if f"pip install 'bstcodec[{e}]'" in hint[0]]
    assert len(named) == 1 and any(d.startswith("matplotlib") for d in extras[named[0]]), hint
    # a second run without -f is refused on the tables the first one wrote
    again = subprocess.run(cmd + ["-q"], capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 4 and "already exists" in again.stderr, again.stderr


def test_command_errors_are_one_line(tmp_path, capsys):
    assert main(["study", str(tmp_path / "missing.c3d"), "--out", str(tmp_path / "r")]) == 2
    (tmp_path / "file").write_text("x")
    capsys.readouterr()
    assert main(["study", str(tmp_path / "missing.c3d"), "--out", str(tmp_path / "file")]) == 4
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a directory" in err


# --------------------------------------------------------------------------- shared recordings


def test_shared_recording_with_gaps_matches_direct_reconstruction(shared_mocap):
    path = shared_mocap / "BTS.c3d"  # 675 frames, 22 markers, 52 % missing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)
        motion = read(path)
    result = experiments.study_recording(motion, path.stem, str(path), with_codec=False)
    assert result.missing > 0.5
    direct = Direct(motion.points)
    rng = np.random.default_rng(1)
    for pair in experiments.PAIRS:
        for kt, ks in rng.integers(1, 21, (3, 2)):
            ref = direct.rmse(pair, int(ks), int(kt))
            assert result.grid[pair][kt - 1, ks - 1] == pytest.approx(ref, rel=RTOL), (pair, ks, kt)
    s = result.sweep("pca-dct", 1024)
    opt = s.optimum()
    assert opt["rmse_mm"] == pytest.approx(direct.rmse("pca-dct", opt["ks"], opt["kt"]), rel=RTOL)
