"""Sweep one of the encoder's step rules or choices and print the file sizes it gives (issue 28's A/B).

    python tools/rule_sweep.py rounding 0.4,0.3,0.35,0.45
    python tools/rule_sweep.py basis_factor 1,0.7,1.4,2 --recordings qualisys,vicon_analogs,optotrak
    python tools/rule_sweep.py adaptive 1,0
    python tools/rule_sweep.py rdo 1,0
    python tools/rule_sweep.py rdo_weight 0.1155,0.09,0.14,0.17

A rule is a default of :class:`bstcodec.model.encoder.Plan` (``rounding``: the coefficient
quantiser's dead-zone offset; ``basis_factor``: the basis columns' step factor) or, 1 or 0, of
:class:`bstcodec.model.budget.ModelChoice` (``adaptive``: adaptive segment lengths beside the
uniform ones; ``rdo``: the chosen plan solved again with the rate–distortion quantiser) or a constant
of :mod:`bstcodec.model.encoder` (``rdo_weight``: RDO_WEIGHT, the rate–distortion quantiser's price of
a bit). Each value is set as the default, and each recording's points (without analogs and
parameters) are encoded at 0.5, 1 and 2 mm without copy search. Printed: the sizes per value, and the geometric mean of
(size with the first value) / (size with this one): above 1, this value gives smaller files.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

import bstcodec  # noqa: E402
from bstcodec.model import budget, encoder  # noqa: E402
from tools import shared_recordings  # noqa: E402

TARGETS_MM = (0.5, 1.0, 2.0)
#: Each rule and the class whose default it is.
RULES = {
    "rounding": encoder.Plan,
    "basis_factor": encoder.Plan,
    "adaptive": budget.ModelChoice,
    "rdo": budget.ModelChoice,
    "rdo_weight": encoder,
}


def set_default(rule: str, value: float) -> None:
    """Make ``value`` the default of the field ``rule`` (a bool for ModelChoice's), or the constant."""
    owner = RULES[rule]
    if owner is encoder:
        setattr(encoder, rule.upper(), value)
        return
    names = [f.name for f in dataclasses.fields(owner) if f.default is not dataclasses.MISSING]
    defaults = list(owner.__init__.__defaults__)
    defaults[names.index(rule)] = bool(value) if owner is budget.ModelChoice else value
    owner.__init__.__defaults__ = tuple(defaults)


def sizes(motions: list[bstcodec.Motion]) -> list[int]:
    """Bytes of every recording at every target."""
    return [len(bstcodec.encode(m, rmse=t, find_copies=False)) for m in motions for t in TARGETS_MM]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rule", choices=RULES)
    parser.add_argument("values", help="comma-separated values, the first the reference")
    shared_recordings.add_option(parser)
    args = parser.parse_args(argv)
    motions = [shared_recordings.read(name) for name in shared_recordings.names(args.recordings)]
    values = [float(v) for v in args.values.split(",")]
    results = {}
    for value in values:
        set_default(args.rule, value)
        results[value] = sizes(motions)
    reference = results[values[0]]
    print(f"{args.rule}: {len(motions)} recordings x {len(TARGETS_MM)} targets")
    for value in values:
        gain = math.exp(sum(math.log(a / b) for a, b in zip(reference, results[value], strict=True)) / len(reference))
        print(f"  {value:g}: {sum(results[value])} bytes in all, reference / this = {gain:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
