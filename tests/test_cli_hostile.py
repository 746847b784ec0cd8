"""The command line on damaged and hostile .bst files: exit 2, one stderr line, no traceback, no output.

A small sample of what ``tools/fuzz/cli_mutations.py`` runs a few hundred
times (each CLI call starts a Python process, ~0.5 s), plus the fixed cases of
the issue: an empty file, random bytes, a C3D renamed to .bst.
"""

from __future__ import annotations

import random

import pytest

from bstcodec.io.samples import SMALL_SAMPLE
from tools.fuzz import cli_mutations, mutate

#: Mutants per kind (bit flip, truncation, CRC-valid chunk edit, CRC-valid symbol edit).
PER_KIND = 4
SEED = 20261213


@pytest.fixture(scope="module")
def base() -> tuple[bytes, list[mutate.SeedChunk]]:
    data = cli_mutations.base_file()
    return data, mutate.parse_seed(data)


@pytest.mark.parametrize("kind", cli_mutations.KINDS)
def test_mutants_are_refused_in_one_line(base, kind):
    data, parsed = base
    rng = random.Random(f"{SEED}-{kind}")
    for _ in range(PER_KIND):
        result = cli_mutations.check_mutant(kind, cli_mutations.mutant(kind, data, parsed, rng))
        assert not result.problems, result


@pytest.mark.parametrize(
    "name, make",
    [
        ("empty", lambda: b""),
        ("random", lambda: random.Random(SEED).randbytes(300)),
        ("c3d-renamed", SMALL_SAMPLE.read_bytes),
    ],
)
def test_fixed_hostile_inputs(name, make):
    result = cli_mutations.check_mutant(name, make())
    assert result.in_process == "refused"
    assert not result.problems, result
    assert (result.decode_status, result.verify_status) == (2, 2)
