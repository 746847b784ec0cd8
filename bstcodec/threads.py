"""Single-threaded BLAS around the codec's numerical work.

OpenBLAS's worker threads spin-wait: when another process holds a core (a
batch run with ``--jobs``, a busy machine), a small matrix product that takes
2 ms single-threaded was measured to stall for 200-500 ms. The codec's
matrices are small (3P x 3P), so one thread per process is both faster and
predictable; parallelism comes from processing files in parallel.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import TypeVar

F = TypeVar("F", bound=Callable)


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
