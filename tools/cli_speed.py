"""How long ``bstc`` makes a user wait, against the tools it replaces, measured as ratios in one run.

Every time is the wall time of a fresh process (as a user's shell starts it), the median of
``--runs`` runs; the two sides of a ratio run in turn (A B A B ...), so that a change in the
machine's load hits both:

- ``bstc info FILE.bst`` against ``python -c "import numpy"`` (target: at most 3x);
- ``bstc decode FILE.bst FILE.c3d`` of the longest recording against reading its source C3D with
  ezc3d in a fresh Python process (target: no slower, ratio <= 1);
- ``bstc encode FILE.c3d FILE.bst --rmse 2mm`` of every recording against ``xz -9`` of its C3D
  (target: no slower, ratio <= 1; the issue's aim is half);
- a batch, ``bstc encode DIR --out OUT --rmse 2mm --jobs 2``, against ``xz -9`` of the same
  files one after the other: files/s and MB/s of C3D per core (the batch's rates divided by
  its jobs).

    python tools/cli_speed.py                        # ../shared/data/mocap (top-level .c3d files)
    python tools/cli_speed.py --runs 5 --out docs/bench
    python tools/cli_speed.py a.c3d b.c3d --runs 3

Writes ``cli.md`` (markdown) and ``cli.json`` into ``--out`` and prints the table. Needs ``xz``
on the PATH and bstcodec installed (``bstc`` beside this Python, else ``python -m bstcodec``).
The compiled loops' cache is warmed first (one encode and decode): the times are a user's
second run, not the first one after installing. Every command runs without
``PYTHONDONTWRITEBYTECODE`` (the warm-up writes bstcodec's bytecode, as ``pip install`` does for
an installed package; with it set, as on some CI machines, an editable checkout recompiles its
modules in every process, about 0.2 s that no installed copy pays).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "mocap"
DEFAULT_OUT = Path("bench-out")
DEFAULT_RUNS = 3
BUDGET = "2mm"
BATCH_JOBS = 2
MB = 1e6
#: The targets of issue 25, as the largest ratio (bstc / reference) that meets each.
INFO_TARGET = 3.0
DECODE_TARGET = 1.0
ENCODE_TARGET = 1.0


def bstc_command() -> list[str]:
    """``bstc`` as the user runs it: the entry point beside this Python, else ``python -m bstcodec``."""
    script = Path(sys.executable).with_name("bstc")
    return [str(script)] if script.exists() else [sys.executable, "-m", "bstcodec"]


#: The environment of every command: this one, bytecode written and read (see the module's docstring).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def wall(cmd: Sequence[str], *, stdout=subprocess.DEVNULL) -> float:
    """Wall time of one run of ``cmd`` (it must succeed)."""
    start = time.perf_counter()
    proc = subprocess.run(list(cmd), stdout=stdout, stderr=subprocess.PIPE, env=ENV)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}: {proc.stderr.decode(errors='replace').strip()}")
    return elapsed


def paired(a: Sequence[str], b: Sequence[str], runs: int, *, b_stdout=subprocess.DEVNULL) -> tuple[float, float]:
    """Medians of ``runs`` wall times of ``a`` and ``b``, run in turn."""
    ta, tb = [], []
    for _ in range(runs):
        ta.append(wall(a))
        tb.append(wall(b, stdout=b_stdout))
    return statistics.median(ta), statistics.median(tb)


def xz_command(path: Path) -> list[str]:
    return ["xz", "-9", "-k", "-c", "-T1", str(path)]


def find_recordings(paths: Sequence[Path]) -> list[Path]:
    found = []
    for p in paths:
        found += sorted(p.glob("*.c3d")) if p.is_dir() else [p]
    return found


def frames_of(bst: Path) -> int:
    out = subprocess.run([*bstc_command(), "info", "--json", str(bst)], capture_output=True, check=True)
    return int(json.loads(out.stdout)["frames"])


def measure(recordings: list[Path], runs: int, work: Path) -> dict:
    """Every measurement of the table, into a JSON-ready dict."""
    bstc = bstc_command()
    encoded = {}
    for c3d in recordings:  # (also warms the compiled loops' cache)
        bst = work / (c3d.stem + ".bst")
        wall([*bstc, "encode", str(c3d), str(bst), "--rmse", BUDGET, "-f"])
        encoded[c3d] = bst
    longest = max(recordings, key=lambda c3d: frames_of(encoded[c3d]))
    bst = encoded[longest]
    wall([*bstc, "decode", str(bst), str(work / "warm.c3d"), "-f"])

    info, numpy_import = paired([*bstc, "info", str(bst)], [sys.executable, "-c", "import numpy"], runs)
    decode, ezc3d_read = paired(
        [*bstc, "decode", str(bst), str(work / "decoded.c3d"), "-f"],
        [sys.executable, "-c", f"import ezc3d; ezc3d.c3d({str(longest)!r})"],
        runs,
    )
    per_file = []
    for c3d in recordings:
        enc, xz = paired(
            [*bstc, "encode", str(c3d), str(work / "e.bst"), "--rmse", BUDGET, "-f"], xz_command(c3d), runs
        )
        per_file.append({"file": c3d.name, "c3d_bytes": c3d.stat().st_size, "encode_s": enc, "xz_s": xz})

    folder = work / "batch-in"
    folder.mkdir()
    for c3d in recordings:
        os.symlink(c3d.resolve(), folder / c3d.name)
    batch, xz_all = [], []
    for i in range(runs):
        out = work / f"batch-out-{i}"
        batch.append(
            wall([*bstc, "encode", str(folder), "--out", str(out), "--rmse", BUDGET, "--jobs", str(BATCH_JOBS), "-q"])
        )
        start = time.perf_counter()
        for c3d in recordings:
            wall(xz_command(c3d))
        xz_all.append(time.perf_counter() - start)
    total_bytes = sum(c3d.stat().st_size for c3d in recordings)
    cpu = platform.processor() or platform.machine()
    return {
        "command": "python tools/cli_speed.py " + " ".join(sys.argv[1:]),
        "machine": f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "runs": runs,
        "info": {"file": longest.name, "bstc_s": info, "numpy_import_s": numpy_import},
        "decode": {"file": longest.name, "frames": frames_of(bst), "bstc_s": decode, "ezc3d_s": ezc3d_read},
        "encode": per_file,
        "batch": {
            "files": len(recordings),
            "c3d_bytes": total_bytes,
            "jobs": BATCH_JOBS,
            "bstc_s": statistics.median(batch),
            "xz_s": statistics.median(xz_all),
        },
    }


def _verdict(ratio: float, target: float) -> str:
    return "holds" if ratio <= target else "misses"


#: The report's title (tools/readme_results.py copies what follows it into the README).
CLI_TITLE = "# The command line's wall times"


def render(r: dict) -> str:
    """The markdown table of :func:`measure`'s result."""
    info, dec, batch = r["info"], r["decode"], r["batch"]
    lines = [
        CLI_TITLE,
        "",
        f"`{r['command'].strip()}` — {r['machine']}; wall times of fresh processes (bytecode cached, as installed),",
        f"median of {r['runs']} runs, each ratio's two sides run in turn.",
        "",
        "| command | bstc s | reference | reference s | ratio | target |",
        "|---|---|---|---|---|---|",
    ]
    ratio = info["bstc_s"] / info["numpy_import_s"]
    lines.append(
        f'| `bstc info` {info["file"].replace(".c3d", ".bst")} | {info["bstc_s"]:.3f} | `python -c "import numpy"` '
        f"| {info['numpy_import_s']:.3f} | {ratio:.2f} | <= {INFO_TARGET:g}: {_verdict(ratio, INFO_TARGET)} |"
    )
    ratio = dec["bstc_s"] / dec["ezc3d_s"]
    lines.append(
        f"| `bstc decode` to C3D, {dec['file']} ({dec['frames']} frames) | {dec['bstc_s']:.3f} | ezc3d reads the C3D "
        f"| {dec['ezc3d_s']:.3f} | {ratio:.2f} | <= {DECODE_TARGET:g}: {_verdict(ratio, DECODE_TARGET)} |"
    )
    held = 0
    for e in r["encode"]:
        ratio = e["encode_s"] / e["xz_s"]
        held += ratio <= ENCODE_TARGET
        lines.append(
            f"| `bstc encode --rmse {BUDGET}` {e['file']} ({e['c3d_bytes'] / MB:.2f} MB) | {e['encode_s']:.3f} "
            f"| `xz -9` | {e['xz_s']:.3f} | {ratio:.2f} | <= {ENCODE_TARGET:g}: {_verdict(ratio, ENCODE_TARGET)} |"
        )
    mb = batch["c3d_bytes"] / MB
    cores = batch["jobs"]
    lines += [
        "",
        f"`bstc encode` holds the target on {held} of {len(r['encode'])} recordings.",
        "",
        f"Batch of the {batch['files']} recordings ({mb:.1f} MB of C3D):",
        "",
        "| batch | wall s | files/s per core | MB/s per core |",
        "|---|---|---|---|",
        f"| `bstc encode DIR --out OUT --rmse {BUDGET} --jobs {cores}` | {batch['bstc_s']:.2f} "
        f"| {batch['files'] / batch['bstc_s'] / cores:.2f} | {mb / batch['bstc_s'] / cores:.2f} |",
        f"| `xz -9` of each file, one after the other | {batch['xz_s']:.2f} "
        f"| {batch['files'] / batch['xz_s']:.2f} | {mb / batch['xz_s']:.2f} |",
    ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path, help=f"C3D files or folders (default {DEFAULT_DATA})")
    parser.add_argument("--runs", type=int, default=DEFAULT_RUNS, help=f"runs per measurement (default {DEFAULT_RUNS})")
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="folder for cli.md and cli.json (default bench-out/)"
    )
    args = parser.parse_args(argv)
    if shutil.which("xz") is None:
        parser.error("xz is not on the PATH")
    recordings = find_recordings(args.paths or [DEFAULT_DATA])
    if not recordings:
        parser.error("no .c3d recordings found")
    with tempfile.TemporaryDirectory(prefix="cli-speed-") as tmp:
        result = measure(recordings, max(1, args.runs), Path(tmp))
    text = render(result)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "cli.json").write_text(json.dumps(result, indent=2) + "\n")
    (args.out / "cli.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
