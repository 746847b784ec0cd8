"""``bstc view``: the embedded data, the page in a real headless browser (Debian's chromium)."""

from __future__ import annotations

import base64
import json
import math
import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

import bstcodec
from bstcodec.apps import cli, view
from bstcodec.errors import EXIT_IO, EXIT_OK, InputError
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE
from bstcodec.motion import Motion

from .conftest import shared_recordings

CHROMIUM = shutil.which("chromium")
#: Flags the closed network of the test machines needs (without them chromium waits on connections).
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]
BROWSER_TIMEOUT_S = 90
WINDOW = (800, 600)
#: A screenshot is "not blank" when its pixels vary at least this much (standard deviation, 0-255 scale).
MIN_PIXEL_STD = 5.0
#: ...and holds at least this many distinct colours.
MIN_COLOURS = 20
#: The player's JavaScript and markup must stay small.
MAX_TEMPLATE_BYTES = 40_000
#: The bundled walking recording decimated to this limit (marker-frames).
SMALL_LIMIT = 6000

#: A fixed-size paper model: no model-size search, the quickest real encode.
QUICK_ENCODE = {"model": "paper", "ks": 10, "kt": 10, "rmse": "4mm"}

needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium; .ci/run does it)"
)


# --------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def small_bst(tmp_path_factory) -> Path:
    """The bundled 29 x 54 sample as a real .bst (a fixed-size paper model: the quickest encode)."""
    path = tmp_path_factory.mktemp("view") / "small.bst"
    path.write_bytes(bstcodec.encode(_read(SMALL_SAMPLE), **QUICK_ENCODE))
    return path


def _read(path: Path) -> Motion:
    return view.load(str(path))


def _chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
    profile.mkdir()
    command = [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=BROWSER_TIMEOUT_S, check=False)


def _dom(tmp_path: Path, page: Path, fragment: str = "") -> tuple[dict[str, str], str, str]:
    """(body data-* attributes, the #errors text, console lines) of ``page`` after it ran."""
    result = _chromium(tmp_path, "--enable-logging=stderr", "--v=0", "--dump-dom", page.as_uri() + fragment)
    assert result.returncode == 0, result.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", result.stdout)
    assert body, result.stdout[:2000]
    attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))
    errors = re.search(r'<pre id="errors"[^>]*>(.*?)</pre>', result.stdout, re.S)
    console = [line for line in result.stderr.splitlines() if "CONSOLE" in line]
    return attrs, (errors.group(1) if errors else "missing #errors element"), console


def _screenshot(tmp_path: Path, page: Path, fragment: str = "") -> np.ndarray:
    shot = tmp_path / "shot.png"
    result = _chromium(
        tmp_path, f"--window-size={WINDOW[0]},{WINDOW[1]}", f"--screenshot={shot}", page.as_uri() + fragment
    )
    assert result.returncode == 0 and shot.is_file(), result.stderr[-2000:]
    return read_png(shot)


def read_png(path: Path) -> np.ndarray:
    """(H, W, C) uint8 pixels of an 8-bit, non-interlaced grey/RGB/RGBA PNG (no imaging library needed)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, chunk = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", chunk)
        elif kind == b"IDAT":
            idat += chunk
    width, height, depth, colour, _, _, interlace = header
    channels = {0: 1, 2: 3, 4: 2, 6: 4}[colour]
    if depth != 8 or interlace:
        pytest.skip(f"screenshot PNG layout not handled by the test decoder (depth {depth}, interlace {interlace})")
    raw = zlib.decompress(idat)
    stride = width * channels
    out = np.zeros((height, stride), dtype=np.uint8)
    previous = bytearray(stride)
    for y in range(height):
        kind = raw[y * (stride + 1)]
        row = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        _unfilter(kind, row, previous, channels)
        out[y] = np.frombuffer(bytes(row), dtype=np.uint8)
        previous = row
    return out.reshape(height, width, channels)


def _unfilter(kind: int, row: bytearray, up: bytearray, bpp: int) -> None:
    """Undo one PNG row filter in place (types 0-4)."""
    for i in range(len(row)):
        left = row[i - bpp] if i >= bpp else 0
        above = up[i]
        if kind == 1:
            row[i] = (row[i] + left) & 0xFF
        elif kind == 2:
            row[i] = (row[i] + above) & 0xFF
        elif kind == 3:
            row[i] = (row[i] + ((left + above) >> 1)) & 0xFF
        elif kind == 4:
            corner = up[i - bpp] if i >= bpp else 0
            p = left + above - corner
            pa, pb, pc = abs(p - left), abs(p - above), abs(p - corner)
            predictor = left if pa <= pb and pa <= pc else (above if pb <= pc else corner)
            row[i] = (row[i] + predictor) & 0xFF


def _assert_not_blank(pixels: np.ndarray) -> None:
    rgb = pixels[..., :3].reshape(-1, 3)
    assert rgb.std() > MIN_PIXEL_STD, "the screenshot is uniform"
    assert len(np.unique(rgb, axis=0)) >= MIN_COLOURS, "the screenshot has almost no colours"


def _embedded(page: str) -> dict:
    block = re.search(r'<script type="application/json" id="bst-data">(.*?)</script>', page, re.S)
    return json.loads(block.group(1))


def _noisy(motion: Motion, sigma_mm: float, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    return Motion(
        points=motion.points + rng.normal(0, sigma_mm, motion.points.shape),
        labels=motion.labels,
        rate=motion.rate,
        first_frame=motion.first_frame,
    )


# --------------------------------------------------------------------------- the page in the browser


@needs_chromium
def test_compare_page_loads_reports_counts_and_draws(small_bst, tmp_path):
    page = tmp_path / "small.html"
    assert cli.main(["view", str(small_bst), "--compare", str(SMALL_SAMPLE), "-o", str(page)]) == EXIT_OK
    attrs, errors, console = _dom(tmp_path, page)
    assert attrs["ready"] == "1"
    assert (attrs["frames"], attrs["markers"], attrs["compare"], attrs["step"]) == ("29", "54", "1", "1")
    assert errors == "" and console == []
    _assert_not_blank(_screenshot(tmp_path, page, "#f=10&gain=10&m=Marker_5"))


@needs_chromium
def test_decimated_page_with_hostile_labels(tmp_path):
    motion = _read(DEMO_SAMPLE)
    motion.labels = ["</script><b>x</b>", "a&b", '"quoted"', *motion.labels[3:]]
    step = view.decimation_step(motion.n_frames, motion.n_markers, SMALL_LIMIT)
    page = tmp_path / "walk.html"
    page.write_text(view.build_html(motion, title="<walk> & co", limit=SMALL_LIMIT), encoding="utf-8")
    attrs, errors, console = _dom(tmp_path, page, "#play&up=y")
    assert errors == "" and console == []
    assert int(attrs["step"]) == step > 1
    assert int(attrs["frames"]) == math.ceil(motion.n_frames / step)
    assert (attrs["markers"], attrs["source-frames"], attrs["compare"]) == ("12", str(motion.n_frames), "0")


@needs_chromium
def test_shared_recording_with_gaps_in_the_browser(shared_mocap, tmp_path):
    original = _read(shared_mocap / "kinematics_basket_sprint.c3d")
    page = tmp_path / "sprint.html"
    page.write_text(view.build_html(original, view.compare(_noisy(original, 1.0), original)), encoding="utf-8")
    attrs, errors, console = _dom(tmp_path, page)
    assert errors == "" and console == []
    assert (attrs["frames"], attrs["markers"]) == (str(original.n_frames), str(original.n_markers))


# --------------------------------------------------------------------------- the page without a browser


def test_page_is_self_contained_and_small(small_bst):
    template = view._template()
    assert len(template.encode()) < MAX_TEMPLATE_BYTES
    page = view.build_html(_read(small_bst), view.compare(_read(small_bst), _read(SMALL_SAMPLE)))
    assert not re.search(r"https?://|\bsrc=|<link|@import|url\(", page), "the page must not load anything"
    assert "default-src 'none'" in page
    for slot in (view.DATA_SLOT, view.TITLE_SLOT, view.GENERATOR_SLOT):
        assert slot not in page


def test_embedded_arrays_round_trip():
    rng = np.random.default_rng(1)
    points = rng.uniform(-1500, 2500, (50, 7, 3))
    points[3, 2] = np.nan
    points[4, 5] = 0.0  # a system's "missing" zeros
    motion = Motion(points=points, labels=[f"m{i}" for i in range(7)], rate=100.0)
    original = _noisy(motion, 2.0)
    data = view.payload(motion, view.compare(motion, original))
    low, step = np.array(data["origin"]), data["scale"]
    codes = np.frombuffer(base64.b64decode(data["pos"]), "<i2").reshape(50, 7, 3)
    assert (codes[3, 2] == view.INT16_MISSING).all() and (codes[4, 5] == view.INT16_MISSING).all()
    back = low + (codes.astype(float) + view.INT16_HALF) * step
    ok = bstcodec.valid_mask(points)
    assert np.abs(back[ok] - points[ok]).max() <= step / 2 + 1e-9
    err = np.frombuffer(base64.b64decode(data["err"]), "<u2").reshape(50, 7)
    exact = np.linalg.norm(points - original.points, axis=2)
    assert err[3, 2] == view.ERR_MISSING
    assert np.abs(err[ok] * data["err_scale"] - exact[ok]).max() <= data["err_scale"]


def test_decimation_rule_and_window_curves():
    assert view.decimation_step(1000, 10, 10_000) == 1
    assert view.decimation_step(1000, 10, 2000) == 5
    assert view.decimation_step(3, 10, 1) == 3  # never more than every frame
    error = np.full((10, 2), 1.0)
    error[7, 1] = 100.0  # a peak on a frame that decimation drops
    error[4:6] = np.nan
    rms, peak = view._window(error, 3, "rms"), view._window(error, 3, "max")
    assert peak.tolist() == [1.0, 1.0, 100.0, 1.0]
    assert rms[2] == pytest.approx(math.sqrt((5 * 1 + 100**2) / 6))
    assert rms[1] == pytest.approx(1.0)  # the two missing frames are left out


def test_decimated_payload_plays_in_real_time():
    motion = _read(DEMO_SAMPLE)
    data = view.payload(motion, limit=SMALL_LIMIT)
    assert data["step"] == math.ceil(motion.n_frames * motion.n_markers / SMALL_LIMIT)
    assert data["frames"] * motion.n_markers <= SMALL_LIMIT + motion.n_markers
    assert data["rate"] == motion.rate and data["source_frames"] == motion.n_frames  # the page plays rate / step


def test_sticks_join_rigid_pairs_only():
    rng = np.random.default_rng(2)
    frames = 200
    centre = np.cumsum(rng.normal(0, 20, (frames, 3)), axis=0)
    angle = np.linspace(0, 6, frames)
    rotation = np.stack([np.cos(angle), np.sin(angle), np.zeros(frames)], axis=1) * 300
    body = [centre, centre + rotation, centre + rotation / 2 + [0, 0, 100]]  # a rigid triangle
    free = [centre + rng.normal(0, 200, (frames, 3))]  # a marker that moves on its own
    points = np.stack(body + free, axis=1)
    points[::7, 1] = np.nan
    assert view.rigid_sticks(points) == [(0, 1), (0, 2), (1, 2)]
    assert view.rigid_sticks(points, ["a", "*2", "c", "d"]) == [(0, 2)]  # an unlabelled marker gets no stick


def test_up_axis_guess():
    rng = np.random.default_rng(3)
    standing = rng.uniform([0, 0, 0], [400, 300, 1700], (30, 20, 3))
    assert view.guess_up_axis(standing) == 2
    assert view.guess_up_axis(standing[..., [0, 2, 1]]) == 1


def test_compare_aligns_a_frame_range_and_refuses_other_recordings():
    original = _read(SMALL_SAMPLE)
    part = Motion(
        points=original.points[5:15], labels=original.labels, rate=original.rate, first_frame=original.first_frame + 5
    )
    comparison = view.compare(part, original)
    assert comparison.original.n_frames == 10 and np.nanmax(comparison.error) == 0
    with pytest.raises(InputError, match="do not match"):
        view.compare(_read(DEMO_SAMPLE), original)
    late = Motion(points=part.points, labels=part.labels, rate=part.rate, first_frame=original.first_frame + 25)
    with pytest.raises(InputError, match="do not match"):
        view.compare(late, original)


def test_cli_refuses_to_overwrite_and_names_the_output(small_bst, tmp_path, capsys):
    source = tmp_path / "rec.bst"
    source.write_bytes(small_bst.read_bytes())
    assert cli.main(["view", str(source)]) == EXIT_OK
    page = tmp_path / "rec.html"
    assert page.is_file()
    assert cli.main(["view", str(source)]) == EXIT_IO
    assert "already exists" in capsys.readouterr().err
    assert cli.main(["view", str(source), "-f", "-v", "--up", "y"]) == EXIT_OK
    assert _embedded(page.read_text(encoding="utf-8"))["up"] == 1
    assert cli.main(["view", str(tmp_path / "absent.bst")]) == InputError.exit_code


SHARED = shared_recordings() or [
    pytest.param(None, marks=pytest.mark.skip(reason="../shared/data/mocap is not available on this machine"))
]


@pytest.mark.parametrize("path", SHARED, ids=lambda p: p.name if p else "no-shared-data")
def test_every_shared_recording_builds_a_page(path):
    original = _read(path)
    page = view.build_html(original, view.compare(_noisy(original, 0.5), original), title=path.name)
    data = _embedded(page)
    assert (data["frames"], data["markers"]) == (original.n_frames, original.n_markers)
    assert data["rmse"] == pytest.approx(0.5 * math.sqrt(3), rel=0.1)
