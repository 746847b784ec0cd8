"""``.ci/run`` runs the README's set-up commands verbatim and in the README's order (issue 25).

The README's quick start gives two commands (install and demo, then an editable install and the
tests); run in that order in one venv, the first once broke the second. CI runs both, so it must
keep running what the README says.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_setup_commands() -> list[str]:
    """The README's indented ``python -m pip ...`` command lines of its quick start, in order."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^ {4}(python -m pip .+?)\s*$", quick_start, flags=re.MULTILINE)


def test_ci_runs_the_readme_setup_commands_in_order():
    commands = _readme_setup_commands()
    assert len(commands) >= 2, f"the README's quick start gives {commands}"
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    positions = []
    for command in commands:
        assert command in ci_lines, f".ci/run does not run the README's {command!r} verbatim"
        positions.append(ci_lines.index(command))
    assert positions == sorted(positions), ".ci/run runs the README's commands in another order"
    # the demo's output folder is removed before the tests and git see it
    demo = next(i for i, c in zip(positions, commands, strict=True) if "bstc demo" in c)
    assert any("rm -rf bstc-demo" in line for line in ci_lines[demo + 1 : positions[-1]])
