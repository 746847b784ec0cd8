"""Coverage-guided fuzzing of ``bstcodec.decode`` with atheris (libFuzzer).

Modes (``--mode=``):

``raw``
    the fuzzer input is the ``.bst`` file itself (container parser, CRCs,
    signature; seeds: real files).
``chunk``
    the input is a recipe (read through ``atheris.FuzzedDataProvider``): a
    seed file, then byte edits of chunk payloads and edits of the chunk
    sequence; every CRC is recomputed, so the payload parsers are reached.
``symbol``
    the recipe re-encodes the rANS symbol blocks of a seed with edited
    values, counts and tables (plus some HEAD and prefix byte edits): valid
    entropy-coded streams that declare hostile things.
``all``
    the first input byte picks one of the three.

The property (``tools/fuzz/oracle.py``): a decode returns a well-formed
Motion or raises ``bstcodec.BstError``, within 1 s, without warnings, and
the process's resident memory grows by at most 64 x input size + 64 MiB
during the decode (checked whenever the decode raises the peak RSS). A hard address
space cap (``--max-gib``, default 4) turns runaway allocations into a
``MemoryError`` finding instead of swapping the machine.

By default findings are *collected*: the decoder input of each new finding
signature is written to ``--findings`` (the smallest one seen is kept) and
fuzzing goes on. ``--strict`` raises instead, so libFuzzer stops, writes
``crash-*`` and can minimise it (``-minimize_crash=1``). Hangs past libFuzzer's
``-timeout`` and its ``-rss_limit_mb`` still stop the run with a ``timeout-*``
/ ``oom-*`` file. See ``tools/fuzz/README.md`` for the commands.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: timings are honest and the machine is shared


def _help() -> None:
    """``-h``/``--help``: the harness's own options, printed without importing atheris."""
    parser = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Every other argument goes to libFuzzer (its own options: -help=1).",
    )
    parser.add_argument("--mode", choices=("raw", "chunk", "symbol", "all"), default="all")
    parser.add_argument("--seeds", metavar="DIR", help="seed .bst files (default: tools/fuzz/work/seeds)")
    parser.add_argument("--findings", metavar="DIR", help="where findings go (default: tools/fuzz/work/findings)")
    parser.add_argument("--max-gib", metavar="N", type=float, default=4, help="address-space cap in GiB (default 4)")
    parser.add_argument("--strict", action="store_true", help="raise on the first finding, so libFuzzer writes crash-*")
    parser.parse_known_args()


if __name__ == "__main__" and {"-h", "--help"} & set(sys.argv[1:]):
    _help()

import atheris  # noqa: E402

with atheris.instrument_imports(include=["bstcodec"]):
    import bstcodec  # noqa: F401
    import bstcodec.codec  # noqa: F401
    import bstcodec.coding.entropy  # noqa: F401
    import bstcodec.coding.tablemodel  # noqa: F401
    import bstcodec.format.binary  # noqa: F401
    import bstcodec.format.bitstream  # noqa: F401
    import bstcodec.format.container  # noqa: F401
    import bstcodec.model.bases  # noqa: F401
    import bstcodec.model.bilinear  # noqa: F401

HERE = Path(__file__).resolve().parent
sys.path.append(str(HERE.parents[1]))

from tools.fuzz import mutate, oracle  # noqa: E402

MODES = ("raw", "chunk", "symbol")
DEFAULT_SEEDS = HERE / "work" / "seeds"
DEFAULT_FINDINGS = HERE / "work" / "findings"
#: Hard cap on the address space of the fuzzing process (GiB).
DEFAULT_MAX_GIB = 4
#: Statistics are rewritten every this many executions.
STATS_EVERY = 2000
#: One structured input in this many decodes only a frame range (``decode(frames=...)``).
FRAMES_ONE_IN = 8


class Finding(Exception):
    """Raised in ``--strict`` mode so that libFuzzer records the input."""


class Harness:
    """State of one fuzzing process: seeds, options, statistics, saved findings."""

    def __init__(self, mode: str, seeds: list[bytes], findings: Path, strict: bool) -> None:
        self.mode = mode
        self.raw_seeds = seeds
        self.seeds = [mutate.parse_seed(s) for s in seeds]
        self.findings = findings
        self.strict = strict
        self.counts: dict[str, int] = {"decoded": 0, "refused": 0, "finding": 0}
        self.signatures: dict[str, dict] = {}
        self.started = time.time()

    # ------------------------------------------------------------------ inputs
    def build(self, data: bytes) -> tuple[str, bytes, slice | None]:
        """(mode used, decoder input, frame range) for one fuzzer input."""
        mode = self.mode
        if mode == "all":
            if not data:
                return "raw", data, None
            mode, data = MODES[data[0] % len(MODES)], data[1:]
        if mode == "raw":
            return mode, data, None
        fdp = atheris.FuzzedDataProvider(data)
        choices = mutate.ProviderChoices(fdp)
        seed = self.seeds[choices.int(0, len(self.seeds) - 1)]
        frames = None
        if choices.int(0, FRAMES_ONE_IN - 1) == 0:
            a = choices.int(0, 64)
            frames = slice(a, a + choices.int(0, 64))
        mutant = mutate.mutate_chunks(seed, choices) if mode == "chunk" else mutate.mutate_symbols(seed, choices)
        return mode, mutant, frames

    # ------------------------------------------------------------------ one execution
    def test_one_input(self, data: bytes) -> None:
        """Build the decoder input, decode it, check time, memory and outcome, record a finding."""
        mode, bst, frames = self.build(data)
        before, start_rss = _maxrss(), _current_rss()
        outcome = oracle.run_decode(bst, frames)
        after = _maxrss()
        # The high-water mark moved during this decode, so it is this decode's peak.
        if not outcome.is_finding and after > before and after - start_rss > oracle.memory_bound(len(bst)):
            grew = (after - start_rss) >> 20
            outcome = oracle.Outcome("finding", outcome.seconds, "memory", f"RSS grew by {grew} MiB during the decode")
        self.counts[outcome.kind] += 1
        if outcome.is_finding:
            self.record(mode, bst, frames, outcome)
        total = sum(self.counts.values())
        if total % STATS_EVERY == 0:
            self.write_stats()

    def record(self, mode: str, bst: bytes, frames: slice | None, outcome: oracle.Outcome) -> None:
        """Keep the smallest decoder input of each finding signature."""
        sig = outcome.signature
        entry = self.signatures.setdefault(sig, {"count": 0, "size": None, "file": None})
        entry["count"] += 1
        if entry["size"] is None or len(bst) < entry["size"]:
            name = f"{_slug(sig)}-{hashlib.sha1(bst).hexdigest()[:10]}.bst"
            self.findings.mkdir(parents=True, exist_ok=True)
            if entry["file"]:
                (self.findings / entry["file"]).unlink(missing_ok=True)
            (self.findings / name).write_bytes(bst)
            entry.update(size=len(bst), file=name, mode=mode, detail=outcome.detail[:300], frames=_frames(frames))
            print(f"#FINDING {sig} ({mode}, {len(bst)} bytes): {outcome.detail[:200]}", file=sys.stderr, flush=True)
            self.write_stats()
        if self.strict:
            raise Finding(f"{sig}: {outcome.detail}") from outcome.error

    def write_stats(self) -> None:
        stats = {
            "mode": self.mode,
            "seconds": round(time.time() - self.started, 1),
            "executions": sum(self.counts.values()),
            "outcomes": self.counts,
            "findings": self.signatures,
            "max_rss_mib": _maxrss() >> 20,
        }
        self.findings.mkdir(parents=True, exist_ok=True)
        path = self.findings / f"stats-{self.mode}-{os.getpid()}.json"
        path.write_text(json.dumps(stats, indent=1, sort_keys=True))


_PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def _maxrss() -> int:
    """Peak resident set size of the process so far (bytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _current_rss() -> int:
    """Resident set size now (bytes), from /proc/self/statm."""
    with open("/proc/self/statm", "rb") as fh:
        return int(fh.read().split()[1]) * _PAGE_BYTES


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-")[:60]


def _frames(frames: slice | None) -> list[int] | None:
    return None if frames is None else [frames.start, frames.stop]


def _take_option(argv: list[str], name: str, default: str | None = None) -> str | None:
    """Remove ``--name=value`` from ``argv`` (libFuzzer must not see it) and return the value."""
    prefix = f"--{name}="
    for arg in list(argv):
        if arg.startswith(prefix):
            argv.remove(arg)
            return arg[len(prefix) :]
        if arg == f"--{name}":
            argv.remove(arg)
            return "1"
    return default


def _cap_address_space(gib: float) -> None:
    limit = int(gib * (1 << 30))
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))


def main() -> None:
    argv = list(sys.argv)
    mode = _take_option(argv, "mode", "all")
    if mode not in (*MODES, "all"):
        raise SystemExit(f"--mode must be one of {', '.join((*MODES, 'all'))}")
    seed_dir = Path(_take_option(argv, "seeds", str(DEFAULT_SEEDS)))
    findings = Path(_take_option(argv, "findings", str(DEFAULT_FINDINGS)))
    strict = _take_option(argv, "strict") is not None
    max_gib = float(_take_option(argv, "max-gib", str(DEFAULT_MAX_GIB)))
    seeds = [p.read_bytes() for p in sorted(seed_dir.glob("*.bst"))]
    if not seeds:
        raise SystemExit(f"no seeds in {seed_dir}: run tools/fuzz/make_corpus.py first")
    harness = Harness(mode, seeds, findings, strict)
    for data in harness.raw_seeds:  # warm-up: caches (token tables, models) count in the baseline
        oracle.run_decode(data)
    _cap_address_space(max_gib)
    atheris.Setup(argv, harness.test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
