"""Write the test vectors of ``spec/vectors``: small .bst files and their decoded values.

    python tools/make_vectors.py          # (re)write spec/vectors/*
    python tools/make_vectors.py --check  # exit 1 if the encoder no longer reproduces them

Each valid vector ``name.bst`` has ``name.json`` with what a decoder must
produce (points in mm, ``null`` for missing samples). ``manifest.json`` lists
every vector, what it exercises, and for the invalid ones the refusal expected.
The recordings are synthetic and seeded, so the files are reproducible.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bstcodec  # noqa: E402
from bstcodec import container  # noqa: E402

OUT = ROOT / "spec" / "vectors"
SEED = 20261213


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
            about="a marker never valid (not modelled), duplicate and empty labels, metres, first frame 5",
            motion=bstcodec.Motion(pts, ["dup", "", "dup"], 60.0, first_frame=5, units="m"),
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


def _chunk_list(data: bytes) -> list[tuple[str, bytes]]:
    return [(c.type, c.payload) for c in container.iter_chunks(data)][:-1]


def _ancillary(data: bytes) -> bytes:
    """The same file with an unknown ancillary chunk before BEND: decoders must skip it."""
    return container.assemble(_chunk_list(data) + [("zzzz", b"a chunk a decoder must skip")])


def _unknown_critical(data: bytes) -> bytes:
    return container.assemble(_chunk_list(data) + [("ZZZZ", b"a chunk a decoder must not skip")])


def _bad_version(data: bytes) -> bytes:
    chunks = _chunk_list(data)
    head = bytearray(chunks[0][1])
    head[0:2] = struct.pack("<H", 2)
    return container.assemble([("HEAD", bytes(head))] + chunks[1:])


def _bad_crc(data: bytes) -> bytes:
    broken = bytearray(data)
    broken[len(container.SIGNATURE) + 8 + 2] ^= 0x01  # a bit inside the HEAD payload
    return bytes(broken)


def _expected(motion: bstcodec.Motion) -> dict:
    pts = motion.points
    return {
        "frames": motion.n_frames,
        "markers": motion.n_markers,
        "rate": motion.rate,
        "first_frame": motion.first_frame,
        "units": motion.units,
        "labels": motion.labels,
        "points_mm": [[[None if np.isnan(v) else float(v) for v in p] for p in f] for f in pts],
    }


def build() -> dict[str, bytes | str]:
    files: dict[str, bytes | str] = {}
    manifest = []
    for case in cases():
        data = bstcodec.encode(case["motion"], **case["options"])
        decoded = bstcodec.decode(data)
        files[f"{case['name']}.bst"] = data
        files[f"{case['name']}.json"] = json.dumps(_expected(decoded), indent=1) + "\n"
        manifest.append(
            {"file": f"{case['name']}.bst", "valid": True, "about": case["about"], "expected": f"{case['name']}.json"}
        )
    base = files["pca-segments.bst"]
    files["ancillary-skip.bst"] = _ancillary(base)
    manifest.append(
        {
            "file": "ancillary-skip.bst",
            "valid": True,
            "expected": "pca-segments.json",
            "about": "pca-segments with an unknown ancillary chunk 'zzzz', which must be skipped",
        }
    )
    for name, make, why in (
        ("bad-crc", _bad_crc, "one bit of HEAD flipped: CRC mismatch"),
        ("truncated", lambda d: d[:-5], "the last 5 bytes missing: no complete BEND chunk"),
        ("unknown-critical", _unknown_critical, "an unknown critical chunk 'ZZZZ'"),
        ("bad-version", _bad_version, "format major version 2"),
        ("not-bst", lambda d: b"\x02\x50" + bytes(510), "a C3D header renamed to .bst"),
        ("empty", lambda d: b"", "an empty file"),
    ):
        files[f"{name}.bst"] = make(base)
        manifest.append({"file": f"{name}.bst", "valid": False, "about": why})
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
