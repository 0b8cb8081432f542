"""``dvc queue start`` that either gets a worker running or says why not (never a silent hang).

    sh benchmarks/stages/dvc queue start [-j N] [--wait]      # the wrapper calls this with PATH set

DVC spawns each queue worker as the command ``dvc`` looked up on PATH (and the worker its
``dvc exp exec-run``). When PATH has no ``dvc`` the spawn fails inside DVC's daemon and the tasks
stay ``Queued`` forever with no message. This checks PATH first, starts the workers, then waits
until ``dvc queue status`` shows a worker (or nothing is queued) and otherwise fails naming the
cause. With ``--wait`` (``make queue``) it then waits until every task it found queued or running
has ended, prints one line per failed task, and exits 1 if any failed — a queue run is a command
whose exit status says whether it worked, as ``dvc repro``'s does.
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


def tasks(status: str) -> dict[str, tuple[str, str]]:
    """task id → (name, status) from ``dvc queue status`` output (columns Task, Name, Created, Status;
    the date in Created may hold spaces, so the name is the second field and the status the last)."""
    out = {}
    for line in status.splitlines():
        fields = line.split()
        if len(fields) >= 3 and fields[0] != "Task" and re.fullmatch(r"[0-9a-f]{6,40}", fields[0]):
            out[fields[0]] = (fields[1], fields[-1])
    return out


def pending(status: str) -> set[str]:
    return {t for t, (_, state) in tasks(status).items() if state in ("Queued", "Running")}


def wait_for(task_ids: set[str], poll_s: float = 5.0, idle_s: float = WAIT_S) -> int:
    """Wait until none of ``task_ids`` is queued or running; one line per failed one; 1 if any failed.

    A failing ``dvc queue status`` is retried (three in a row are an error, never read as "failed");
    tasks left ``Queued`` with no worker for ``idle_s`` (the workers died) are an error, not a hang."""
    failures, idle_since = 0, None
    try:
        while True:
            out = _dvc("queue", "status")
            if out.returncode != 0:
                failures += 1
                if failures >= 3:
                    raise UserError(f"dvc queue status failed {failures} times in a row: "
                                    f"{(out.stderr or out.stdout).strip().splitlines()[-1:]}; the experiments may "
                                    "still run: `dvc queue status`")
                time.sleep(poll_s)
                continue
            failures = 0
            text = out.stdout + out.stderr
            status = tasks(text)
            states = [status.get(t, ("", ""))[1] for t in task_ids]
            if not any(s in ("Queued", "Running") for s in states):
                break
            workers, _ = workers_and_queued(text)
            if workers or "Running" in states:
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > idle_s:
                raise UserError(f"dvc queue: {states.count('Queued')} task(s) still Queued and no worker for "
                                f"{idle_s:.0f} s (the workers ended?); `dvc queue status`, `dvc queue logs <task>`, "
                                f"then `{WRAPPER}` again")
            time.sleep(poll_s)
    except KeyboardInterrupt:
        print("interrupted: the queued experiments go on in the background (`dvc queue status`; "
              "`dvc queue kill <task>` stops one)", file=sys.stderr)
        sys.exit(130)
    ended = {t: status.get(t, ("?", "gone")) for t in sorted(task_ids)}
    failed = sorted((name, t) for t, (name, state) in ended.items() if state != "Success")
    for name, t in failed:
        print(f"error: queued experiment {name} (task {t}) {ended[t][1].lower()}: `dvc queue logs {t}`", file=sys.stderr)
    print(f"queue: {len(ended) - len(failed)} of {len(ended)} experiment(s) succeeded"
          + (f", {len(failed)} failed" if failed else ""))
    return 1 if failed else 0


def start(argv: Sequence[str], wait_s: float = WAIT_S) -> int:
    until_done = "--wait" in argv
    argv = [a for a in argv if a != "--wait"]
    if shutil.which("dvc") is None:
        raise UserError("dvc queue start: DVC starts its queue workers as the command `dvc` on PATH, and PATH "
                        f"has none, so every queued task would stay Queued; run `{WRAPPER}` (puts this "
                        "project's .venv/bin first on PATH) or activate the venv (`. .venv/bin/activate`)")
    before = _dvc("queue", "status")
    todo = pending(before.stdout + before.stderr)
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
            return wait_for(todo) if until_done else 0
        time.sleep(1.0)
    raise UserError(f"dvc queue start: no queue worker came up within {wait_s:.0f} s and the tasks stay Queued "
                    f"(`dvc` on PATH: {shutil.which('dvc')}); see `dvc queue logs <task>` and .dvc/tmp/exps/, "
                    f"or run `{WRAPPER}`")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stages.queue", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["start"])
    ap.add_argument("--wait", action="store_true", help="wait until the queued tasks end; exit 1 if one failed")
    args, rest = ap.parse_known_args(argv)
    return start([*rest, *(["--wait"] if args.wait else [])])


if __name__ == "__main__":
    sys.exit(report_user_errors(main)())
