"""The real recordings of ../shared/data/mocap (skipped where that folder is absent),
and the bundled samples (always): the done-when of the core issue, measured independently."""

from __future__ import annotations

import subprocess
import sys

import ezc3d
import numpy as np
import pytest

import bstcodec
from bstcodec.units import mm_per_unit

from .conftest import shared_recordings

BSTC = [sys.executable, "-m", "bstcodec"]
TOP = shared_recordings()
FORMATS = shared_recordings("formats")
UNREADABLE = {"no_points_rotation.c3d"}
#: SGI/MIPS files: ezc3d refuses them, bstcodec's own layout parser reads them (io/c3draw.py).
MIPS = {"sgi_int.c3d", "sgi_real.c3d"}


def independent_points(path) -> tuple[np.ndarray, dict]:
    """Points (mm) and metadata read with ezc3d alone; missing = NaN, residual < 0 or (0, 0, 0)."""
    c = ezc3d.c3d(str(path))
    p = c["parameters"]["POINT"]
    factor = mm_per_unit(p["UNITS"]["value"][0] if len(p["UNITS"]["value"]) else "mm")
    pts = np.transpose(c["data"]["points"][:3], (2, 1, 0)) * factor
    res = np.transpose(c["data"]["meta_points"]["residuals"][0], (1, 0))
    missing = (res < 0) | ~np.isfinite(pts).all(axis=2) | (pts == 0).all(axis=2)
    labels = []
    for name in ("LABELS", "LABELS2", "LABELS3"):
        if name in p:
            labels += [str(x).strip() for x in p[name]["value"]]
    meta = {
        "labels": labels[: pts.shape[1]],
        "rate": float(c["header"]["points"]["frame_rate"]),
        "first_frame": int(c["header"]["points"]["first_frame"]),
    }
    return np.where(missing[..., None], np.nan, pts), meta


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a).all(axis=2)
    return float(np.sqrt(np.mean(np.sum((a[ok] - b[ok]) ** 2, axis=1))))


def cli_round_trip(src, tmp_path, target: float):
    bst, out = tmp_path / "r.bst", tmp_path / "r.c3d"
    for args in (["encode", str(src), str(bst), "--rmse", f"{target}mm"], ["decode", str(bst), str(out)]):
        proc = subprocess.run([*BSTC, "-q", *args], capture_output=True, timeout=600)
        assert proc.returncode == 0, proc.stderr.decode()
    return out


def check_decoded(src, out, target: float) -> None:
    original, meta = independent_points(src)
    decoded, dmeta = independent_points(out)
    assert decoded.shape == original.shape
    assert dmeta == meta
    assert np.array_equal(np.isnan(decoded).any(axis=2), np.isnan(original).any(axis=2))
    assert rmse(original, decoded) <= target


@pytest.mark.parametrize("path", TOP, ids=[p.name for p in TOP])
def test_shared_recording_via_cli(path, tmp_path):
    out = cli_round_trip(path, tmp_path, 1.0)
    check_decoded(path, out, 1.0)


@pytest.mark.parametrize("target", [0.5, 2.0])
@pytest.mark.parametrize("path", TOP, ids=[p.name for p in TOP])
def test_shared_recording_budgets(path, target, tmp_path):
    decoded = bstcodec.decode(bstcodec.encode(bstcodec.read(path), rmse=target))
    out = tmp_path / "d.c3d"
    bstcodec.write(decoded, out)
    check_decoded(path, out, target)


@pytest.mark.parametrize("target", [0.5, 1.0, 2.0])
def test_bundled_sample(demo_sample, tmp_path, target):
    out = cli_round_trip(demo_sample, tmp_path, target)
    check_decoded(demo_sample, out, target)


@pytest.mark.parametrize("path", FORMATS, ids=[p.name for p in FORMATS])
def test_format_variants(path, tmp_path):
    if path.name in UNREADABLE:
        proc = subprocess.run([*BSTC, "encode", str(path), str(tmp_path / "x.bst")], capture_output=True, timeout=60)
        assert proc.returncode == 2
        err = proc.stderr.decode().strip()
        assert len(err.splitlines()) == 1 and "no 3D points" in err
        assert not (tmp_path / "x.bst").exists()
        return
    if path.name in MIPS:  # no independent reader: the points against bstcodec's reading, the bytes by cmp
        out = cli_round_trip(path, tmp_path, 1.0)
        assert out.stat().st_size == path.stat().st_size
        assert rmse(bstcodec.read(path).points, bstcodec.read(out).points) <= 1.0
        return
    out = cli_round_trip(path, tmp_path, 1.0)
    check_decoded(path, out, 1.0)


@pytest.mark.parametrize(
    "reference, variants",
    [
        ("pc_real.c3d", ("pc_int.c3d", "dec_int.c3d", "dec_real.c3d", "sgi_int.c3d", "sgi_real.c3d")),
        ("Eb015pr.c3d", ("Eb015pi.c3d", "Eb015vi.c3d", "Eb015vr.c3d", "EB015PI.c3d", "TESTAPI.c3d", "TESTDPI.c3d")),
    ],
)
def test_format_variants_hold_the_same_points(shared_mocap, reference, variants):
    """Intel/DEC x int/float files of one recording read as the same points, to one integer step."""
    folder = shared_mocap / "formats"
    ref = bstcodec.read(folder / reference).points
    step = abs(float(ezc3d.c3d(str(folder / reference))["parameters"]["POINT"]["SCALE"]["value"][0]))
    for name in variants:
        pts = bstcodec.read(folder / name).points
        assert np.array_equal(np.isnan(pts).any(axis=2), np.isnan(ref).any(axis=2))
        ok = np.isfinite(ref).all(axis=2)
        assert np.abs(pts[ok] - ref[ok]).max() <= step * 1.001


@pytest.mark.parametrize(
    "path",
    [p for p in TOP + FORMATS if p.name not in UNREADABLE | MIPS]
    or [pytest.param(None, marks=pytest.mark.skip("no shared"))],
    ids=lambda p: p.name if p else "none",
)
def test_nothing_lost_through_bst_and_back_to_c3d(path, tmp_path):
    """Analogs bit for bit, every non-layout parameter, frames and missing samples survive encode + decode."""
    from tools.check_nothing_lost import check

    assert check(path, tmp_path / "out.c3d") == []


@pytest.mark.parametrize("name", ["DEMO_SAMPLE", "SMALL_SAMPLE"])
def test_nothing_lost_on_bundled_samples(name, tmp_path):
    from bstcodec.io import samples
    from tools.check_nothing_lost import check

    assert check(getattr(samples, name), tmp_path / "out.c3d") == []


#: Format 2.0's modelling choices on the shared recordings they were made for:
#: (recording, target mm, the ModelChoice switch, smallest saving over the file without it).
#: Runs on the gappiest recordings (BTS 52 %, basket sprint 39 % missing; measured 25 % and
#: 32 % smaller at 0.5 mm when added); a basis per subject on the two-subject ones (two
#: actors; an actor and a box; measured 8-10 %).
MODEL_CHOICES = [
    ("BTS.c3d", 0.5, "runs", 0.15),
    ("kinematics_basket_sprint.c3d", 0.5, "runs", 0.15),
    ("kinematics_tennis_serve_2players.c3d", 1.0, "groups", 0.05),
    ("vicon_analogs.c3d", 1.0, "groups", 0.05),
]


@pytest.mark.parametrize(("name", "target", "switch", "saving"), MODEL_CHOICES)
def test_format_2_model_choices_pay_on_real_recordings(shared_mocap, name, target, switch, saving):
    """The default encoder picks the choice, meets the budget, and beats the file made without it.

    Copies (format 3.0) are left out on both sides: the comparison is the model's.
    """
    from bstcodec.apps import info
    from bstcodec.format.values import GROUPED_KINDS, Header
    from bstcodec.model import bilinear as model
    from bstcodec.model import budget

    motion = bstcodec.read(shared_mocap / name)
    motion.extras = None
    data = bstcodec.encode(motion, rmse=target, find_copies=False)
    if switch == "runs":
        assert info.summary(data)["mask_adaptive_runs"]
    else:
        assert bstcodec.format.bitstream.read(data).coded.shape.kind in GROUPED_KINDS
    assert bstcodec.rmse_3d(motion.points, bstcodec.decode(data).points) <= target
    header = Header(n_frames=motion.n_frames, n_markers=motion.n_markers, rate=motion.rate, units="mm")
    without = budget.ModelChoice(**{switch: False})
    reference = budget.Solver(model.analyse(motion.points), header, motion.labels, without).solve_rmse(target)
    assert len(data) <= (1 - saving) * reference.size


#: kinematics_tennis_serve_2players: the second player repeats the first 200 frames later
#: (39 markers over 399 of 599 frames, translated by (2000, -2000, 0) mm); both wear one marker set.
TWO_PLAYERS = "kinematics_tennis_serve_2players.c3d"


def test_copies_are_found_and_pay_on_the_two_player_recording(shared_mocap):
    """COPY holds the repeated player: 39 copies of 399 frames at lag 200, and the file is over 15 % smaller
    (18.8 % since the adaptive segments of 25 December, 34,100 against 41,979 bytes)."""
    from bstcodec.model import copies

    motion = bstcodec.read(shared_mocap / TWO_PLAYERS)
    motion.extras = None
    found = copies.find(motion.points)
    assert found is not None and len(found) == 39
    assert set(found.lag.tolist()) == {200} and set(found.count.tolist()) == {399}
    assert found.src.tolist() == list(range(39)) and found.dst.tolist() == list(range(39, 78))
    np.testing.assert_allclose(found.offset * found.step, np.tile([2000.0, -2000.0, 0.0], (39, 1)), atol=1e-3)
    data = bstcodec.encode(motion, rmse=0.5)
    decoded = bstcodec.decode(data)
    assert bstcodec.rmse_3d(motion.points, decoded.points) <= 0.5
    assert np.array_equal(np.isnan(decoded.points), np.isnan(motion.points))
    assert len(data) <= 0.85 * len(bstcodec.encode(motion, rmse=0.5, find_copies=False))


def test_shared_basis_pays_on_the_two_player_recording(shared_mocap):
    """Both players wear one marker set: the encoder stores one basis for both (kind 3), smaller than two."""
    from bstcodec.format.values import SHAPE_SHARED, Header
    from bstcodec.model import bilinear as model
    from bstcodec.model import budget, copies

    motion = bstcodec.read(shared_mocap / TWO_PLAYERS)
    points = copies.without(motion.points, copies.find(motion.points))
    header = Header(n_frames=motion.n_frames, n_markers=motion.n_markers, rate=motion.rate, units="mm")
    sizes = {}
    for shared in (True, False):
        solver = budget.Solver(model.analyse(points), header, motion.labels, budget.ModelChoice(shared=shared))
        result = solver.solve_rmse(0.5)
        sizes[shared] = (result.size, result.coded.shape.kind)
    assert sizes[True][1] == SHAPE_SHARED and sizes[False][1] != SHAPE_SHARED
    assert sizes[True][0] <= 0.99 * sizes[False][0]
