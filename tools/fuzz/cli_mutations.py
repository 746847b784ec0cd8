"""Run the ``bstc`` command line on random mutations of a real ``.bst`` and check how it refuses them.

    python tools/fuzz/cli_mutations.py --count 300          # ~5 minutes
    python tools/fuzz/cli_mutations.py --count 20 --seed 1  # what tests/test_cli_hostile.py does

Each mutant (a bit flip, a truncation, a CRC-valid chunk edit or a CRC-valid
symbol-block edit, in turn) is written alone into a fresh directory, then

* ``python -m bstcodec decode mutant.bst out.c3d`` and
* ``python -m bstcodec verify mutant.bst``

must exit 2 with exactly one line on stderr and no ``Traceback``, leaving the
directory as it was (no ``out.c3d``, no ``.bstc-*`` temporary directory) --
or, when the mutant is still a valid file (a CRC-valid edit can produce one),
exit 0 with nothing on stderr and an ``out.c3d`` holding what
``bstcodec.decode`` returns in-process.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

import bstcodec  # noqa: E402
from bstcodec.errors import EXIT_BAD_INPUT, EXIT_OK  # noqa: E402
from bstcodec.io.samples import SMALL_SAMPLE  # noqa: E402
from tools.fuzz import mutate  # noqa: E402

#: Budget of the base file (a real recording, the bundled Optotrak sample).
BASE_RMSE = "2mm"
#: A CLI call taking longer than this is killed and reported (seconds; startup is ~0.5 s).
CALL_TIMEOUT_S = 30.0
#: Status recorded for a call that was killed at the timeout.
STATUS_TIMEOUT = -1
KINDS = ("bitflip", "truncate", "chunk", "symbol")


def base_file() -> bytes:
    """The real file every mutant derives from."""
    return bstcodec.encode(bstcodec.read(SMALL_SAMPLE), rmse=BASE_RMSE)


def mutant(kind: str, base: bytes, seed: list[mutate.SeedChunk], rng: random.Random) -> bytes:
    """One mutant of ``base`` of the given kind."""
    if kind == "bitflip":
        data = bytearray(base)
        for _ in range(rng.randint(1, 3)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return bytes(data)
    if kind == "truncate":
        return base[: rng.randrange(len(base))]
    choices = mutate.RandomChoices(rng)
    return mutate.mutate_chunks(seed, choices) if kind == "chunk" else mutate.mutate_symbols(seed, choices)


@dataclass
class Result:
    """What the CLI did with one mutant; ``problems`` is empty when it behaved."""

    kind: str
    in_process: str
    decode_status: int
    verify_status: int
    problems: list[str]


def run_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -m bstcodec ARGS`` in ``cwd``; a call killed at the timeout gets status ``STATUS_TIMEOUT``."""
    path = os.pathsep.join(p for p in (os.environ.get("PYTHONPATH"), str(ROOT)) if p)
    env = dict(os.environ, PYTHONPATH=path, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    command = [sys.executable, "-m", "bstcodec", *args]
    try:
        return subprocess.run(
            command, cwd=cwd, capture_output=True, text=True, timeout=CALL_TIMEOUT_S, env=env, stdin=subprocess.DEVNULL
        )
    except subprocess.TimeoutExpired:
        return subprocess.CompletedProcess(command, STATUS_TIMEOUT, "", f"killed after {CALL_TIMEOUT_S:g} s\n")


def _stderr_problems(name: str, proc: subprocess.CompletedProcess, expect_ok: bool) -> list[str]:
    problems = []
    lines = proc.stderr.splitlines()
    if "Traceback" in proc.stderr:
        problems.append(f"{name}: traceback on stderr")
    if expect_ok:
        if proc.returncode != EXIT_OK:
            problems.append(f"{name}: exit {proc.returncode} for a file that decodes in-process: {proc.stderr!r}")
        elif lines:
            problems.append(f"{name}: exit 0 but stderr says {proc.stderr.strip()!r}")
    elif proc.returncode != EXIT_BAD_INPUT:
        problems.append(f"{name}: exit {proc.returncode} (expected {EXIT_BAD_INPUT}): {proc.stderr.strip()!r}")
    elif len(lines) != 1:
        problems.append(f"{name}: {len(lines)} stderr lines: {proc.stderr!r}")
    return problems


def _in_process(data: bytes) -> tuple[str, bstcodec.Motion | None]:
    try:
        return "decoded", bstcodec.decode(data)
    except bstcodec.BstError:
        return "refused", None
    except Exception as exc:  # noqa: BLE001 - reported, the CLI must still behave
        return f"crashed ({type(exc).__name__})", None


def _output_problems(out: Path, motion: bstcodec.Motion | None, status: int) -> list[str]:
    if status != EXIT_OK:
        return [f"decode left {out.name} behind after exit {status}"] if out.exists() else []
    if not out.exists():
        return ["decode exit 0 but no output"]
    written = bstcodec.read(out)
    if motion is not None and written.points.shape != motion.points.shape:
        return [f"output shape {written.points.shape} != decoded {motion.points.shape}"]
    if motion is not None and not np.allclose(written.points, motion.points, equal_nan=True, rtol=1e-5, atol=1e-3):
        return ["output differs from the in-process decode"]
    return []


def check_mutant(kind: str, data: bytes) -> Result:
    """Run decode and verify on ``data`` in a fresh directory; list every deviation."""
    in_process, motion = _in_process(data)
    ok = in_process == "decoded"
    with tempfile.TemporaryDirectory(prefix="bstc-cli-mut-") as tmp:
        work = Path(tmp)
        (work / "mutant.bst").write_bytes(data)
        dec = run_cli(["decode", "mutant.bst", "out.c3d"], work)
        problems = _stderr_problems("decode", dec, ok)
        problems += _output_problems(work / "out.c3d", motion, dec.returncode)
        (work / "out.c3d").unlink(missing_ok=True)
        ver = run_cli(["verify", "mutant.bst"], work)
        problems += _stderr_problems("verify", ver, ok)
        left = sorted(p.name for p in work.iterdir() if p.name != "mutant.bst")
        if left:
            problems.append(f"files left behind: {left}")
    return Result(kind, in_process, dec.returncode, ver.returncode, problems)


def run(count: int, seed: int, report: Callable[[int, Result], None] | None = None) -> list[Result]:
    """Check ``count`` mutants (kinds in turn) of the base file."""
    rng = random.Random(seed)
    base = base_file()
    parsed = mutate.parse_seed(base)
    results = []
    for i in range(count):
        kind = KINDS[i % len(KINDS)]
        result = check_mutant(kind, mutant(kind, base, parsed, rng))
        results.append(result)
        if report:
            report(i, result)
    return results


def summary(results: list[Result]) -> str:
    """Counts per kind, outcome and exit status, then every problem."""
    lines = [f"{len(results)} mutants"]
    table = Counter((r.kind, r.in_process, r.decode_status, r.verify_status) for r in results)
    for (kind, in_process, dec, ver), n in sorted(table.items()):
        lines.append(f"  {n:4d}  {kind:8s}  in-process {in_process:10s}  decode exit {dec}  verify exit {ver}")
    bad = [r for r in results if r.problems]
    lines.append(f"{len(bad)} with problems")
    for r in bad:
        lines.extend(f"  [{r.kind}] {p}" for p in r.problems)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=300, help="number of mutants (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = parser.parse_args(argv)
    start = time.time()

    def report(i: int, r: Result) -> None:
        if r.problems or (i + 1) % 25 == 0:
            print(f"{i + 1}/{args.count} {time.time() - start:.0f}s {r.kind} {r.in_process} {r.problems}", flush=True)

    results = run(args.count, args.seed, report)
    print(summary(results))
    print(f"{time.time() - start:.0f} s")
    return 1 if any(r.problems for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
