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


# True while a job of a Hydra multirun runs under a callback that reports its errors itself
# (benchmarks.sweep_guard.SweepOutcomes: the job's `error:` line, its outcome file, the sweep's
# summary): a UserError is then raised on to Hydra, which records the job as failed and goes on
# to the next job, instead of sys.exit(2) ending the whole sweep.
_SWEEP_JOB_REPORTED = False


def set_sweep_job_reported(on: bool) -> None:
    global _SWEEP_JOB_REPORTED
    _SWEEP_JOB_REPORTED = bool(on)


def _in_reported_sweep_job() -> bool:
    if not _SWEEP_JOB_REPORTED:
        return False
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
    except ImportError:
        return False
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def report_user_errors(fn: Callable[..., T]) -> Callable[..., T]:
    """Decorate an entry-point function: a ``UserError`` becomes ``error: <msg>`` + exit 2
    (in a job of a ``-m`` sweep it is raised on: the sweep reports it and runs the other jobs);
    Ctrl-C becomes one line + exit 130 (what was written is whole: every output is written atomically,
    and a training run resumes from its last epoch when the same command runs again)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UserError as exc:
            if _in_reported_sweep_job():
                raise
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)
        except KeyboardInterrupt:
            if _in_reported_sweep_job():
                raise
            print("interrupted: outputs already written are complete (atomic writes); the same command "
                  "resumes a training run from its last finished epoch", file=sys.stderr)
            sys.exit(130)

    return wrapper
