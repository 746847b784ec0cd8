"""Threads: single-threaded BLAS around the codec's work, and a decode's large steps in parallel.

OpenBLAS's worker threads spin-wait: when another process holds a core (a
batch run with ``--jobs``, a busy machine), a small matrix product that takes
2 ms single-threaded was measured to stall for 200-500 ms. The codec's
matrices are small (3P x 3P), so BLAS runs one thread per call.

The codec instead runs its own threads, up to :func:`thread_count`, which
wait without spinning: the synthesis of a long segment (an inverse DCT and a
product of F x Ks by Ks x 3P) in independent parts (:func:`run_parts`), and
a file's coefficients decoded while the rest of it is read (:class:`Background`).
Batch workers, one process per file, use one thread each.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import contextvars
import functools
import os
from collections.abc import Callable, Iterator
from typing import TypeVar

F = TypeVar("F", bound=Callable)

#: Most threads the codec uses by default (when the machine has that many cores).
MAX_THREADS = 2
#: Work (multiply-adds) a part must have, about half a millisecond: handing a part to a thread
#: costs tens of microseconds.
MIN_WORK_PER_PART = 10_000_000
#: The environment variable that sets the number of threads (1: everything on the calling thread).
THREADS_ENV = "BSTC_THREADS"

_setting: list[int | None] = [None]


@functools.cache
def _controller():
    """threadpoolctl's view of the loaded BLAS libraries (None without threadpoolctl).

    Finding the libraries scans the process's shared objects (about 0.5 ms): done once.
    """
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return None
    return ThreadpoolController()


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (no-op without threadpoolctl)."""
    controller = _controller()
    if controller is None:  # pragma: no cover
        yield
        return
    with controller.limit(limits=1, user_api="blas"):
        yield


def one_blas_thread(fn: F) -> F:
    """Decorator: run ``fn`` under :func:`single_threaded`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with single_threaded():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def set_threads(n: int | None) -> None:
    """Use ``n`` threads from now on (None: the default of :func:`thread_count`)."""
    if n is not None and n < 1:
        raise ValueError("the number of threads must be at least 1")
    _setting[0] = n


def thread_count() -> int:
    """Threads the codec may use: :func:`set_threads`, else ``BSTC_THREADS``, else the usable
    cores up to MAX_THREADS."""
    if _setting[0] is not None:
        return _setting[0]
    value = os.environ.get(THREADS_ENV, "")
    if value.isdigit() and int(value) >= 1:
        return int(value)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(MAX_THREADS, usable))


@functools.cache
def _pool(workers: int, purpose: str) -> concurrent.futures.ThreadPoolExecutor:
    """The threads of one purpose (parts, background): one never waits on the other's queue."""
    return concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"bstcodec-{purpose}")


def parts(n_items: int, work: int) -> int:
    """How many parts to split ``n_items`` items holding ``work`` multiply-adds into."""
    if work < 2 * MIN_WORK_PER_PART or n_items < 2:
        return 1
    return max(1, min(thread_count(), n_items, work // MIN_WORK_PER_PART))


def run_parts(fn: Callable[[int, int], None], n_items: int, work: int) -> None:
    """Call ``fn(start, stop)`` on consecutive ranges covering 0 .. n_items, in parallel threads.

    ``fn`` must release the GIL to gain anything (numpy products and scipy
    transforms do) and write only its own range of the output.
    """
    n = parts(n_items, work)
    bounds = [n_items * i // n for i in range(n + 1)]
    if n == 1:
        fn(0, n_items)
        return
    others = [_pool(n - 1, "parts").submit(fn, a, b) for a, b in zip(bounds[1:-1], bounds[2:], strict=True)]
    fn(bounds[0], bounds[1])
    for f in others:
        f.result()


class Background:
    """``fn(*args)`` run in another thread, in a copy of the caller's context (numpy's error state,
    the symbol budget), or at once when :func:`thread_count` is 1.

    Either way an exception ``fn`` raises is raised by :meth:`result`, so the caller decides which
    of its own errors and ``fn``'s comes first.
    """

    def __init__(self, fn: Callable, *args: object):
        context = contextvars.copy_context()
        self._future = None
        self._value = self._error = None
        if thread_count() > 1:
            self._future = _pool(1, "background").submit(context.run, fn, *args)
            return
        try:
            self._value = context.run(fn, *args)
        except Exception as exc:  # noqa: BLE001 - kept for result(), as a thread would keep it
            self._error = exc

    def wait(self) -> None:
        """Wait until ``fn`` has finished (raising nothing)."""
        if self._future is not None:
            concurrent.futures.wait([self._future])

    def result(self) -> object:
        """What ``fn`` returned; raises what it raised."""
        if self._future is not None:
            return self._future.result()
        if self._error is not None:
            raise self._error
        return self._value
