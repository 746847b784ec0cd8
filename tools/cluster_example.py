"""Encode a batch of recordings with a task engine: Dask, Ray, or plain ``concurrent.futures``.

The same batch as ``bstc encode INPUT... --out DIR --rmse 2mm --jobs N``: the same planning
(:func:`bstcodec.apps.batch.plan`), the same per-file function (:func:`bstcodec.apps.batch.encode_file`,
which resumes, never raises for a bad file and returns a picklable result), the same report
lines, summary table and exit status. Only the engine that maps the function over the files
changes. Runs locally as it is; ``docs/cluster.md`` shows what to change for a real cluster
(one line: where the scheduler is).

Usage::

    python tools/cluster_example.py INPUT... --out DIR [--rmse 2mm] [--engine auto|dask|ray|futures] [--workers N]

``--engine auto`` (the default) uses Dask when it is installed (``pip install 'bstcodec[cluster]'``)
and otherwise falls back to ``concurrent.futures``, saying so on stderr.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import sys
from collections.abc import Sequence

from bstcodec.apps.batch import (
    RECORDING_SUFFIXES,
    FileResult,
    encode_file,
    exit_status,
    plan,
    report_lines,
    run_files,
    summary_table,
)
from bstcodec.errors import EXIT_BAD_INPUT, EXIT_OK

ENGINES = ("auto", "dask", "ray", "futures")
#: Dask partitions per worker: small partitions keep the workers busy when file sizes differ.
PARTITIONS_PER_WORKER = 4
DEFAULT_WORKERS = 2
#: How to install each engine.
INSTALL = {"dask": "'bstcodec[cluster]'", "ray": "ray"}

Pairs = Sequence[tuple[str, str]]


def with_dask(pairs: Pairs, options: dict, workers: int) -> list[FileResult]:
    """Map :func:`encode_file` over the pairs with a Dask bag (local process scheduler).

    On a cluster, create a ``dask.distributed.Client("tcp://scheduler:8786")`` first and drop
    ``scheduler=``: ``compute()`` then runs on the cluster's workers.
    """
    import dask.bag as db

    bag = db.from_sequence(pairs, npartitions=max(1, min(len(pairs), workers * PARTITIONS_PER_WORKER)))
    return list(bag.starmap(encode_file, **options).compute(scheduler="processes", num_workers=workers))


def with_ray(pairs: Pairs, options: dict, workers: int) -> list[FileResult]:
    """Map :func:`encode_file` over the pairs with Ray tasks (a local Ray instance).

    On a cluster, use ``ray.init(address="auto")`` (or the head node's address) instead.
    """
    import ray

    ray.init(num_cpus=workers, include_dashboard=False, ignore_reinit_error=True)
    try:
        task = ray.remote(encode_file)
        return ray.get([task.remote(src, dst, **options) for src, dst in pairs])
    finally:
        ray.shutdown()


def with_futures(pairs: Pairs, options: dict, workers: int) -> list[FileResult]:
    """Map :func:`encode_file` over the pairs with worker processes on this machine."""
    return run_files(functools.partial(encode_file, **options), pairs, jobs=workers)


RUNNERS = {"dask": with_dask, "ray": with_ray, "futures": with_futures}


def choose_engine(name: str) -> str:
    """The engine to use: ``auto`` is Dask when installed, else ``futures`` (said on stderr)."""
    if name != "auto":
        if name != "futures" and importlib.util.find_spec(name) is None:
            raise SystemExit(f"cluster_example: {name} is not installed (pip install {INSTALL[name]})")
        return name
    if importlib.util.find_spec("dask") is not None:
        return "dask"
    print(
        "cluster_example: dask is not installed (pip install 'bstcodec[cluster]'); "
        "falling back to concurrent.futures on this machine",
        file=sys.stderr,
    )
    return "futures"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="+", help="recording files, directories or quoted glob patterns")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--rmse", default="2mm", help="3D RMSE budget (default 2mm)")
    parser.add_argument("--engine", choices=ENGINES, default="auto", help="task engine (default: dask if installed)")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS, help="local worker processes (default 2)")
    parser.add_argument("-f", "--force", action="store_true", help="redo files whose output exists")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the batch; return the exit status of ``bstc encode --out`` (0, or the worst failure's)."""
    args = build_parser().parse_args(argv)
    engine = choose_engine(args.engine)
    pairs, unmatched = plan(args.inputs, args.out, ".bst", RECORDING_SUFFIXES)
    for pattern in unmatched:
        print(f"bstc: {pattern}: error: no such file, directory or match", file=sys.stderr)
    options = {"rmse": args.rmse, "force": args.force}
    results = RUNNERS[engine](pairs, options, args.workers) if pairs else []
    for result in results:
        for line in report_lines(result):
            print(line, file=sys.stderr)
    print(f"engine {engine}: {len(results)} files into {args.out}")
    print(summary_table(results))
    return max(exit_status(results), EXIT_BAD_INPUT if unmatched else EXIT_OK)


if __name__ == "__main__":
    raise SystemExit(main())
