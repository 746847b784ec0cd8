"""Threads: single-threaded BLAS around the codec's work, and a decode's large steps in parallel.

OpenBLAS's worker threads spin-wait: when another process holds a core (a
batch run with ``--jobs``, a busy machine), a small matrix product that takes
2 ms single-threaded was measured to stall for 200-500 ms. The codec's
matrices are small (3P x 3P), so BLAS runs one thread per call.

The codec instead runs its own threads, up to :func:`thread_count`, which
wait without spinning: the synthesis of a long segment (an inverse DCT and a
product of F x Ks by Ks x 3P) in independent parts (:func:`run_parts`), and
a file's mask and shape read while its coefficients are decoded (:class:`Background`).
Batch workers, one process per file, use one thread each.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

import numpy as np

F = TypeVar("F", bound=Callable)
T = TypeVar("T")
R = TypeVar("R")

#: Most threads the codec uses by default (when the machine has that many cores), and the most
#: parts a computation is split into, whatever the threads.
MAX_THREADS = 2
MAX_PARTS = MAX_THREADS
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
def _pool(workers: int, purpose: str):
    """The threads of one purpose (parts, background): one never waits on the other's queue.

    (concurrent.futures is imported here, on first use: ``bstc --help`` does not pay for it.)
    """
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"bstcodec-{purpose}")


# A forked child has none of its parent's threads: its pools must be new ones, or their work would never run.
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_pool.cache_clear)


def parts(n_items: int, work: int) -> int:
    """How many parts :func:`run_parts` splits ``n_items`` items holding ``work`` multiply-adds into.

    It depends on the work only, never on the threads: a product or a transform computed in parts
    can differ in its last bits from the same computation in one call (OpenBLAS picks its kernels
    by size), and the codec's output must not depend on the machine.
    """
    return max(1, min(MAX_PARTS, n_items, work // MIN_WORK_PER_PART))


def run_parts(fn: Callable[[int, int], None], n_items: int, work: int, weights: np.ndarray | None = None) -> None:
    """Call ``fn(start, stop)`` on the :func:`parts` consecutive ranges covering 0 .. n_items, on
    up to :func:`thread_count` threads (one: one after the other, on the calling thread).

    The ranges hold equal numbers of items, or with ``weights`` (one per item) about equal
    weight. ``fn`` must write only its own range of the output, and release the GIL to gain
    anything (numpy products and scipy transforms do).
    """
    n = parts(n_items, work)
    if weights is None:
        bounds = [n_items * i // n for i in range(n + 1)]
    else:
        cumulative = np.cumsum(weights)
        inner = np.searchsorted(cumulative, cumulative[-1] * np.arange(1, n) / n) + 1 if n > 1 else []
        bounds = [0, *(min(int(b), n_items) for b in inner), n_items]
    ranges = list(zip(bounds[:-1], bounds[1:], strict=True))
    workers = min(thread_count(), n) - 1
    others = [_pool(workers, "parts").submit(fn, a, b) for a, b in ranges[1:]] if workers else []
    for a, b in ranges if not workers else ranges[:1]:
        fn(a, b)
    for f in others:
        f.result()


def run_each(fn: Callable[[T], R], items: Sequence[T], side_by_side: bool = True) -> list[R | Exception]:
    """``fn(item)`` of every item, on up to :func:`thread_count` threads (the calling thread one of
    them; only that one unless ``side_by_side``), each thread taking the next item when it is done
    with one; in item order, what each returned or the Exception it raised.

    The items must be independent (``fn`` writes nothing another item reads) and their results
    must not depend on which thread computes them, as the codec's do (:func:`parts`). Each thread
    runs in a copy of the caller's context. An exception other than an Exception (an interrupt)
    stops the other threads taking items and is raised once they are done.
    """
    outcomes: list[R | Exception | None] = [None] * len(items)
    order = iter(range(len(items)))
    lock = threading.Lock()
    stop = threading.Event()

    def take_items() -> None:
        while not stop.is_set():
            with lock:
                i = next(order, None)
            if i is None:
                return
            try:
                outcomes[i] = fn(items[i])
            except Exception as exc:  # noqa: BLE001 - the caller decides, item by item
                outcomes[i] = exc
            except BaseException:
                stop.set()
                raise

    workers = min(thread_count(), len(items)) - 1 if side_by_side else 0
    others = [_pool(workers, "each").submit(contextvars.copy_context().run, take_items) for _ in range(workers)]
    try:
        take_items()
    except BaseException:
        stop.set()
        raise
    finally:
        for f in others:
            f.exception()  # (waits)
    for f in others:
        f.result()
    return outcomes  # type: ignore[return-value]


def matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a @ b`` (2-D), its rows computed in :func:`run_parts`' parts."""
    if out is None:
        out = np.empty((a.shape[0], b.shape[1]), dtype=np.result_type(a, b))
    run_parts(lambda i, j: np.matmul(a[i:j], b, out=out[i:j]), a.shape[0], a.size * b.shape[1])
    return out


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

    @classmethod
    def failed(cls, error: Exception) -> Background:
        """Work that has already failed with ``error`` (raised by :meth:`result`)."""
        done = cls.__new__(cls)
        done._future, done._value, done._error = None, None, error
        return done

    def wait(self) -> None:
        """Wait until ``fn`` has finished (raising nothing)."""
        if self._future is not None:
            self._future.exception()  # waits; the exception, if any, is raised by result()

    def result(self) -> object:
        """What ``fn`` returned; raises what it raised."""
        if self._future is not None:
            return self._future.result()
        if self._error is not None:
            raise self._error
        return self._value
