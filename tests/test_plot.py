"""``bstc plot``: the figures exist and carry the expected data (not pixel-compared)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import bstcodec
from bstcodec.apps import cli, plot, view
from bstcodec.errors import EXIT_IO, EXIT_OK, InputError, UsageError
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE
from bstcodec.motion import Motion

matplotlib = pytest.importorskip("matplotlib", reason="bstc plot needs matplotlib (pip install 'bstcodec[plot]')")
matplotlib.use("Agg")
from matplotlib import image  # noqa: E402 - after the backend is chosen

ERROR_PNGS = (plot.ERROR_OVER_TIME, plot.ERROR_PER_MARKER, plot.WORST_MARKERS)
#: A fixed-size paper model: no model-size search, the quickest real encode.
QUICK_ENCODE = {"model": "paper", "ks": 10, "kt": 10, "rmse": "4mm"}
#: The one budget the end-to-end test encodes (each encode takes seconds).
TEST_BUDGET_MM = 4.0


@pytest.fixture(scope="module")
def small_bst(tmp_path_factory) -> Path:
    """The bundled 29 x 54 sample as a real .bst (a fixed-size paper model: the quickest encode)."""
    path = tmp_path_factory.mktemp("plot") / "small.bst"
    path.write_bytes(bstcodec.encode(view.load(str(SMALL_SAMPLE)), **QUICK_ENCODE))
    return path


@pytest.fixture
def comparison() -> view.Comparison:
    """A synthetic decoded copy of the small sample: known errors, one marker much worse, a lost sample."""
    original = view.load(str(SMALL_SAMPLE))
    rng = np.random.default_rng(0)
    points = original.points + rng.normal(0, 0.5, original.points.shape)
    points[:, 7] += 5.0  # marker 7 is the worst
    points[3, 9] = np.nan  # present in the original, lost in the decoded
    decoded = Motion(points=points, labels=original.labels, rate=original.rate, first_frame=original.first_frame)
    return view.compare(decoded, original)


def _nan_equal(a, b) -> bool:
    return np.allclose(np.asarray(a, float), np.asarray(b, float), equal_nan=True)


def test_error_over_time_data(comparison):
    fig = plot.fig_error_over_time(comparison, "x")
    top, bottom = fig.axes
    t = np.arange(comparison.decoded.n_frames) / comparison.decoded.rate
    assert _nan_equal(top.lines[0].get_xdata(), t)
    assert _nan_equal(top.lines[0].get_ydata(), comparison.frame_rmse())
    assert _nan_equal(top.lines[1].get_ydata(), comparison.frame_max())
    assert top.get_ylabel() == "3D error (mm)" and bottom.get_xlabel() == "time (s)"
    assert _nan_equal(bottom.lines[0].get_ydata(), bstcodec.valid_mask(comparison.original.points).sum(axis=1))
    assert comparison.lost[3, 9] and np.isnan(comparison.error[3, 9])


def test_error_per_marker_data(comparison):
    fig = plot.fig_error_per_marker(comparison)
    (ax,) = fig.axes
    rmse = comparison.marker_rmse()
    widths = [bar.get_width() for bar in ax.patches]
    assert len(widths) == min(plot.MAX_BARS, comparison.decoded.n_markers)
    assert widths == sorted(widths, reverse=True) and widths[0] == pytest.approx(np.nanmax(rmse))
    assert ax.get_yticklabels()[0].get_text() == comparison.decoded.labels[7]
    order = comparison.worst_markers(plot.MAX_BARS)
    assert _nan_equal(ax.lines[0].get_xdata(), comparison.marker_max()[order])


def test_worst_markers_data(comparison):
    fig = plot.fig_worst_markers(comparison, 2)
    axes = np.array(fig.axes).reshape(2, 4)
    worst = comparison.worst_markers(2)
    assert worst[0] == 7
    for k in range(3):
        assert _nan_equal(axes[0, k].lines[0].get_ydata(), comparison.original.points[:, 7, k])
        assert _nan_equal(axes[0, k].lines[1].get_ydata(), comparison.decoded.points[:, 7, k])
    assert _nan_equal(axes[1, 3].lines[0].get_ydata(), comparison.error[:, worst[1]])
    assert axes[0, 0].get_title(loc="left").startswith(comparison.decoded.labels[7])


def test_rate_distortion_data():
    points = [plot.RatePoint(1.0, 9000, 0.99, 5.0, 1.0), plot.RatePoint(2.0, 5000, 1.98, 9.0, 1.0)]
    fig = plot.fig_rate_distortion(points, this=(6000, 1.5), source_bytes=300_000, name="x")
    (ax,) = fig.axes
    assert _nan_equal(ax.lines[0].get_xdata(), [9.0, 5.0]) and _nan_equal(ax.lines[0].get_ydata(), [0.99, 1.98])
    assert _nan_equal(ax.lines[1].get_xdata(), [6.0]) and _nan_equal(ax.lines[1].get_ydata(), [1.5])
    assert ax.get_xlabel() == "file size (kB)" and ax.get_ylabel() == "3D RMSE (mm)"


def test_parse_budgets():
    assert plot.parse_budgets("2,0.5, 1mm,0.1cm") == (0.5, 1.0, 2.0)
    assert plot.parse_budgets("none") == () and plot.parse_budgets("") == ()
    with pytest.raises(UsageError):
        plot.parse_budgets("two")


def test_cli_writes_every_figure_and_the_curve(small_bst, tmp_path):
    out = tmp_path / "figs" / "deep"
    argv = ["plot", str(small_bst), "--compare", str(SMALL_SAMPLE), "-o", str(out), "--budgets", f"{TEST_BUDGET_MM}"]
    assert cli.main(argv) == EXIT_OK
    for name in (*ERROR_PNGS, plot.RATE_DISTORTION):
        pixels = image.imread(out / name)
        assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.std() > 0, name
    header, row = (out / plot.RATE_DISTORTION_CSV).read_text().splitlines()
    budget, size, rmse, _, _ = row.split(",")
    assert header.startswith("budget_mm,bytes,rmse_mm")
    assert float(budget) == TEST_BUDGET_MM and int(size) > 0 and 0 < float(rmse) <= TEST_BUDGET_MM


def test_cli_refuses_to_overwrite(small_bst, tmp_path, capsys):
    argv = ["plot", str(small_bst), "--compare", str(SMALL_SAMPLE), "-o", str(tmp_path), "--budgets", "none"]
    assert cli.main(argv) == EXIT_OK
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(ERROR_PNGS)
    assert cli.main(argv) == EXIT_IO
    assert "already exists" in capsys.readouterr().err
    assert cli.main([*argv, "--force", "--worst", "1"]) == EXIT_OK


def test_cli_rejects_another_recording(small_bst, tmp_path, capsys):
    argv = ["plot", str(small_bst), "--compare", str(DEMO_SAMPLE), "-o", str(tmp_path), "--budgets", "none"]
    assert cli.main(argv) == InputError.exit_code
    assert "do not match" in capsys.readouterr().err
