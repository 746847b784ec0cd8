"""Read damaged recordings in every input format and check how the readers refuse them.

    python tools/fuzz/input_mutations.py --count 3000          # a few minutes
    python tools/fuzz/input_mutations.py --count 24 --seed 1   # what tests/test_input_mutations.py does

The base is the bundled Optotrak sample cut to its first frames and markers,
written by ``bstcodec.write`` as C3D, TRC, CSV, ``.npy``, ``.npz`` and ``.h5``.
Each mutant (bit flips, a truncation, inserted bytes, or boundary bytes in the
first KiB, the formats' headers; formats in turn; a ``.bst`` one is a C3D mutant stored in a
``.bst``, spec §19, whose decode reads it as a C3D) is read with
``bstcodec.read(path, rate=100)`` in a forked child under a time limit and an
address-space cap. The read must return a Motion or raise a
:class:`bstcodec.BstError` (warnings are allowed: a damaged file may be read
with a warning, e.g. a truncated C3D). Any other exception, a timeout (ezc3d
looped forever on some damaged parameter sections) or a ``MemoryError`` (a
damaged array header claiming gigabytes) is a problem.
"""

from __future__ import annotations

import argparse
import multiprocessing
import random
import resource
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

import bstcodec  # noqa: E402
from bstcodec.format import container, stored  # noqa: E402
from bstcodec.format.bitstream import read_head  # noqa: E402
from bstcodec.format.values import Header  # noqa: E402
from bstcodec.io.samples import SMALL_SAMPLE  # noqa: E402

#: Suffixes of the base files: every format ``bstcodec.read`` takes; a ``.bst`` mutant is a mutant of the
#: C3D stored in a ``.bst`` (FILE, spec §19: its decode reads the C3D; tools/fuzz/ fuzzes the others).
STORED = ".bst"
SUFFIXES = (".c3d", ".trc", ".csv", ".npy", ".npz", ".h5", STORED)
#: Frames and markers of the base recording (small, so that a read takes milliseconds).
BASE_FRAMES, BASE_MARKERS = 6, 3
#: Frame rate given to the readers (.npy holds none).
RATE_HZ = 100.0
KINDS = ("bitflip", "truncate", "insert", "boundary")
#: Bytes at the start of a file where the "boundary" mutants write (the formats' headers).
HEADER_BYTES = 1024
#: Values the "boundary" mutants write: zero, all ones, the signed limits, digits and separators.
BOUNDARY_BYTES = (0x00, 0xFF, 0x7F, 0x80, ord("9"), ord(","), ord("\t"), ord("\n"), ord("-"))
#: A read taking longer than this is killed and reported (seconds; a base file reads in milliseconds).
CALL_TIMEOUT_S = 20.0
#: Address space of the child that reads a mutant: a runaway allocation becomes a MemoryError.
MAX_ADDRESS_BYTES = 4 << 30
OUTCOME_TIMEOUT, OUTCOME_READ, OUTCOME_REFUSED = "timeout", "read", "refused"


def base_files(directory: Path) -> dict[str, bytes]:
    """Write the base recording in every format into ``directory``; suffix -> file bytes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.TruncatedInputWarning)  # the sample declares 1149 frames, holds 29
        full = bstcodec.read(SMALL_SAMPLE)
    motion = bstcodec.Motion(
        points=full.points[:BASE_FRAMES, :BASE_MARKERS].copy(),
        labels=full.labels[:BASE_MARKERS],
        rate=full.rate,
        first_frame=full.first_frame,
        units=full.units,
    )
    out = {}
    for suffix in (s for s in SUFFIXES if s != STORED):
        path = directory / f"base{suffix}"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", bstcodec.DataLossWarning)
            bstcodec.write(motion, path)
        out[suffix] = path.read_bytes()
    out[STORED] = out[".c3d"]  # (mutated as a C3D, then stored: see stored_file)
    return out


def stored_file(c3d_bytes: bytes, head: Header) -> bytes:
    """A stored ``.bst`` (spec §19) holding ``c3d_bytes`` behind ``head`` (the base C3D's HEAD, so that a
    mutant the C3D reader still reads decodes, and one it reads otherwise is refused against HEAD)."""
    return stored.file(head, stored.payload(c3d_bytes, 0, 0, 0, (stored.FILTER_NONE,)))


def _stored_head(c3d_bytes: bytes, directory: Path) -> Header:
    path = directory / "head.c3d"
    path.write_bytes(c3d_bytes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = bstcodec.encode(bstcodec.read(path), lossless=True)
    return read_head(next(container.iter_chunks(data)))


def mutant(kind: str, base: bytes, rng: random.Random) -> bytes:
    """One mutant of ``base`` of the given kind."""
    data = bytearray(base)
    if kind == "bitflip":
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == "truncate":
        del data[rng.randrange(len(data)) :]
    elif kind == "insert":
        at = rng.randrange(len(data))
        data[at:at] = rng.randbytes(rng.randint(1, 16))
    else:
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(min(len(data), HEADER_BYTES))] = rng.choice(BOUNDARY_BYTES)
    return bytes(data)


def read_outcome(path: Path) -> str:
    """``bstcodec.read(path)`` in this process: "read", "refused" or "crashed (Type: message)"."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            bstcodec.read(path, rate=RATE_HZ)
        return OUTCOME_READ
    except bstcodec.BstError:
        return OUTCOME_REFUSED
    except Exception as exc:  # noqa: BLE001 - the finding being looked for
        return f"crashed ({type(exc).__name__}: {str(exc)[:120]})"


def _child(path: Path, connection) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MAX_ADDRESS_BYTES, MAX_ADDRESS_BYTES))
    connection.send(read_outcome(path))


def isolated_outcome(path: Path) -> str:
    """:func:`read_outcome` in a forked child under the time limit and the address-space cap."""
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(target=_child, args=(path, sender))
    child.start()
    sender.close()
    if not receiver.poll(CALL_TIMEOUT_S):
        child.kill()
        child.join()
        return OUTCOME_TIMEOUT
    try:
        outcome = receiver.recv()
    except EOFError:  # the child died without a word (a signal)
        outcome = None
    child.join()
    return outcome if outcome is not None else f"crashed (exit status {child.exitcode})"


@dataclass
class Result:
    """How one mutant was read; a problem unless ``outcome`` is "read" or "refused"."""

    suffix: str
    kind: str
    outcome: str

    @property
    def problem(self) -> bool:
        return self.outcome not in (OUTCOME_READ, OUTCOME_REFUSED)


def run(count: int, seed: int, keep: Path | None = None) -> list[Result]:
    """Read ``count`` mutants (formats and kinds in turn); problem mutants are copied into ``keep``."""
    rng = random.Random(seed)
    results = []
    with tempfile.TemporaryDirectory(prefix="bstc-input-mut-") as tmp:
        work = Path(tmp)
        bases = base_files(work)
        head = _stored_head(bases[".c3d"], work)
        for i in range(count):
            suffix = SUFFIXES[i % len(SUFFIXES)]
            kind = KINDS[(i // len(SUFFIXES)) % len(KINDS)]
            path = work / f"mutant{suffix}"
            data = mutant(kind, bases[suffix], rng)
            path.write_bytes(stored_file(data, head) if suffix == STORED else data)
            result = Result(suffix, kind, isolated_outcome(path))
            results.append(result)
            if result.problem and keep is not None:
                keep.mkdir(parents=True, exist_ok=True)
                (keep / f"problem-{i}{suffix}").write_bytes(path.read_bytes())
    return results


def summary(results: list[Result]) -> str:
    """Counts per format, kind and outcome, then every problem."""
    lines = [f"{len(results)} mutants"]
    table = Counter((r.suffix, r.kind, r.outcome if not r.problem else "PROBLEM") for r in results)
    for (suffix, kind, outcome), n in sorted(table.items()):
        lines.append(f"  {n:5d}  {suffix:5s} {kind:9s} {outcome}")
    bad = [r for r in results if r.problem]
    lines.append(f"{len(bad)} with problems")
    lines.extend(f"  [{r.suffix} {r.kind}] {r.outcome}" for r in bad)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=600, help="number of mutants (default 600)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--keep", type=Path, help="directory to copy the problem mutants into")
    args = parser.parse_args(argv)
    start = time.time()
    results = run(args.count, args.seed, args.keep)
    print(summary(results))
    print(f"{time.time() - start:.0f} s")
    return 1 if any(r.problem for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
