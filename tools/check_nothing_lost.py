"""Check that encode + decode to C3D keeps everything a C3D holds besides point coordinates.

    python tools/check_nothing_lost.py [files or folders]   (default: ../shared/data/mocap and its formats/)

For each recording ezc3d reads: ``bstcodec.encode(read(f), rmse=1)`` then
``decode`` then ``write`` a C3D; ezc3d reads both files and the script compares
the analog samples (bit for bit), every parameter (type, value, description)
except those that describe the storage layout, the first frame, the frame
count and rate, the header's events (times, labels), and the missing samples. One line per file; exit 1 if any differs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ezc3d  # noqa: E402

import bstcodec  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "data" / "mocap"
#: Parameters that describe how the data section is laid out (rewritten by any C3D writer).
LAYOUT = {("POINT", "DATA_START"), ("POINT", "FRAMES"), ("POINT", "USED"), ("ANALOG", "USED"), ("POINT", "SCALE")}


def parameters_differing(a: dict, b: dict) -> list[str]:
    out = []
    for group, params in a.items():
        for name, p in params.items():
            if name == "__METADATA__" or (group, name) in LAYOUT:
                continue
            q = b.get(group, {}).get(name)
            if q is None:
                out.append(f"{group}:{name} missing")
                continue
            same_value = (
                (list(p["value"]) == list(q["value"]))
                if isinstance(p["value"], list)
                else np.array_equal(np.asarray(p["value"]), np.asarray(q["value"]))
            )
            if not same_value or p["type"] != q["type"] or p["description"] != q["description"]:
                out.append(f"{group}:{name}")
    return out


def check(path: Path, out: Path) -> list[str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        bstcodec.write(bstcodec.decode(bstcodec.encode(bstcodec.read(path), rmse=1.0)), out)
    a, b = ezc3d.c3d(str(path)), ezc3d.c3d(str(out))
    problems = parameters_differing(a["parameters"], b["parameters"])
    if not np.array_equal(a["data"]["analogs"], b["data"]["analogs"]):
        problems.append("analog samples")
    if a["header"]["events"] != b["header"]["events"]:
        problems.append("header events")
    ha, hb = a["header"]["points"], b["header"]["points"]
    for key in ("first_frame", "last_frame", "frame_rate"):
        if ha[key] != hb[key]:
            problems.append(f"header {key}")
    ma, mb = np.isnan(a["data"]["points"][0]), np.isnan(b["data"]["points"][0])
    ma |= a["data"]["meta_points"]["residuals"][0] < 0
    mb |= b["data"]["meta_points"]["residuals"][0] < 0
    if not np.array_equal(ma, mb):
        problems.append("missing samples")
    return problems


def header_event_count(path: Path) -> int:
    """Header word 151 of a C3D: how many of its 18 event slots are events."""
    events = bstcodec.read(path).extras.events
    return 0 if events is None else events.count


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path, help="C3D files or folders of them")
    args = parser.parse_args().paths or [DEFAULT, DEFAULT / "formats"]
    files = [p for a in args for p in (sorted(a.glob("*.c3d")) if a.is_dir() else [a])]
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for path in files:
            try:
                problems = check(path, Path(tmp) / "out.c3d")
            except bstcodec.BstError as exc:
                print(f"{path.name}: not encodable: {exc}")
                continue
            bad += bool(problems)
            events = header_event_count(path)
            held = f" ({events} header events)" if events else ""
            print(f"{path.name}: {'identical' + held if not problems else 'DIFFERS: ' + ', '.join(problems)}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
