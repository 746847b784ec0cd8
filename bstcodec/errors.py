"""Exception hierarchy of bstcodec.

Every error the library raises on purpose is a :class:`BstError`. Each class
carries the process exit status the command line uses for it, so the CLI and
the API agree on what a failure means.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_USAGE = 1
EXIT_BAD_INPUT = 2
EXIT_BUDGET = 3
EXIT_IO = 4
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130


class BstError(Exception):
    """Base class of every error raised by bstcodec."""

    exit_code = EXIT_BAD_INPUT


class UsageError(BstError):
    """A wrong option, argument or combination of them."""

    exit_code = EXIT_USAGE


class InputError(BstError):
    """Input data that cannot be encoded or read (bad C3D, NaN budget, ...)."""

    exit_code = EXIT_BAD_INPUT


class UnsupportedError(InputError):
    """Well-formed input using a feature bstcodec does not support."""


class FormatError(InputError, ValueError):
    """Malformed ``.bst`` data.

    Parameters
    ----------
    message
        What is wrong.
    offset
        Byte offset in the file where the problem was found, if known.
    chunk
        Type of the chunk being read, if any.
    """

    def __init__(self, message: str, *, offset: int | None = None, chunk: str | None = None):
        self.reason = message
        self.offset = offset
        self.chunk = chunk
        where = []
        if chunk is not None:
            where.append(f"chunk {chunk}")
        if offset is not None:
            where.append(f"offset {offset}")
        super().__init__(f"{message} ({', '.join(where)})" if where else message)


class IntegrityError(FormatError):
    """A checksum does not match: the data was damaged after it was written."""


class BudgetError(BstError):
    """The requested error or size budget cannot be met."""

    exit_code = EXIT_BUDGET


class OutputError(BstError):
    """An output cannot be written (exists without --force, permissions, ...)."""

    exit_code = EXIT_IO


class DataLossWarning(UserWarning):
    """Data of the source that an output will not carry (always reported, never silent)."""


class TruncatedInputWarning(UserWarning):
    """A source file ends before the data it declares: what it holds is read, and the shortfall reported."""
