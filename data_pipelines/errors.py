"""User-facing errors and the entry-point wrapper that reports them without a traceback."""
from __future__ import annotations

import functools
import sys
from typing import Callable, TypeVar

T = TypeVar("T")


class UserError(Exception):
    """A problem with the user's input or configuration (bad file, field, option).

    The message must name the file and/or field. Entry points print it as one line on stderr
    and exit with status 2, without a traceback.
    """


def report_user_errors(fn: Callable[..., T]) -> Callable[..., T]:
    """Decorate an entry-point function: a ``UserError`` becomes ``error: <msg>`` + exit 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UserError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)

    return wrapper
