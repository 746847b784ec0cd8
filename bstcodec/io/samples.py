"""Real recordings bundled with the package (see ``data/samples/README.md``)."""

from __future__ import annotations

from pathlib import Path

SAMPLES_DIR = Path(__file__).resolve().parents[1] / "data" / "samples"
#: The recording ``bstc demo`` encodes: OptiTrack walking, 3361 frames x 12 markers.
DEMO_SAMPLE = SAMPLES_DIR / "walking_optitrack.c3d"
#: A small recording for quick tests: Optotrak, 29 frames x 54 markers.
SMALL_SAMPLE = SAMPLES_DIR / "optotrak.c3d"
