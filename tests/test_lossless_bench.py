"""``tools/lossless_bench.py`` on the bundled sample and a tiny synthetic integer C3D with analogs:
the table's structure, and numbers that agree with each other and with the files."""

from __future__ import annotations

import importlib.util
import lzma
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import zstandard

from bstcodec.extras import METADATA, TYPE_CHAR, TYPE_FLOAT, TYPE_INT
from bstcodec.io import c3draw, c3dwriter
from bstcodec.io.samples import SMALL_SAMPLE

TOOL = Path(__file__).resolve().parents[1] / "tools" / "lossless_bench.py"
FRAMES, MARKERS, CHANNELS, SUBSAMPLES = 40, 3, 2, 2

pytest.importorskip("pcodec")


def load_tool():
    spec = importlib.util.spec_from_file_location("lossless_bench", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules["lossless_bench"] = module
    spec.loader.exec_module(module)
    return module


def _param(kind: int, value) -> dict:
    return {"type": kind, "description": "", "is_locked": False, "value": value}


def _group(**members) -> dict:
    return {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}, **members}


def synthetic_c3d(path: Path) -> Path:
    """An integer C3D: 3 markers on a lattice of 0.5 mm, one missing sample, 2 analog channels at 2x the rate."""
    rng = np.random.default_rng(5)
    scale = 0.5
    steps = np.cumsum(rng.integers(-3, 4, size=(FRAMES, MARKERS, 3)), axis=0) + 200
    points = steps * scale
    points[7, 1] = np.nan
    analogs = np.cumsum(rng.integers(-2, 3, size=(CHANNELS, FRAMES * SUBSAMPLES)), axis=1).astype(float)
    parameters = {
        "POINT": _group(
            SCALE=_param(TYPE_FLOAT, np.array([scale])),
            RATE=_param(TYPE_FLOAT, np.array([100.0])),
            UNITS=_param(TYPE_CHAR, ["mm"]),
        ),
        "ANALOG": _group(
            SCALE=_param(TYPE_FLOAT, np.array([1.0] * CHANNELS)),
            OFFSET=_param(TYPE_INT, np.array([0] * CHANNELS)),
            GEN_SCALE=_param(TYPE_FLOAT, np.array([1.0])),
            RATE=_param(TYPE_FLOAT, np.array([100.0 * SUBSAMPLES])),
        ),
    }
    c3dwriter.write(path, parameters=parameters, points=points, analogs=analogs, rate=100.0)
    return path


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_analog_series_are_channels_over_time():
    tool = load_tool()
    words = np.arange(2 * 6).reshape(2, 6)  # 2 frames, 3 samples x 2 channels, sample-major
    a, b = tool.analog_series(words, 2)
    assert a.tolist() == [0, 2, 4, 6, 8, 10] and b.tolist() == [1, 3, 5, 7, 9, 11]
    assert len(tool.analog_series(words, 4)) == 6  # not a multiple: one series per column


def test_peer_codes_one_series_per_marker_axis_and_channel(tmp_path):
    tool = load_tool()
    data = synthetic_c3d(tmp_path / "synthetic.c3d").read_bytes()
    raw = c3draw.parse(data)
    assert raw.integer and raw.n_frames == FRAMES and raw.analog_words == CHANNELS * SUBSAMPLES
    peer = tool.peer_of(data, CHANNELS)
    assert (peer.points.series, peer.analogs.series) == (3 * MARKERS, CHANNELS)
    assert peer.xz_whole == len(lzma.compress(data, format=lzma.FORMAT_XZ, preset=9 | lzma.PRESET_EXTREME))
    # Each series costs at most its xz -9e: the stream is no larger than the sum of those.
    values = tool.values_as_stored(raw)
    xz_points = sum(tool.xz9e(values[:, j].copy().tobytes()) for j in range(4 * MARKERS) if j % 4 != 3)
    assert 0 < peer.points.nbytes <= xz_points
    assert peer.total == min(peer.points.nbytes + peer.analogs.nbytes + peer.rest, peer.xz_whole)


def test_table_is_consistent(tmp_path, capsys):
    tool = load_tool()
    synthetic = synthetic_c3d(tmp_path / "synthetic.c3d")
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    out = tmp_path / "lossless.md"
    assert tool.main([str(SMALL_SAMPLE), str(synthetic), str(bad), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    text = out.read_text()
    assert printed == text
    lines = text.splitlines()
    assert lines[2].startswith("`python tools/lossless_bench.py ")

    table = [line for line in lines if line.startswith("|")]
    header = _cells(table[0])
    assert header == tool.HEADER
    rows = [dict(zip(header, _cells(line), strict=True)) for line in table[2:]]
    assert [r["recording"] for r in rows] == ["optotrak", "synthetic"]
    sources = {"optotrak": SMALL_SAMPLE.read_bytes(), "synthetic": synthetic.read_bytes()}
    ratios = []
    for r in rows:
        source = sources[r["recording"]]
        n = {k: int(v.split()[0]) for k, v in r.items() if v.split()[0].isdigit() and k != "F x P, analog ch."}
        assert n["C3D bytes"] == len(source)
        assert n["zstd -19 whole"] == len(zstandard.ZstdCompressor(level=19).compress(source))
        per_stream = n["points: peer"] + n["analogs: peer"] + n["rest: peer"]
        assert n["peer (per stream)"] == min(per_stream, n["xz -9e whole"])
        assert n["points: bst"] + n["ANLG"] + n["rest: bst"] == n["bstcodec --lossless"]
        assert 0 < n["of which CLAY or FILE"] <= n["rest: bst"]
        ratio = n["peer (per stream)"] / n["bstcodec --lossless"]
        assert float(r["peer / bstcodec"]) == pytest.approx(ratio, abs=5e-4)
        assert r["byte-identical"] == "yes"
        ratios.append(ratio)
    assert rows[0]["analogs: peer"] == "0" and rows[0]["ANLG"] == "0"  # optotrak has no analogs
    synthetic = rows[1]
    assert int(synthetic["analogs: peer"]) > 0
    if synthetic["of which CLAY or FILE"].endswith("(stored)"):  # a stored file: the whole source in FILE
        assert synthetic["ANLG"] == synthetic["points: bst"] == "0"
    else:
        assert int(synthetic["ANLG"]) > 0

    (summary,) = [line for line in lines if line.startswith("Geometric mean")]
    geomean = math.exp(sum(map(math.log, ratios)) / len(ratios))
    assert f"over 2 files: {geomean:.3f};" in summary
    no_larger = sum(int(r["bstcodec --lossless"]) <= int(r["peer (per stream)"].split()[0]) for r in rows)
    assert f"no larger than the peer on {no_larger} of 2" in summary
    assert "byte-identical: 2 of 2" in summary
    assert any(line.startswith("- skipped bad: the reader refuses it") for line in lines)
