"""Copy the benchmark results of ``docs/bench`` into README.md (or check that they agree).

The README's results are generated text: each block between ``<!-- bench:NAME -->``
and ``<!-- /bench:NAME -->`` is a section of a report in ``docs/bench``, as written by:

    python tools/bench.py --curves --out docs/bench          # bench.md
    python tools/bench.py --speed --out docs/bench           # speed.md
    python tools/lossless_bench.py --out docs/bench/lossless.md
    python tools/cli_speed.py --runs 3 --out docs/bench       # cli.md
    python tools/readme_results.py            # rewrite the README blocks
    python tools/readme_results.py --check    # exit 1 if they differ
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BENCH = ROOT / "docs" / "bench"

#: The run's timestamp in the report's run line (the README carries no dates; the report does).
RUN_DATE = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d(:\d\d)?, ")

#: README block -> (report file, first heading included, heading that ends it; None: to the end).
BLOCKS = {
    "run": ("bench.md", None, None),
    "size": ("bench.md", "## Summary", "## Achieved 3D RMSE (mm)"),
    "size-table": ("bench.md", "## Size at a target 3D RMSE: bytes (ratio)", "## Summary"),
    "lossless-peer": ("lossless.md", "# bstcodec --lossless against the per-stream peer (issue 27)", "Where the"),
    "cli": ("cli.md", "# The command line's wall times", None),
}


def section(text: str, start: str | None, stop: str | None) -> str:
    """The lines of ``text`` from heading ``start`` (excluded) to heading ``stop`` (excluded).

    Sub-headings in between become bold lines (the README has its own headings).
    """
    lines = text.splitlines()
    if start is None:  # the run line: the report's first line starting with a backtick, undated
        return RUN_DATE.sub("", next(line for line in lines if line.startswith("`")))
    begin = lines.index(start) + 1
    end = next((i for i in range(begin, len(lines)) if stop and lines[i].startswith(stop)), len(lines))
    body = [f"**{line[3:]}**" if line.startswith("## ") else line for line in lines[begin:end]]
    return "\n".join(body).strip("\n")


def render(readme: str) -> str:
    """``readme`` with every bench block replaced by the current reports."""
    for name, (report, start, stop) in BLOCKS.items():
        body = section((BENCH / report).read_text(encoding="utf-8"), start, stop)
        pattern = re.compile(rf"(<!-- bench:{name} -->\n)(?:.*?\n)?(<!-- /bench:{name} -->)", re.S)
        if not pattern.search(readme):
            raise SystemExit(f"README.md has no <!-- bench:{name} --> block")
        readme = pattern.sub(lambda m, body=body: m.group(1) + body + "\n" + m.group(2), readme)
    return readme


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if README.md differs from docs/bench")
    args = parser.parse_args()
    current = README.read_text(encoding="utf-8")
    wanted = render(current)
    if args.check:
        if wanted != current:
            print("README.md results differ from docs/bench: run python tools/readme_results.py", file=sys.stderr)
            return 1
        print("README.md results match docs/bench")
        return 0
    README.write_text(wanted, encoding="utf-8")
    print("README.md results rewritten from docs/bench")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
