"""Where a decode's time goes between its two threads: each part of its parallel steps, timed.

    python tools/thread_trace.py                         # the speed recording, 200 decodes
    python tools/thread_trace.py path/to/file.c3d --rounds 100
    python tools/thread_trace.py path/to/file.bst

The decode's large steps (the inverse DCT and the basis product, and a gappy file's runs)
run in the parts of :func:`bstcodec.threads.run_parts`: the first on the calling thread,
the second on a worker. This tool wraps ``run_parts`` so that each part records how long
it ran and on which thread, decodes ``--rounds`` times, and prints the decodes in quarters
by decode time: per quarter the median decode time and the median time of the parts that
ran on the calling thread and on the worker (summed over the decode's steps). The parts
of a step hold equal work, so a calling-thread part that takes longer than the worker's
says that this thread's core ran slower during the decode, not that the code did more.

A folder (default: the shared recordings) stands for the 5000-frame speed recording of
``tools/bench.py --speed``, encoded at 2 mm without copy search, as that tool times it; a
C3D file is encoded at 2 mm with the defaults; a ``.bst`` file is decoded as it is.
Machines are noisy: this is a tool, not a test of speed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEFAULT_INPUT = ROOT.parent / "shared" / "data" / "mocap"
#: The RMSE budget of the encodes (mm), as ``bstc encode --rmse 2mm``.
RMSE_MM = 2.0
#: Untimed decodes first: compiled loops loaded, the threads started, the caches warm.
WARMUP = 5
#: The decodes are reported in this many groups, from the fastest to the slowest.
GROUPS = 4


@dataclass
class Decode:
    """One traced decode: its time and its parts' times by thread (seconds)."""

    total: float = 0.0
    calling: float = 0.0
    worker: float = 0.0
    parts: list[tuple[bool, float]] = field(default_factory=list)


def file_bytes(source: Path) -> tuple[str, bytes]:
    """(description, .bst bytes) of a folder (the speed recording), a recording or a .bst file."""
    import bstcodec

    if source.is_dir():
        from tools.ab_speed import load_bench

        motion = load_bench().speed_recording(source)
        return "speed recording (5000 frames, no copy search)", bstcodec.encode(motion, rmse=RMSE_MM, find_copies=False)
    if source.suffix.lower() == ".bst":
        return source.name, source.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = bstcodec.read(source)
    motion.extras = None
    return source.name, bstcodec.encode(motion, rmse=RMSE_MM)


def traced_decodes(data: bytes, rounds: int) -> tuple[list[Decode], object]:
    """``rounds`` decodes of ``data`` with every :func:`bstcodec.threads.run_parts` part timed; and the
    last decode's Motion (the same as an untraced decode's: the wrapper only reads the clock)."""
    import bstcodec
    from bstcodec import threads

    original = threads.run_parts
    current = Decode()
    lock = threading.Lock()

    def run_parts(fn: Callable[[int, int], None], n_items: int, work: int, weights=None) -> None:
        caller = threading.get_ident()

        def timed(a: int, b: int) -> None:
            start = time.perf_counter()
            fn(a, b)
            seconds = time.perf_counter() - start
            with lock:
                current.parts.append((threading.get_ident() == caller, seconds))

        original(timed, n_items, work, weights)

    decoded = None
    out = []
    threads.run_parts = run_parts
    try:
        for i in range(WARMUP + rounds):
            current.parts.clear()
            start = time.perf_counter()
            decoded = bstcodec.decode(data)
            if i >= WARMUP:
                total = time.perf_counter() - start
                calling = sum(s for on_caller, s in current.parts if on_caller)
                worker = sum(s for on_caller, s in current.parts if not on_caller)
                out.append(Decode(total, calling, worker, list(current.parts)))
    finally:
        threads.run_parts = original
    return out, decoded


def input_parser(doc: str, rounds: int) -> argparse.ArgumentParser:
    """The arguments of this tool and of ``tools/rans_interleave.py``: what to decode, and how many times."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument(
        "input", nargs="?", type=Path, default=DEFAULT_INPUT, help="folder (speed recording), recording or .bst"
    )
    parser.add_argument("--rounds", type=int, default=rounds, help="timed decodes")
    return parser


def report(decodes: list[Decode]) -> list[str]:
    """A line per group of decodes by decode time: median decode, calling-thread and worker part times."""
    ordered = sorted(decodes, key=lambda d: d.total)
    lines = []
    for g in range(GROUPS):
        group = ordered[len(ordered) * g // GROUPS : len(ordered) * (g + 1) // GROUPS]
        if not group:
            continue
        total = statistics.median(d.total for d in group)
        calling = statistics.median(d.calling for d in group)
        worker = statistics.median(d.worker for d in group)
        share = f"{calling / worker:.2f}" if worker > 0 else "-"
        lines.append(
            f"quarter {g + 1} ({len(group)} decodes): decode {total * 1e3:6.2f} ms  parts on the calling thread "
            f"{calling * 1e3:5.2f} ms, on the worker {worker * 1e3:5.2f} ms  (calling / worker {share})"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = input_parser(__doc__, rounds=200)
    args = parser.parse_args(argv)
    import bstcodec.apps.allocator

    bstcodec.apps.allocator.keep_freed_memory()
    name, data = file_bytes(args.input)
    decodes, _ = traced_decodes(data, args.rounds)
    n_parts = statistics.median(len(d.parts) for d in decodes)
    print(f"{name}: {len(data)} bytes, {args.rounds} decodes, {n_parts:g} parts each, "
          f"{bstcodec.threads.thread_count()} threads")  # fmt: skip
    for line in report(decodes):
        print(line)
    totals = np.array([d.total for d in decodes])
    print(f"fastest {totals.min() * 1e3:.2f} ms, slowest {totals.max() * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
