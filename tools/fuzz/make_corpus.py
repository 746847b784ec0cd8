"""Write the seed corpus of the fuzz harness: real ``.bst`` files.

    python tools/fuzz/make_corpus.py            # -> tools/fuzz/work/seeds/*.bst

Seeds are the bundled samples (``bstcodec.io.samples``) and the shared
recordings of ``../shared/data/mocap`` (when present) encoded at a few budgets,
with both models, lossless and with a maximum error (``EXAC``), with their C3D
parameters, point meta data and analog channels (``PARM``, ``PMET``,
``ANLG``), plus the valid vectors of ``spec/vectors``. Large recordings are
cut to their first frames (their analogs too) so that every seed stays small
(fast executions).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

import bstcodec  # noqa: E402
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE  # noqa: E402

DEFAULT_OUT = ROOT / "tools" / "fuzz" / "work" / "seeds"
SHARED_MOCAP = ROOT.parent / "shared" / "data" / "mocap"
VECTORS = ROOT / "spec" / "vectors"
#: Shared recordings used as seeds (small or cut), and how many frames are kept.
SHARED_FILES = {
    "kinematics_racing_probing_olecrane_R.c3d": 400,
    "kinematics_tennis_serve_nan.c3d": 300,
    "qualisys.c3d": 200,
    "BTS.c3d": 20,
    "vicon_analogs.c3d": 10,
}
#: Encoder settings per seed: (suffix, keyword arguments of bstcodec.encode).
SETTINGS: tuple[tuple[str, dict], ...] = (
    ("r05", {"rmse": "0.5mm"}),
    ("r5", {"rmse": "5mm"}),
    ("r20", {"rmse": "20mm"}),
    ("b1k", {"bytes": 1000}),
    ("paper", {"model": "paper", "rmse": "5mm"}),
    ("lossless", {"lossless": True}),
    ("maxerr", {"max_error": "5mm"}),
    ("lossy-analogs", {"rmse": "5mm", "analogs": "lossy", "analog_error": 0.01}),
)
#: Seeds larger than this are skipped (slow executions teach the fuzzer little more).
MAX_SEED_BYTES = 16_000


def recordings() -> list[tuple[str, bstcodec.Motion]]:
    """(name, motion) of every recording that seeds the corpus."""
    out = [("optotrak", bstcodec.read(SMALL_SAMPLE))]
    demo = bstcodec.read(DEMO_SAMPLE)
    out.append(("walking", _cut(demo, 600)))
    for name, frames in SHARED_FILES.items():
        path = SHARED_MOCAP / name
        if path.is_file():
            out.append((path.stem, _cut(bstcodec.read(path), frames)))
    return out


def _cut(motion: bstcodec.Motion, frames: int) -> bstcodec.Motion:
    """The first ``frames`` frames, with the matching analog samples and point meta data."""
    extras = motion.extras
    if extras is not None:
        extras = extras.copy()
        if extras.analogs is not None:
            per_frame = extras.analogs.shape[1] // motion.n_frames
            extras.analogs = extras.analogs[:, : frames * per_frame]
        for name in ("residuals", "camera_masks"):
            if getattr(extras, name) is not None:
                setattr(extras, name, getattr(extras, name)[:frames])
    pts = motion.points[:frames]
    return bstcodec.Motion(pts, motion.labels, motion.rate, motion.first_frame, motion.units, extras=extras)


def write_seeds(out: Path) -> list[Path]:
    """Encode every recording with every setting into ``out``; copy the valid spec vectors."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, motion in recordings():
        for suffix, options in SETTINGS:
            try:
                data = bstcodec.encode(motion, **options)
            except (bstcodec.BudgetError, bstcodec.UsageError):
                continue
            if len(data) <= MAX_SEED_BYTES:
                written.append(_write(out / f"{name}-{suffix}.bst", data))
    manifest = json.loads((VECTORS / "manifest.json").read_text())
    for entry in manifest:
        if entry["valid"]:
            written.append(_write(out / f"vector-{entry['file']}", (VECTORS / entry["file"]).read_bytes()))
    return written


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="seed directory")
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        seeds = write_seeds(args.out)
    for path in seeds:
        print(f"{path.stat().st_size:7d}  {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    print(f"{len(seeds)} seeds in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
