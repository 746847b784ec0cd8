"""Write the test vectors of ``spec/vectors``: small .bst files and their decoded values.

    python tools/make_vectors.py          # (re)write spec/vectors/*
    python tools/make_vectors.py --check  # exit 1 if the encoder no longer reproduces them

Each valid vector ``name.bst`` has ``name.json`` with what a decoder must
produce (points in mm, ``null`` for missing samples; when the file holds them,
``parameters`` (:func:`parameters_json`), ``analogs`` (channels x samples),
``residuals`` and ``camera_masks`` (frames x markers); ``points_exact`` when the
points are the lossless reconstruction and must match bit for bit).
``manifest.json`` lists every vector, what it exercises, and for the invalid
ones the refusal expected. The recordings are synthetic and seeded, so the
files are reproducible: bit for bit on a machine whose float64 arithmetic is the
writer's. OpenBLAS picks its kernels by CPU, and they round differently (on one
machine, ``OPENBLAS_CORETYPE=Sandybridge`` alone changes the bytes): on another CPU
the analysis differs in its last bits, the steps found and the stored errors may
move, and ``--check`` reports nearly every file (it did on an AVX2-only AMD EPYC,
2026-12-23). The decoded values the JSON files hold are what a decoder must
reproduce either way (tests/test_spec_vectors.py).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bstcodec  # noqa: E402
from bstcodec.coding import channels, entropy  # noqa: E402
from bstcodec.extras import (  # noqa: E402
    MAX_HEADER_EVENTS,
    METADATA,
    TYPE_BYTE,
    TYPE_CHAR,
    TYPE_FLOAT,
    TYPE_INT,
    Extras,
    HeaderEvents,
)
from bstcodec.format import bitstream, container, stored  # noqa: E402
from bstcodec.format.binary import ByteReader, ByteWriter, compress  # noqa: E402
from bstcodec.model import copies, exact  # noqa: E402

OUT = ROOT / "spec" / "vectors"
SEED = 20261213
#: First generator cases tried for the EXAC vectors: each uses the first case from there
#: (at most TIE_SEARCH of them) whose EXAC lists ties or corrections (:func:`_tie_motion`), so that
#: an encoder change moves the vector to another recording instead of leaving it without a tie.
TIE_SEARCH = 200
LATTICE_TIE_CASE = 118
FLOAT32_LATTICE_TIE_CASE = 1100
#: Frames of the pcodec vector: its channels need at least channels.PCODEC_MIN_SAMPLES samples.
PCODEC_FRAMES = 40
FLOAT32_TIE_CASE = 222
MAX_ERROR_TIE_CASE = 643
MAX_ERROR_METRES_TIE_CASE = 700
#: Generator case and noise (mm) of the mask-adaptive runs vector.
RUNS_CASE = 800
RUNS_NOISE_MM = 0.5
LOSSLESS_RUNS_TIE_CASE = 923
#: Generator case of the grouped-basis vector.
GROUPS_CASE = 850
#: Generator cases of the copy and shared-basis vectors; the copy's lag (frames) and offset (mm).
COPIES_CASE = 870
COPY_LAG = -10
COPY_OFFSET_MM = (250.0, -125.5, 0.0)
SHARED_CASE = 880
#: Seed of the vector whose segments have lengths of their own (adaptive segmentation).
ADAPTIVE_CASE = 890
#: Generator case of the split-labels vector (7.0).
SPLIT_LABELS_CASE = 900
#: Its labels: one subject's joints, left then right (split front codes are the shortest coding).
JOINTS = ("Shoulder", "Elbow", "Wrist", "Hand", "Hip", "Knee")
#: Invalid vectors of the first release (their manifest entries come first).
FIRST_INVALID = 6
#: Analog samples per frame of the analog vectors.
ANALOG_PER_FRAME = 3
#: POINT:SCALE of the lossless lattice vector: a float32, as a C3D stores it.
LATTICE_SCALE = float(np.float32(1 / 12))
#: Error bound (in the channel's units) of the lossy analog vector.
ANALOG_ERROR = 0.01


def _walk(frames: int, markers: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth synthetic trajectories (mm): a body translating and swinging."""
    t = np.arange(frames)[:, None] / 50.0
    base = rng.normal(0, 300, size=(markers, 3))
    swing = rng.normal(0, 40, size=(markers, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(markers, 3))
    pts = base[None] + swing[None] * np.sin(2 * np.pi * 1.1 * t[..., None] + phase[None])
    pts[..., 0] += 900 * t
    return pts


def cases() -> list[dict]:
    """Every valid vector: name, about, motion, encoder options (and ``exact`` for lossless ones)."""
    return _point_cases() + _extras_cases() + _exact_cases() + _v2_cases() + _v3_cases()


def _v2_cases() -> list[dict]:
    """Format 2.0: mask-adaptive runs (gaps cut runs, so do segment ends) and a basis per subject."""
    rng = _rng(RUNS_CASE)
    pts = _walk(40, 3, rng)
    pts[5:9, 0] = np.nan
    pts[20:23, 0] = np.nan
    pts[0:3, 1] = np.nan
    pts[30:, 1] = np.nan
    pts[14:18, 2] = np.nan
    pts += rng.normal(0, RUNS_NOISE_MM, pts.shape)
    about = "identity basis with mask-adaptive runs: 3 segments (16, 16, 8), runs of 1 to 16 frames"
    motion = bstcodec.Motion(pts, ["p", "q", "r"], 100.0)
    lossless = dict(
        name="lossless-runs",
        about="EXAC kind 0 over mask-adaptive runs: a gappy noisy lattice, exact, ties listed",
        motion=_tie_motion(_gappy_lattice_motion, LOSSLESS_RUNS_TIE_CASE, dict(lossless=True)),
        options=dict(lossless=True),
        exact=True,
        ties=True,
    )
    rng = _rng(GROUPS_CASE)
    two = np.concatenate([subject_motion(rng, 48, 4), subject_motion(rng, 48, 3)], axis=1)
    labels = [f"ann:{n}" for n in "abcd"] + [f"bob:{n}" for n in "abc"]
    groups = dict(
        name="pca-groups",
        about="SHAP kind 2: subjects ann (4 markers) and bob (3), one Householder basis each, 3 segments",
        motion=bstcodec.Motion(two, labels, 100.0),
        options=dict(rmse=0.5, segment=16),
    )
    runs = dict(name="identity-runs", about=about, motion=motion, options=dict(rmse=0.3, segment=16))
    return [runs, lossless, groups]


def _v3_cases() -> list[dict]:
    """Format 3.0: a marker that copies another one 10 frames later, and two subjects sharing a basis;
    then (any version) segments of several lengths."""
    rng = _rng(COPIES_CASE)
    pts = _walk(80, 3, rng) + rng.normal(0, 0.2, (80, 3, 3))
    pts[10:, 2] = pts[:70, 0] + np.array(COPY_OFFSET_MM)
    pts[:10, 2] = np.nan
    pts[30:36, 1] = np.nan
    copied = dict(
        name="copies",
        about="COPY: marker r repeats marker p 10 frames later (+ 250, -125.5, 0 mm) over frames 10..79",
        motion=bstcodec.Motion(pts, ["p", "q", "r"], 100.0),
        options=dict(rmse=0.5),
        chunk="COPY",
    )
    rng = _rng(SHARED_CASE)
    labels = [f"{who}:{n}" for who in ("ann", "bob") for n in "abcd"]
    shared = dict(
        name="shared-basis",
        about="SHAP kind 3: subjects ann and bob wear one marker set (a, b, c, d); bob uses ann's basis",
        motion=bstcodec.Motion(twin_subjects(rng, 64, 4), labels, 100.0),
        options=dict(rmse=0.3, segment=16),
        shape_kind=bstcodec.format.values.SHAPE_SHARED,
    )
    rng = _rng(ADAPTIVE_CASE)
    t = np.arange(256)[:, None, None]
    pts = _walk(1, 3, rng) + rng.normal(0, 0.05, (256, 3, 3))
    pts = pts + np.where((t >= 128) & (t < 160), 60 * np.sin(2 * np.pi * t / rng.uniform(6, 9, (1, 3, 3))), 0.0)
    adaptive = dict(
        name="adaptive-segments",
        about="segments of several lengths (§6): markers at rest but for a fast movement in frames 128-159",
        motion=bstcodec.Motion(pts, ["p", "q", "r"], 100.0),
        options=dict(rmse=0.5),
        distinct_lengths=3,
    )
    rng = _rng(SPLIT_LABELS_CASE)
    joints = [f"ann:{side}{joint}" for side in ("Left", "Right") for joint in JOINTS]
    split = dict(
        name="split-labels",
        about="labels as split front codes (§5, coding 2, 7.0): ann:LeftShoulder ... ann:RightKnee",
        motion=bstcodec.Motion(_walk(8, len(joints), rng), joints, 100.0),
        options=dict(rmse=1.0),
    )
    return [copied, shared, adaptive, split]


def twin_subjects(rng: np.random.Generator, frames: int, markers: int) -> np.ndarray:
    """Two subjects with one marker set: the same limb directions, each its own walk and place."""
    directions = rng.normal(0, 1, (1, markers, 3))
    place = rng.normal(0, 300, (1, markers, 3))
    out = []
    for shift in (0.0, 1500.0):
        body = np.cumsum(rng.normal(0, 4, (frames, 1, 3)), axis=0)
        limb = np.cumsum(rng.normal(0, 3, (frames, 1, 1)), axis=0) * directions
        out.append(body + limb + place + shift + rng.normal(0, 0.2, (frames, markers, 3)))
    return np.concatenate(out, axis=1)


def subject_motion(rng: np.random.Generator, frames: int, markers: int) -> np.ndarray:
    """One subject: a body drifting as a random walk and a limb swinging along one direction per marker."""
    body = np.cumsum(rng.normal(0, 4, (frames, 1, 3)), axis=0)
    limb = np.cumsum(rng.normal(0, 3, (frames, 1, 1)), axis=0) * rng.normal(0, 1, (1, markers, 3))
    return body + limb + rng.normal(0, 300, (1, markers, 3)) + rng.normal(0, 0.2, (frames, markers, 3))


def _gappy_lattice_motion(rng: np.random.Generator) -> bstcodec.Motion:
    """Noisy integers times POINT:SCALE with a gap in every marker (the identity basis with runs wins)."""
    pts = _walk(24, 3, rng) + rng.normal(0, RUNS_NOISE_MM, (24, 3, 3))
    pts = np.round(pts / LATTICE_SCALE) * LATTICE_SCALE
    pts[3:6, 0] = np.nan
    pts[10:12, 1] = np.nan
    pts[18:, 2] = np.nan
    params = {"POINT": _group(SCALE=_param(TYPE_FLOAT, np.array([LATTICE_SCALE]), "the lattice quantum"))}
    return bstcodec.Motion(pts, ["p", "q", "r"], 100.0, extras=Extras(parameters=params))


def _point_cases() -> list[dict]:
    """The recordings of the first vectors: points only (their bytes must not change)."""
    rng = np.random.default_rng(SEED)
    out = []

    pts = _walk(12, 3, rng)
    pts[3:6, 1] = np.nan
    pts[0, 2] = np.nan
    out.append(
        dict(
            name="identity-gaps",
            about="identity shape basis (short recording), gaps at the start and middle",
            motion=bstcodec.Motion(pts, ["a", "b", "c"], 100.0),
            options=dict(rmse=0.5),
        )
    )

    pts = _walk(100, 4, rng)
    pts[40:47, 2] = np.nan
    out.append(
        dict(
            name="pca-segments",
            about="stored Householder basis, 4 DCT segments (last one shorter), gains",
            motion=bstcodec.Motion(pts, ["LASI", "RASI", "LKNE", "RKNE"], 50.0, first_frame=7),
            options=dict(rmse=1.0, segment=32),
        )
    )

    pts = _walk(60, 5, rng)
    out.append(
        dict(
            name="paper-model",
            about="the paper's model: one global DCT, rectangular Ks x Kt block",
            motion=bstcodec.Motion(pts, ["m1", "m2", "m3", "m4", "m5"], 120.0),
            options=dict(rmse=2.0, model="paper"),
        )
    )

    pts = _walk(20, 3, rng) / 1000.0 * 1000.0
    pts[:, 1] = np.nan
    out.append(
        dict(
            name="unmodelled-marker",
            about="a marker never valid (not modelled), duplicate and empty labels, metres, first frame 5, 69.5 Hz",
            motion=bstcodec.Motion(pts, ["dup", "", "dup"], 69.5, first_frame=5, units="m"),
            options=dict(rmse=1.0),
        )
    )

    pts = _walk(1, 2, rng)
    out.append(
        dict(
            name="single-frame",
            about="one frame (no motion: everything in the mean)",
            motion=bstcodec.Motion(pts, ["x", "y"], 100.0),
            options=dict(rmse=0.5),
        )
    )

    pts = np.full((6, 2, 3), np.nan)
    out.append(
        dict(
            name="all-missing",
            about="no valid sample at all (Pm = 0)",
            motion=bstcodec.Motion(pts, ["gone", "lost"], 100.0),
            options=dict(rmse=1.0),
        )
    )
    return out


# --------------------------------------------------------------------------- C3D-like extras


def _param(kind: int, value, description: str = "", locked: bool = False) -> dict:
    """One ezc3d-style parameter."""
    return {"type": kind, "description": description, "is_locked": locked, "value": value}


def _group(description: str = "", locked: bool = False, **params: dict) -> dict:
    """One ezc3d-style group: its metadata, then its parameters in order."""
    return {METADATA: {"DESCRIPTION": description, "IS_LOCKED": locked}, **params}


def _rng(case: int) -> np.random.Generator:
    """An independent generator per vector, so vectors can be added without changing the others."""
    return np.random.default_rng([SEED, case])


def _all_parameter_types(labels: list[str]) -> dict:
    """Parameters of the four C3D types, 0- to 3-dimensional, empty ones, locked and not, described."""
    f32 = np.float32
    return {
        "POINT": _group(
            "3-D point parameters",
            USED=_param(TYPE_INT, np.array([len(labels)]), "number of markers", locked=True),
            SCALE=_param(TYPE_FLOAT, np.array([float(f32(-0.1))])),
            RATE=_param(TYPE_FLOAT, np.array([100.0]), "frames per second"),
            LABELS=_param(TYPE_CHAR, labels, "marker labels"),
            DESCRIPTIONS=_param(TYPE_CHAR, ["", "épaule gauche — 左肩"]),
            UNITS=_param(TYPE_CHAR, ["mm"]),
        ),
        "CUSTOM": _group(
            "every kind of value (ñ, ü, ☃)",
            True,
            FLAGS=_param(TYPE_BYTE, np.array([0, 1, 127, 200]), "bytes"),
            COUNTS=_param(TYPE_INT, np.array([-32768, 0, 7, 32767]), locked=True),
            GRID=_param(TYPE_INT, np.arange(6).reshape(2, 3) - 2, "2-D, first dimension fastest"),
            CUBE=_param(TYPE_INT, np.arange(8).reshape(2, 2, 2) * 11 - 40, "3-D"),
            CAL=_param(TYPE_FLOAT, np.array([[1.5, -0.25], [float(f32(0.1)), 1e-7], [3e8, -0.0]]), "3 x 2"),
            ZERO_DIM=_param(TYPE_INT, np.array(5), "no dimension: one value"),
            EMPTY=_param(TYPE_FLOAT, np.zeros(0), "an empty array"),
            EMPTY_2D=_param(TYPE_INT, np.zeros((2, 0), dtype=np.int64)),
            WORDS=_param(TYPE_CHAR, ["", "ascii", "ñandú", "  padded  ", "日本語"], "strings, one empty"),
            NO_WORDS=_param(TYPE_CHAR, [], "no string at all", locked=True),
        ),
        "EMPTY_GROUP": _group(),
    }


def _analog_parameters(n_channels: int, scales: list[float], offsets: list[int], gen: float) -> dict:
    """The ANALOG group a C3D reader applies (``(raw - OFFSET) * SCALE * GEN_SCALE``)."""
    return {
        "ANALOG": _group(
            "analog channels",
            USED=_param(TYPE_INT, np.array([n_channels])),
            LABELS=_param(TYPE_CHAR, [f"CH{i + 1}" for i in range(n_channels)]),
            SCALE=_param(TYPE_FLOAT, np.array(scales)),
            OFFSET=_param(TYPE_INT, np.array(offsets)),
            GEN_SCALE=_param(TYPE_FLOAT, np.array([gen])),
            UNITS=_param(TYPE_CHAR, ["V"] * n_channels),
        )
    }


def _analog_channels(n: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Channels for every mode and coding: (channels x n values, ANALOG parameters).

    0, 1: lattice (C3D integers times SCALE with an OFFSET and GEN_SCALE), smooth
    and stepped; 2: float32, smooth; 3: float32 noise of large magnitude (zstd
    beats the tokens); 4: float64 that is neither (raw); 5: float32 with four
    distinct values (dictionary).
    """
    scales, offsets, gen = [0.003, 0.5, 1.0, 1.0, 1.0, 1.0], [2048, 0, 0, 0, 0, 0], 0.7
    t = np.arange(n)
    smooth_ints = 2048 + np.round(900 * np.sin(t / 5.0)).astype(np.int64)
    step_ints = np.repeat(rng.integers(-50, 50, size=n // 6 + 1), 6)[:n]
    rows = [
        ((smooth_ints - offsets[0]) * scales[0]) * gen,
        ((step_ints - offsets[1]) * scales[1]) * gen,
        np.float32(2.5 * np.cos(t / 7.0)).astype(np.float64),
        np.float32(rng.normal(0, 1000, n)).astype(np.float64),
        rng.normal(0, 1, n),
        np.float32(rng.choice([0.0, 2.5, -1.25, 7.75], n)).astype(np.float64),
    ]
    return np.vstack(rows), _analog_parameters(len(rows), scales, offsets, gen)


def _adc_volts(frames: int, rng: np.random.Generator) -> np.ndarray:
    """Three float32 channels of 16-bit ADC counts scaled to volts with a non-integer offset (as
    qualisys.c3d's analogs): a lattice no other coding of §12 sees, which pcodec's float modes find
    (the first); the third is held (§12): resampled by sample and hold, pairs from sample 1 on
    (h = 2, phase 1, as six channels of vicon_analogs.c3d)."""
    t = np.arange(frames * ANALOG_PER_FRAME)
    pairs = np.repeat(np.round(1500 * np.sin(t / 5.0) + rng.normal(0, 40, t.size)), 2)[1 : t.size + 1]
    counts = np.vstack([rng.integers(-30000, 30000, t.size), np.round(2000 * np.sin(t / 9.0)), pairs])
    return np.float32((counts + 0.47) * (10 / 2**16)).astype(np.float64)


def point_meta(pts: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """float32 residuals (-1 where missing) and 7-camera masks (0 where missing)."""
    missing = np.isnan(pts).any(axis=2)
    residuals = np.float32(rng.uniform(0.1, 3.0, missing.shape)).astype(np.float64)
    residuals[missing] = -1.0
    masks = rng.integers(1, 128, missing.shape).astype(np.uint8)
    masks[missing] = 0
    return residuals, masks


def _extras_cases() -> list[dict]:
    """PARM, ANLG (every channel mode and coding, lossless and lossy), PMET and evnt."""
    out = []
    rng = _rng(1)
    pts = _walk(4, 2, rng)
    labels = ["LASI", "é-marker"]
    ex = Extras(parameters=_all_parameter_types(labels))
    out.append(
        dict(
            name="c3d-parameters",
            about="PARM: char (empty, non-ASCII, none), byte, int 0-3-D, float, empty arrays, locks, descriptions",
            motion=bstcodec.Motion(pts, labels, 100.0, extras=ex),
            options=dict(rmse=1.0),
        )
    )

    rng = _rng(2)
    frames = 8
    pts = _walk(frames, 2, rng)
    analogs, params = _analog_channels(frames * ANALOG_PER_FRAME, rng)
    out.append(
        dict(
            name="analog-channels",
            about="ANLG: lattice (offset, gen scale), float32, raw float64, float32 dictionary; tokens and zstd",
            motion=bstcodec.Motion(pts, ["m1", "m2"], 100.0, extras=Extras(parameters=params, analogs=analogs)),
            options=dict(rmse=1.0),
        )
    )

    rng = _rng(4)
    pts = _walk(PCODEC_FRAMES, 2, rng)
    out.append(
        dict(
            name="analogs-pcodec",
            about="ANLG coding 2 and a held channel (5.0): float32 volts of ADC counts, (k + 0.47) * 10 / 2^16",
            motion=bstcodec.Motion(pts, ["m1", "m2"], 100.0, extras=Extras(analogs=_adc_volts(PCODEC_FRAMES, rng))),
            options=dict(rmse=1.0),
        )
    )

    rng = _rng(3)
    pts = _walk(frames, 2, rng)
    t = np.arange(frames * ANALOG_PER_FRAME)
    analogs = np.vstack([10 * np.sin(t / 4.0) + rng.normal(0, 0.2, t.size), rng.normal(3, 1, t.size)])
    out.append(
        dict(
            name="analogs-lossy",
            about="ANLG coded lossy: every sample within 0.01 of the source (a lattice of step 0.02)",
            motion=bstcodec.Motion(pts, ["m1", "m2"], 100.0, extras=Extras(analogs=analogs)),
            options=dict(rmse=1.0, analogs="lossy", analog_error=ANALOG_ERROR),
            source_analogs=analogs,
        )
    )

    rng = _rng(4)
    pts = _walk(6, 3, rng)
    pts[2:4, 1] = np.nan
    pts[5, 2] = np.nan
    residuals, masks = point_meta(pts, rng)
    out.append(
        dict(
            name="point-meta",
            about="PMET: float32 point residuals (-1 for missing samples) and camera masks",
            motion=bstcodec.Motion(pts, ["a", "b", "c"], 100.0, extras=Extras(residuals=residuals, camera_masks=masks)),
            options=dict(rmse=1.0),
        )
    )

    rng = _rng(5)
    pts = _walk(5, 2, rng)
    pts[1, 0] = np.nan
    _, masks = point_meta(pts, rng)
    out.append(
        dict(
            name="camera-masks-only",
            about="PMET with camera masks and no residuals (contents = 2)",
            motion=bstcodec.Motion(pts, ["a", "b"], 100.0, extras=Extras(camera_masks=masks)),
            options=dict(rmse=1.0),
        )
    )

    rng = _rng(8)
    pts = _walk(5, 2, rng)
    out.append(
        dict(
            name="header-events",
            about="evnt (ancillary): a C3D header event block, 3 events, unused slots kept verbatim",
            motion=bstcodec.Motion(pts, ["a", "b"], 100.0, extras=Extras(events=_header_events())),
            options=dict(rmse=1.0),
        )
    )
    return out


def _header_events() -> HeaderEvents:
    """Three events (times in s, display flags 1), unused slots of spaces as some writers leave them."""
    times = np.zeros(MAX_HEADER_EVENTS, dtype=np.float32)
    times[:3] = (0.25, 1.5, 2.125)
    display = np.zeros(MAX_HEADER_EVENTS, dtype=np.uint8)
    display[:3] = 1
    labels = [b"RHS ", b"LTO ", b"\xe9vt1"] + [b"    "] * (MAX_HEADER_EVENTS - 3)
    return HeaderEvents(key=12345, count=3, times=times, display=display, labels=labels)


def events_json(events: HeaderEvents) -> dict:
    """A header event block in the vectors' JSON terms (labels as latin-1 text)."""
    return {
        "key": events.key,
        "count": events.count,
        "times": [float(t) for t in events.times],
        "display": [int(d) for d in events.display],
        "labels": [label.decode("latin-1") for label in events.labels],
    }


# --------------------------------------------------------------------------- EXAC


def _tie_motion(make, first_case: int, options: dict) -> bstcodec.Motion:
    """``make(rng)`` for the first generator case from ``first_case`` whose encoding lists an EXAC tie."""
    for case in range(first_case, first_case + TIE_SEARCH):
        motion = make(_rng(case))
        if _exact_ties(bstcodec.encode(motion, **options)):
            return motion
    raise RuntimeError(f"no generator case in {first_case}..{first_case + TIE_SEARCH - 1} lists an EXAC tie")


def _exact_ties(data: bytes) -> int:
    """Number of positions the EXAC chunk of ``data`` lists (ties, or corrected samples)."""
    payload = next(c.payload for c in container.iter_chunks(data) if c.type == exact.EXACT)
    header = entropy.SymbolReader(ByteReader(payload[9:], 9, exact.EXACT)).read(3, entropy.FIXED_TABLE)
    return int(header[0])


def _lattice_motion(rng: np.random.Generator) -> bstcodec.Motion:
    """Integers times POINT:SCALE (mm), with gaps: an integer C3D."""
    pts = np.round(_walk(10, 3, rng) / LATTICE_SCALE) * LATTICE_SCALE + 0.0  # (no -0: a C3D's integers have none)
    pts[4:6, 0] = np.nan
    params = {"POINT": _group(SCALE=_param(TYPE_FLOAT, np.array([LATTICE_SCALE]), "the lattice quantum"))}
    return bstcodec.Motion(pts, ["p", "q", "r"], 100.0, extras=Extras(parameters=params))


def _float32_lattice_motion(rng: np.random.Generator) -> bstcodec.Motion:
    """float32 of integers times |POINT:SCALE| (mm, SCALE < 0), with a gap: a float C3D made from an integer one."""
    lattice = np.round(_walk(10, 3, rng) / LATTICE_SCALE) * LATTICE_SCALE
    pts = lattice.astype(np.float32).astype(np.float64)
    pts[2:4, 1] = np.nan
    params = {"POINT": _group(SCALE=_param(TYPE_FLOAT, np.array([-LATTICE_SCALE]), "a float C3D's scale"))}
    return bstcodec.Motion(pts, ["p", "q", "r"], 100.0, extras=Extras(parameters=params))


def _float32_motion(rng: np.random.Generator) -> bstcodec.Motion:
    """float32 values in metres (a float C3D in m), with a gap."""
    metres = np.float32(_walk(10, 3, rng) / 1000.0)
    pts = metres.astype(np.float64) * 1000.0
    pts[7, 2] = np.nan
    return bstcodec.Motion(pts, ["p", "q", "r"], 100.0, units="m")


def _outliers(units: str, rng: np.random.Generator) -> bstcodec.Motion:
    """Smooth trajectories with three jumps the lossy layer cannot follow."""
    pts = _walk(16, 3, rng)
    pts[5, 1] += (30.0, -12.0, 4.0)
    pts[11, 2] += (-25.0, 8.0, 19.0)
    pts[12, 0] += (0.0, 0.0, 15.0)
    pts[8, 0] = np.nan
    return bstcodec.Motion(pts, ["a", "b", "c"], 100.0, units=units)


def _lossless_case(name: str, about: str, make, first_case: int) -> dict:
    """A --lossless vector of ``make``'s first generator case from ``first_case`` that lists a tie."""
    options = dict(lossless=True)
    motion = _tie_motion(make, first_case, options)
    return dict(name=name, about=about, motion=motion, options=options, exact=True, ties=True)


def _exact_cases() -> list[dict]:
    """Lossless lattices and float32 (each with a listed tie), and maximum-error corrections."""
    return [
        _lossless_case(
            "lossless-lattice",
            "EXAC kind 0: integers times POINT:SCALE = float32(1/12) in mm, exact, ties listed",
            _lattice_motion,
            LATTICE_TIE_CASE,
        ),
        _lossless_case(
            "lossless-float32-lattice",
            "EXAC kind 3 (5.0): float32 of integers times |POINT:SCALE| = float32(1/12) mm, exact, ties listed",
            _float32_lattice_motion,
            FLOAT32_LATTICE_TIE_CASE,
        ),
        _lossless_case(
            "lossless-float32",
            "EXAC kind 1: float32 values in metres, exact, ties listed",
            _float32_motion,
            FLOAT32_TIE_CASE,
        ),
        dict(
            name="max-error",
            about="EXAC kind 2: --max-error 0.5mm alone, outlier samples corrected",
            motion=_tie_motion(functools.partial(_outliers, "mm"), MAX_ERROR_TIE_CASE, dict(max_error=0.5)),
            options=dict(max_error=0.5),
            ties=True,
        ),
        dict(
            name="max-error-metres",
            about="EXAC kind 2 in a file in metres: --max-error 0.5mm with --rmse 0.3mm (corrections in mm)",
            motion=_tie_motion(
                functools.partial(_outliers, "m"), MAX_ERROR_METRES_TIE_CASE, dict(max_error=0.5, rmse=0.3)
            ),
            options=dict(max_error=0.5, rmse=0.3),
            ties=True,
        ),
    ]


# --------------------------------------------------------------------------- invalid files


def _chunk_list(data: bytes) -> list[tuple[str, bytes]]:
    return [(c.type, c.payload) for c in container.iter_chunks(data)][:-1]


def _ancillary(data: bytes) -> bytes:
    """The same file with an unknown ancillary chunk before BEND: decoders must skip it."""
    return container.assemble(_chunk_list(data) + [("z", b"a chunk a decoder must skip")])


def _unknown_critical(data: bytes) -> bytes:
    return container.assemble(_chunk_list(data) + [("Z", b"a chunk a decoder must not skip")])


def _bad_version(data: bytes) -> bytes:
    chunks = _chunk_list(data)
    head = bytearray(chunks[0][1])
    head[0] = bstcodec.format.values.FORMAT_MAJOR + 1
    return container.assemble([("HEAD", bytes(head))] + chunks[1:])


def _stored_in_5(data: bytes) -> bytes:
    chunks = _chunk_list(data)
    head = head_of_major(bitstream.read_head(next(container.iter_chunks(data))), stored.STORED_MAJOR - 1)
    return legacy_assemble([("HEAD", head)] + chunks[1:])


def _stored_beside_labels(data: bytes) -> bytes:
    return container.assemble(_chunk_list(data) + [("LABL", b"\x00")])


def _bad_crc(data: bytes) -> bytes:
    broken = bytearray(data)
    broken[len(container.SIGNATURE) + 1 + 1 + 2] ^= 0x01  # a bit inside the HEAD payload
    return bytes(broken)


def _replace(data: bytes, chunk_type: str, payload: bytes) -> bytes:
    """``data`` with the payload of its chunk ``chunk_type`` replaced (added before BEND if absent)."""
    chunks = _chunk_list(data)
    if chunk_type not in [t for t, _ in chunks]:
        return container.assemble(chunks + [(chunk_type, payload)])
    return container.assemble([(t, payload if t == chunk_type else p) for t, p in chunks])


def _twice(data: bytes, chunk_type: str) -> bytes:
    """``data`` with its chunk ``chunk_type`` repeated."""
    chunks = _chunk_list(data)
    return container.assemble(chunks + [c for c in chunks if c[0] == chunk_type])


def _block(chans: list[channels.Channel], n_samples: int) -> bytes:
    return channels.write_block(chans, n_samples)


def _lattice_channel(ints) -> channels.Channel:
    return channels.Channel(channels.MODE_LATTICE, ints=np.asarray(ints, dtype=np.int64))


def _n_frames(data: bytes) -> int:
    return bitstream.read(data).coded.header.n_frames


def _analogs_not_per_frame(data: bytes) -> bytes:
    n = _n_frames(data) * ANALOG_PER_FRAME + 1
    return _replace(data, "ANLG", _block([_lattice_channel(np.arange(n))], n))


def _dictionary_index(data: bytes) -> bytes:
    n = _n_frames(data) * ANALOG_PER_FRAME
    ch = channels.Channel(channels.MODE_DICTIONARY, ints=np.arange(n) % 3, dictionary=np.array([5, 9]))
    return _replace(data, "ANLG", _block([ch], n))


def _camera_mask_range(data: bytes) -> bytes:
    frames = _n_frames(data)
    block = _block([_lattice_channel(np.full(frames, 128))] * 2, frames)
    w = ByteWriter()
    w.u8(2)
    w.varint(len(block))
    w.raw(block)
    return _replace(data, "PMET", w.getvalue())


def _pmet_wrong_shape(data: bytes) -> bytes:
    frames = _n_frames(data)
    block = _block([_lattice_channel(np.zeros(frames))], frames)  # one channel for two markers
    w = ByteWriter()
    w.u8(2)
    w.varint(len(block))
    w.raw(block)
    return _replace(data, "PMET", w.getvalue())


def _exact_position_past_end(data: bytes) -> bytes:
    """An EXAC kind 2 correcting sample V (there are V valid samples, 0..V-1)."""
    valid = int(bstcodec.decode(data).valid().sum())
    markers = 2
    payload = exact._write(  # a deliberately broken chunk
        exact.KIND_MAX_ERROR, 0.5, np.array([valid]), np.zeros(3, dtype=np.int64), np.arange(3), 3 * markers
    )
    return _replace(data, exact.EXACT, payload)


def _runs_with_basis(data: bytes) -> bytes:
    """MODL of a stored-basis file with the mask-adaptive runs flag set."""
    chunks = _chunk_list(data)
    model = next(p for t, p in chunks if t == "MODL")
    flagged = model[:1] + bytes([model[1] | bstcodec.format.values.FLAG_RUNS]) + model[2:]
    return _replace(data, "MODL", flagged)


def _group_sizes(data: bytes) -> bytes:
    """A grouped basis whose groups hold one marker more than the file models."""
    coded = bstcodec.format.bitstream.read(data).coded
    coded.shape.group_markers = coded.shape.group_markers + np.eye(len(coded.shape.group_markers), dtype=np.int64)[-1]
    coded.chunk_cache = None
    return bstcodec.format.bitstream.write(coded)


def _edit_copies(data: bytes, **changes) -> bytes:
    """The file's COPY payload with fields of its (single) copy changed."""
    parsed = bstcodec.format.bitstream.read(data)
    found = copies.of_file(parsed)
    fields = {name: getattr(found, name) for name in ("dst", "src", "lag", "start", "count", "offset")}
    fields.update({k: np.asarray(v, dtype=np.int64) for k, v in changes.items()})
    return _replace(data, "COPY", copies.payload(copies.Copies(**fields)))


def _copy_source_missing(data: bytes) -> bytes:
    """Marker q (missing in frames 30..35) as the copy's source."""
    return _edit_copies(data, src=[1])


def _copy_into_valid(data: bytes) -> bytes:
    """Marker q (valid in most frames) as the copy's destination."""
    return _edit_copies(data, dst=[1])


def old_labels(labels: list[str]) -> bytes:
    """LABL before 6.0 (spec §5): the text list's size, then one zstd frame of it."""
    text = ByteWriter()
    for label in labels:
        text.text(label)
    w = ByteWriter()
    w.varint(len(text.getvalue()))
    w.raw(compress(text.getvalue()))
    return w.getvalue()


def legacy_assemble(chunks: list[tuple[str, bytes]]) -> bytes:
    """A file framed as majors 2 to 6 frame it (spec §2): u32 length, type, payload, CRC-32 of type and
    payload, for each of ``chunks`` and an empty BEND."""
    parts = [container.SIGNATURE]
    for chunk_type, payload in [*chunks, (container.END, b"")]:
        raw = chunk_type.encode("ascii")
        parts.append(struct.pack("<I", len(payload)) + raw + payload + struct.pack("<I", zlib.crc32(raw + payload)))
    return b"".join(parts)


def names_assemble(chunks: list[tuple[str, bytes]]) -> bytes:
    """A file framed as major 7 frames it (spec §2): each chunk's 4-letter type, varint length and
    payload, then BEND with the CRC-32 of every byte before its payload."""
    w = ByteWriter()
    w.raw(container.SIGNATURE)
    for chunk_type, payload in [*chunks, (container.END, None)]:
        w.raw(chunk_type.encode("ascii"))
        w.varint(container.END_PAYLOAD if payload is None else len(payload))
        w.raw(b"" if payload is None else payload)
    body = w.getvalue()
    return body + struct.pack("<I", zlib.crc32(body))


def _stat_with_text(data: bytes) -> bytes | None:
    """The stat payload of ``data`` as 7.0 lays it out (u8 model, u8 rule, alpha for rule 1, the errors,
    the budgets, the encoder as one text, the worst sample and its u8 spike flag), or None without stat."""
    st = bitstream.read(data).coded.stats
    if st is None:
        return None
    located = st.worst_marker >= 0 and st.worst_frame >= 0
    w = ByteWriter()
    w.u8(bitstream.STATS_MODELS.index(st.model))
    w.u8(bitstream.STATS_RULES.index(st.rule))
    if st.rule == bitstream.STATS_ALPHA_RULE:
        w.raw(struct.pack("<f", st.alpha))
    w.raw(struct.pack("<fff", st.rmse_mm, st.max_error_mm, st.target_rmse_mm))
    w.varint(st.target_bytes)
    w.varint(st.source_bytes)
    w.text(st.encoder)
    w.varint(st.worst_marker + 1 if located else 0)
    w.varint(st.worst_frame if located else 0)
    w.u8(int(located and st.worst_spike))
    return w.getvalue()


def _whole_words(words: np.ndarray) -> bytes:
    """A symbol block's rANS words as files before 8.0 store them: ``varint n_words`` and the words."""
    w = ByteWriter()
    w.varint(len(words))
    w.raw(np.asarray(words, dtype="<u4").tobytes())
    return w.getvalue()


def _fixed_basis_heads(s: entropy.SymbolWriter, exps: np.ndarray, tables: np.ndarray) -> None:
    """SHAP's basis exponents and tables as files before 8.0 store them: each in the fixed table."""
    s.add(exps, entropy.FIXED_TABLE)
    s.add(tables, entropy.FIXED_TABLE)


#: Chunks :func:`as_major` writes again from the decoded values (the others' symbol blocks are converted).
_REBUILT = {"HEAD", "LABL", "MODL", "MASK", "SHAP", "COEF", bitstream.STATS}


def _converted_chunks(data: bytes) -> list[tuple[str, bytes]]:
    """The chunks of ``data`` (but BEND), every top-level symbol block of those not in _REBUILT stored
    in whole words (before 8.0, spec §3); the blocks are found by decoding the file."""
    from unittest import mock

    blocks: dict[int, tuple[int, np.ndarray]] = {}
    read = entropy._read_words

    def spy(r: ByteReader, whole_words: bool) -> np.ndarray:
        start = r.offset
        words = read(r, whole_words)
        blocks[start] = (r.offset, words)
        return words

    with mock.patch.object(entropy, "_read_words", spy):
        bstcodec.decode(data)
    out = []
    for c in list(container.iter_chunks(data))[:-1]:
        if c.type in _REBUILT:
            out.append((c.type, c.payload))
            continue
        if c.type == "PMET":  # (its blocks carry their sizes)
            raise ValueError("as_major: PMET is not converted")
        payload, at = bytearray(), c.offset
        for start in sorted(b for b in blocks if c.offset <= b < c.offset + len(c.payload)):
            end, words = blocks[start]
            payload += data[at:start] + _whole_words(words)
            at = end
        payload += data[at : c.offset + len(c.payload)]
        out.append((c.type, bytes(payload)))
    return out


def head_of_major(h: bstcodec.format.values.Header, major: int) -> bytes:
    """A HEAD payload of ``h`` as a file of an older ``major`` (2 to 7) lays it out: a u16 major and minor,
    no unit codes (8.0); before 4.0 u32 counts, f64 rate, i64 first frame, f64 millimetres per unit."""
    from unittest import mock

    head = ByteWriter()
    if major >= bstcodec.format.values.COMPACT_MAJOR:
        with mock.patch.object(bitstream, "HEAD_UNITS", {}):
            head.raw(struct.pack("<HH", major, 0) + bitstream.head_payload(h)[2:])
        return head.getvalue()
    head.u16(major)
    head.u16(0)
    for value, fmt in ((h.n_frames, "<I"), (h.n_markers, "<I"), (h.rate, "<d"), (h.first_frame, "<q")):
        head.raw(struct.pack(fmt, value))
    head.f64(h.mm_per_unit)
    head.text(h.units)
    return head.getvalue()


def as_major(data: bytes, major: int) -> bytes:
    """``data`` (this encoder's major) as a file of an older ``major`` (2 to 7): framed with 4-letter
    types, HEAD's version as two u16 and no unit codes, stat as 7.0 lays it out, symbol blocks in whole
    words, SHAP's basis exponents and tables in the fixed table, MASK never empty and LABL without the
    text model; before 7.0 with a CRC per chunk,
    the steps of MODL and SHAP as f64 (SHAP's basis step even for the identity basis), MODL's
    levels from the row above, stat with alpha, and
    before 6.0 LABL as one zstd frame; before 4.0 HEAD in their layout (u32 counts, f64 rate, i64 first
    frame, f64 millimetres per unit) and SHAP's mean as coordinates.
    """
    from unittest import mock

    coded = bitstream.read(data).coded
    coded.chunk_cache = None
    h = coded.header
    stat = _stat_with_text(data)
    chunks = _converted_chunks(data)
    mean = (lambda m: np.asarray(m, dtype=np.int64)) if major < bstcodec.format.values.COMPACT_MAJOR else None
    with (
        mock.patch.object(entropy, "stream_bytes", _whole_words),
        mock.patch.object(bitstream, "basis_heads", _fixed_basis_heads),
        mock.patch.object(bitstream, "mean_differences", mean or bitstream.mean_differences),
        mock.patch.object(bitstream, "_mask_payload", bitstream.mask_symbols),  # (8.0: empty when all valid)
    ):
        core = bitstream.core_chunks(coded)
        model = bitstream.model_payload(coded, axis=False)  # (levels from the row above: 7.0 added bit 2)
    coefs = iter(p for t, p in core if t == "COEF")
    rebuilt = {t: p for t, p in core if t != "COEF"}
    rebuilt["LABL"] = bstcodec.format.labels.payload(coded.labels, text=False)  # (8.0 added the text model)
    if stat is not None:
        rebuilt[bitstream.STATS] = stat
    chunks = [(t, next(coefs) if t == "COEF" else rebuilt.get(t, p)) for t, p in chunks]
    swap = {"HEAD": head_of_major(h, major)}
    if major == bstcodec.format.values.SMALL_MAJOR:
        return names_assemble([(t, swap.get(t, p)) for t, p in chunks])
    shape = rebuilt["SHAP"]
    sh = coded.shape
    steps = 4 if sh.kind == bitstream.SHAPE_IDENTITY else 8
    swap["SHAP"] = shape[:1] + struct.pack("<dd", sh.mean_step, sh.basis_step) + shape[1 + steps :]
    swap["MODL"] = model[:2] + struct.pack("<d", coded.coef_step) + model[6:]
    if stat is not None:
        alpha = coded.stats.rule != bitstream.STATS_ALPHA_RULE  # (before 7.0 every rule's alpha)
        swap[bitstream.STATS] = stat[:2] + struct.pack("<f", coded.stats.alpha) + stat[2:] if alpha else stat
    if major >= bstcodec.format.values.COMPACT_MAJOR and not bitstream.head_integer(h.rate):
        raise ValueError("as_major: a rate that is not a whole number (7.0 may store it as f32) is not converted")
    if major < 6:
        swap["LABL"] = old_labels(coded.labels)
    return legacy_assemble([(t, swap.get(t, p)) for t, p in chunks])


def _copy_in_version_2(data: bytes) -> bytes:
    """The copies vector declaring format 2.0, which has no COPY chunk."""
    return as_major(data, 2)


def _shared_source(data: bytes) -> bytes:
    """SHAP kind 3 whose second group names group -1 as its source."""
    coded = bstcodec.format.bitstream.read(data).coded
    coded.shape.group_source = coded.shape.group_source + 1
    coded.chunk_cache = None
    return bstcodec.format.bitstream.write(coded)


def _escaped(data: bytes) -> bytes:
    """lossless-float32 with marker p's source moved across zero, about 2000 times as far (~1 km):
    its residuals exceed a symbol (2^31 - 1), EXAC kind bit 7 escapes them (§14)."""
    chunks = _chunk_list(data)
    layer = bstcodec.decode(container.assemble([(t, p) for t, p in chunks if t != exact.EXACT])).points
    valid = np.isfinite(layer).all(axis=-1)
    source = np.where(valid[..., None], bstcodec.decode(data).points, np.nan)
    source[:, 0] = (source[:, 0] * -2.0).astype(np.float32).astype(np.float64) * 1000.0  # metres, as stored
    payload = exact.lossless_payload(source, layer, valid, 1000.0, exact.KIND_FLOAT32, 0.0)
    if not payload[0] & exact.ESCAPES:
        raise RuntimeError("lossless-escapes: no residual escaped")
    return _replace(data, exact.EXACT, payload)


def _stored_entries(files: dict, valid: dict) -> list[dict]:
    """The stored vectors (FILE, §19): the C3D of c3d-layout stored, with each filter."""
    data, c3d_bytes = _c3d_layout_file(store=True)
    layout = bstcodec.decode(data).extras.layout
    header = bitstream.read_head(next(container.iter_chunks(data)))
    entries = []
    for name, kind, how in (
        ("stored-c3d", stored.FILTER_NONE, "as it is"),
        ("stored-c3d-planes", stored.FILTER_PLANES, "its data words as byte planes"),
    ):
        chunk = stored.payload(c3d_bytes, len(layout.prefix), layout.words.dtype.itemsize, layout.words.size, (kind,))
        vector = stored.file(header, chunk)
        valid[name] = vector
        files[f"{name}.bst"] = vector
        expected = _expected(bstcodec.decode(vector), True)
        expected["source_c3d_sha256"] = hashlib.sha256(c3d_bytes).hexdigest()
        expected["source_c3d_bytes"] = len(c3d_bytes)
        files[f"{name}.json"] = json.dumps(expected, indent=1) + "\n"
        about = f"FILE (§19): the C3D of c3d-layout stored, filter {kind} ({how}), byte for byte"
        entries.append({"file": f"{name}.bst", "valid": True, "about": about, "expected": f"{name}.json"})
    return entries


def _c3d_layout_file(store: bool = False) -> tuple[bytes, bytes]:
    """A small float C3D (3 markers, 12 frames, a gap, residual words the writer would not choose,
    7 bytes after the data) read and encoded --lossless: CLAY holds its layout (§18); ``store``, the
    smaller stored file (FILE, §19)."""
    import tempfile
    import warnings

    from bstcodec.io import c3d

    rng = _rng(990)
    pts = _walk(12, 3, rng)
    pts[4, 1] = np.nan
    residuals = np.round(rng.uniform(0, 2, (12, 3)), 2) * np.where(np.isnan(pts[..., 0]), -1, 1)
    motion = bstcodec.Motion(pts, ["a", "b", "c"], 100.0, extras=Extras(residuals=residuals))
    with tempfile.TemporaryDirectory() as folder, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = Path(folder) / "layout.c3d"
        c3d.write_c3d(motion, path)
        path.write_bytes(path.read_bytes() + b"\x00tail\x01\x02")
        source = c3d.read_c3d(path)
        data = bstcodec.encode(source, lossless=True, store_source=store)
        if stored.is_stored(data) != store:
            raise RuntimeError(f"c3d-layout: the file is {'not ' * store}stored")
        out = Path(folder) / "out.c3d"
        c3d.write_c3d(bstcodec.decode(data), out)
        if out.read_bytes() != path.read_bytes():
            raise RuntimeError("c3d-layout: the decoded C3D is not the source byte for byte")
        return data, path.read_bytes()


#: Valid vectors built from another: (name, base vector, make, about).
DERIVED = (
    ("lossless-escapes", "lossless-float32", _escaped, "EXAC kind 1 with escapes (bit 7): a source ~1 km across zero"),
)

#: Invalid vectors built from a valid one: (name, base vector, make, why).
INVALID = (
    ("bad-crc", "pca-segments", _bad_crc, "one bit of HEAD flipped: CRC mismatch"),
    ("truncated", "pca-segments", lambda d: d[:-5], "the last 5 bytes missing: no complete BEND chunk"),
    ("unknown-critical", "pca-segments", _unknown_critical, "an unknown critical chunk 'ZZZZ'"),
    ("bad-version", "pca-segments", _bad_version, "format major version 8 (this decoder reads 2.x to 7.x)"),
    ("not-bst", "pca-segments", lambda d: b"\x02\x50" + bytes(510), "a C3D header renamed to .bst"),
    ("empty", "pca-segments", lambda d: b"", "an empty file"),
    ("parm-twice", "analog-channels", lambda d: _twice(d, "PARM"), "PARM twice (at most once, §2)"),
    ("analogs-not-per-frame", "analog-channels", _analogs_not_per_frame, "ANLG with N = 3 F + 1 samples (§13)"),
    ("dictionary-index", "analog-channels", _dictionary_index, "ANLG mode-3 index 2 >= dictionary size 2 (§12)"),
    ("camera-mask-range", "camera-masks-only", _camera_mask_range, "PMET camera mask 128 (> 127, §13)"),
    ("pmet-shape", "camera-masks-only", _pmet_wrong_shape, "PMET block of 1 channel for P = 2 markers (§13)"),
    ("exac-position", "camera-masks-only", _exact_position_past_end, "EXAC kind 2 position p = V (§14)"),
    ("runs-with-basis", "pca-segments", _runs_with_basis, "MODL flag bit 1 (runs) with a stored basis (§6)"),
    ("group-sizes", "pca-groups", _group_sizes, "SHAP kind 2 with groups of 4 + 4 markers for Pm = 7 (§8)"),
    ("copy-source-missing", "copies", _copy_source_missing, "COPY whose source samples include missing ones (§17)"),
    ("copy-into-valid", "copies", _copy_into_valid, "COPY into marker q, whose samples are valid in MASK (§17)"),
    ("copy-in-2.0", "copies", _copy_in_version_2, "a COPY chunk in a file of major version 2 (§16)"),
    ("shared-source", "shared-basis", _shared_source, "SHAP kind 3: group 0 uses group -1, group 1 group 0 (§8)"),
    ("stored-in-5.0", "stored-c3d", _stored_in_5, "a FILE chunk in a file of major version 5 (§16, §19)"),
    ("stored-beside-labels", "stored-c3d", _stored_beside_labels, "a stored file that holds a LABL chunk (§19)"),
)


# --------------------------------------------------------------------------- expected values


def parameters_json(parameters: dict) -> list[dict]:
    """ezc3d-style parameters as the JSON-friendly groups of ``tests/reference_decoder.read_parameters``."""
    groups = []
    for name, content in parameters.items():
        meta = content.get(METADATA, {})
        params = [_parameter_json(p, content[p]) for p in content if p != METADATA]
        groups.append(
            {
                "name": name,
                "description": str(meta.get("DESCRIPTION", "")),
                "locked": bool(meta.get("IS_LOCKED", False)),
                "parameters": params,
            }
        )
    return groups


def _parameter_json(name: str, p: dict) -> dict:
    kind = int(p["type"])
    out = {"name": name, "type": kind, "description": str(p.get("description", "")), "locked": bool(p["is_locked"])}
    if kind == TYPE_CHAR:
        out["value"] = [str(v) for v in p["value"]]
        return out
    value = np.asarray(p["value"])
    out["dimensions"] = list(value.shape)
    flat = value.ravel(order="F")
    out["value"] = [float(v) for v in flat] if kind == TYPE_FLOAT else [int(v) for v in flat]
    return out


def _expected(motion: bstcodec.Motion, points_exact: bool = False) -> dict:
    pts = motion.points
    out = {
        "frames": motion.n_frames,
        "markers": motion.n_markers,
        "rate": motion.rate,
        "first_frame": motion.first_frame,
        "units": motion.units,
        "labels": motion.labels,
        "points_mm": [[[None if np.isnan(v) else float(v) for v in p] for p in f] for f in pts],
    }
    if points_exact:
        out["points_exact"] = True
    ex = motion.extras
    if isinstance(ex, Extras):
        if ex.parameters:
            out["parameters"] = parameters_json(ex.parameters)
        if ex.analogs is not None:
            out["analogs"] = ex.analogs.tolist()
        if ex.residuals is not None:
            out["residuals"] = ex.residuals.tolist()
        if ex.camera_masks is not None:
            out["camera_masks"] = ex.camera_masks.astype(int).tolist()
        if ex.events is not None:
            out["header_events"] = events_json(ex.events)
    return out


def _check_case(case: dict, data: bytes, decoded: bstcodec.Motion) -> None:
    """What each vector claims: lossless ones exact with a tie listed, lossy analogs within their bound,
    the chunk or basis kind it shows present."""
    if "chunk" in case and case["chunk"] not in [c.type for c in container.iter_chunks(data)]:
        raise RuntimeError(f"{case['name']}: the encoder wrote no {case['chunk']} chunk")
    if "shape_kind" in case and bstcodec.format.bitstream.read(data).coded.shape.kind != case["shape_kind"]:
        raise RuntimeError(f"{case['name']}: the encoder chose another shape basis kind")
    lengths = bstcodec.format.bitstream.read(data).coded.segment_lengths if "distinct_lengths" in case else []
    if len(set(np.asarray(lengths).tolist())) < case.get("distinct_lengths", 0):
        raise RuntimeError(f"{case['name']}: the encoder chose fewer distinct segment lengths")
    if case.get("ties") and not _exact_ties(data):
        raise RuntimeError(f"{case['name']}: EXAC lists no tie any more: choose another seed")
    if case.get("exact") and not np.array_equal(decoded.points, case["motion"].points, equal_nan=True):
        raise RuntimeError(f"{case['name']}: the lossless vector is not exact")
    if "source_analogs" in case:
        worst = np.abs(decoded.extras.analogs - case["source_analogs"]).max()
        if worst > case["options"]["analog_error"]:
            raise RuntimeError(f"{case['name']}: analog error {worst} above the bound")


def build() -> dict[str, bytes | str]:
    files: dict[str, bytes | str] = {}
    entries = []
    valid = {}
    for case in cases():
        data = bstcodec.encode(case["motion"], **case["options"])
        decoded = bstcodec.decode(data)
        _check_case(case, data, decoded)
        valid[case["name"]] = data
        files[f"{case['name']}.bst"] = data
        files[f"{case['name']}.json"] = json.dumps(_expected(decoded, case.get("exact", False)), indent=1) + "\n"
        entries.append(
            {"file": f"{case['name']}.bst", "valid": True, "about": case["about"], "expected": f"{case['name']}.json"}
        )
    for name, base, make, about in DERIVED:
        data = make(valid[base])
        files[f"{name}.bst"] = data
        files[f"{name}.json"] = json.dumps(_expected(bstcodec.decode(data), True), indent=1) + "\n"
        entries.append({"file": f"{name}.bst", "valid": True, "about": about, "expected": f"{name}.json"})
    data, c3d_bytes = _c3d_layout_file()
    files["c3d-layout.bst"] = data
    expected = _expected(bstcodec.decode(data), True)
    for key in ("residuals", "camera_masks"):  # the C3D's 4th words, held by CLAY's fields (checked in the C3D)
        expected.pop(key, None)
    expected["source_c3d_sha256"] = hashlib.sha256(c3d_bytes).hexdigest()
    expected["source_c3d_bytes"] = len(c3d_bytes)
    files["c3d-layout.json"] = json.dumps(expected, indent=1) + "\n"
    about = "CLAY (§18): a float C3D with a gap, chosen residual words and 7 bytes after its data, byte for byte"
    entries.append({"file": "c3d-layout.bst", "valid": True, "about": about, "expected": "c3d-layout.json"})
    entries += _stored_entries(files, valid)
    files["ancillary-skip.bst"] = _ancillary(valid["pca-segments"])
    ancillary = {
        "file": "ancillary-skip.bst",
        "valid": True,
        "expected": "pca-segments.json",
        "about": "pca-segments with an unknown ancillary chunk 'zzzz', which must be skipped",
    }
    refused = []
    for name, base, make, why in INVALID:
        files[f"{name}.bst"] = make(valid[base])
        refused.append({"file": f"{name}.bst", "valid": False, "about": why})
    # The first vectors' entries keep their order; the later ones follow.
    first = len(_point_cases())
    manifest = entries[:first] + [ancillary] + refused[:FIRST_INVALID] + entries[first:] + refused[FIRST_INVALID:]
    files["manifest.json"] = json.dumps(manifest, indent=1) + "\n"
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare with the committed vectors")
    args = parser.parse_args()
    files = build()
    if args.check:
        stale = []
        for name, content in files.items():
            path = OUT / name
            current = path.read_bytes() if path.exists() else None
            wanted = content.encode() if isinstance(content, str) else content
            if current != wanted:
                stale.append(name)
        print("vectors reproduced" if not stale else "differ: " + ", ".join(stale))
        return 1 if stale else 0
    OUT.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        path = OUT / name
        path.write_bytes(content.encode() if isinstance(content, str) else content)
    print(f"wrote {len(files)} files to {OUT} (crc32 of manifest {zlib.crc32(files['manifest.json'].encode()):08x})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
