"""``dvc queue start`` that either gets a worker running or says why not (never a silent hang).

    sh benchmarks/stages/dvc queue start [-j N]      # the wrapper calls this with PATH set

DVC spawns each queue worker as the command ``dvc`` looked up on PATH (and the worker its
``dvc exp exec-run``). When PATH has no ``dvc`` the spawn fails inside DVC's daemon and the tasks
stay ``Queued`` forever with no message. This checks PATH first, starts the workers, then waits
until ``dvc queue status`` shows a worker (or nothing is queued) and otherwise fails naming the
cause.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import time
from typing import Sequence

from data_pipelines.errors import UserError, report_user_errors

WAIT_S = 90.0
WRAPPER = "sh benchmarks/stages/dvc queue start"


def _dvc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dvc", *args], capture_output=True, text=True)


def workers_and_queued(status: str) -> tuple[int, int]:
    """(workers, queued tasks) from ``dvc queue status`` output."""
    m = re.search(r"Worker status:\s*(\d+) active,\s*(\d+) idle", status)
    workers = int(m.group(1)) + int(m.group(2)) if m else 0
    queued = sum(1 for line in status.splitlines() if re.search(r"\bQueued\b", line))
    return workers, queued


def start(argv: Sequence[str], wait_s: float = WAIT_S) -> int:
    if shutil.which("dvc") is None:
        raise UserError("dvc queue start: DVC starts its queue workers as the command `dvc` on PATH, and PATH "
                        f"has none, so every queued task would stay Queued; run `{WRAPPER}` (puts this "
                        "project's .venv/bin first on PATH) or activate the venv (`. .venv/bin/activate`)")
    res = subprocess.run([sys.executable, "-m", "dvc", "queue", "start", *argv])
    if res.returncode != 0:
        return res.returncode
    deadline = time.monotonic() + wait_s
    status = ""
    while time.monotonic() < deadline:
        out = _dvc("queue", "status")
        status = out.stdout + out.stderr
        workers, queued = workers_and_queued(status)
        if workers or not queued:
            print(f"queue: {workers} worker(s) running, {queued} task(s) queued; follow with `dvc queue status`")
            return 0
        time.sleep(1.0)
    raise UserError(f"dvc queue start: no queue worker came up within {wait_s:.0f} s and the tasks stay Queued "
                    f"(`dvc` on PATH: {shutil.which('dvc')}); see `dvc queue logs <task>` and .dvc/tmp/exps/, "
                    f"or run `{WRAPPER}`")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stages.queue", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["start"])
    args, rest = ap.parse_known_args(argv)
    return start(rest)


if __name__ == "__main__":
    sys.exit(report_user_errors(main)())
