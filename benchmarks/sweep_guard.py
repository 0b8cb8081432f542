"""Hydra callbacks of a ``-m`` sweep (registered in ``conf/config.yaml``, ``hydra.callbacks``).

``RefuseOtherSweep``: a multirun into a folder that holds another sweep is refused before Hydra
rewrites that sweep's ``multirun.yaml`` (its record of what was swept).

Hydra's sweeper saves ``<hydra.sweep.dir>/multirun.yaml`` before any job starts; each job of a
different config is then refused by ``benchmarks.train`` (its folder holds another run), but the
old sweep's ``multirun.yaml`` would already be overwritten. ``on_multirun_start`` runs before the
sweeper: the same sweep again (same task overrides and sweeper params: e.g. resuming killed jobs)
goes on; another one — or the same overrides in another order, whose jobs Hydra would number
differently — is one ``error:`` line, exit status 2, nothing written. Registered in
``conf/config.yaml`` (``hydra.callbacks.refuse_other_sweep``).

``SweepOutcomes``: a failed job does not end the sweep; every job runs whatever the others do
(basic, joblib and submitit launchers), then one summary names the failed jobs (exit status 1).
``on_job_end`` runs in the job's own process, whichever the launcher: it prints the job's error
(a ``UserError``: its one ``error:`` line; any other exception: its traceback), records the job's
outcome in ``<job folder>/job_outcome.json`` (status finished | failed, the error's first line, the
job's overrides; written also when the job failed before its run.json existed) and turns the
failed ``JobReturn`` into a completed one, so that Hydra's sweeper does not re-raise the first
failure and skip the jobs after it. ``data_pipelines.errors.report_user_errors`` raises a
``UserError`` on (instead of ``sys.exit(2)``, which no launcher survives) while such a job runs.
``on_multirun_start`` removes the outcome files of an earlier run of the sweep; ``on_multirun_end``
reads them, prints the summary on stderr and exits with status 1 if any job failed. A single run
(no ``-m``) is left exactly as it was.
"""
from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

OUTCOME_FILE = "job_outcome.json"


def _sweep_identity(cfg: DictConfig) -> dict[str, Any]:
    def plain(node):
        return OmegaConf.to_container(node, resolve=False) if OmegaConf.is_config(node) else node

    return {"overrides": [str(o) for o in (plain(OmegaConf.select(cfg, "hydra.overrides.task")) or [])],
            "params": plain(OmegaConf.select(cfg, "hydra.sweeper.params")) or {}}


class RefuseOtherSweep(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        path = sweep_dir / "multirun.yaml"
        if not path.is_file():
            return
        try:
            prev = _sweep_identity(OmegaConf.load(path))
        except Exception:
            prev = None
        now = _sweep_identity(config)
        if prev == now:
            return
        was = "unreadable" if prev is None else " ".join(prev["overrides"]) or "no overrides"
        if prev is not None and prev["params"] == now["params"] and sorted(prev["overrides"]) == sorted(now["overrides"]):
            # Hydra numbers the jobs in override order: reordered, job k would be another config's folder
            print(f"error: {path}: holds this sweep with its overrides in another order; Hydra numbers the jobs in "
                  f"that order, so the job folders would not match: give them as recorded ({was}) or choose another "
                  "hydra.sweep.dir", file=sys.stderr)
            sys.exit(2)
        print(f"error: {path}: holds another sweep ({was}; now: {' '.join(now['overrides']) or 'no overrides'}); "
              "choose another hydra.sweep.dir or delete that folder", file=sys.stderr)
        sys.exit(2)


# ------------------------------------------------------------------------------- job outcomes


def _is_multirun(config: DictConfig) -> bool:
    return OmegaConf.select(config, "hydra.mode") == RunMode.MULTIRUN


def error_line(exc: BaseException) -> str:
    """The first line of an error as the job's ``error:`` line (a UserError) or run.json gives it."""
    from data_pipelines.errors import UserError

    text = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
    return (text.splitlines() or [""])[0][:500]


def read_outcome(job_dir: Path) -> dict[str, Any] | None:
    """``<job_dir>/job_outcome.json`` (None: absent or unreadable)."""
    try:
        rec = json.loads((Path(job_dir) / OUTCOME_FILE).read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def _outcome_files(sweep_dir: Path) -> list[Path]:
    if not sweep_dir.is_dir():
        return []
    return sorted(p for p in sweep_dir.rglob(OUTCOME_FILE) if p.is_file() and ".hydra" not in p.parts)


def _override_values(rec: dict[str, Any]) -> dict[str, str]:
    return {k.lstrip("+~"): v for k, _, v in (str(o).partition("=") for o in rec.get("overrides") or [])}


def _job_label(rec: dict[str, Any], swept: list[str]) -> str:
    """``job 0 (train.lr=1e9)``: the job's number and its values of the keys that differ between jobs."""
    shown = [str(o) for o in rec.get("overrides") or [] if str(o).partition("=")[0].lstrip("+~") in swept]
    return f"job {rec.get('job', '?')}" + (f" ({' '.join(shown)})" if shown else "")


class SweepOutcomes(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        # after refuse_other_sweep (registered before): this is the same sweep again, or a new one
        for path in _outcome_files(Path(str(config.hydra.sweep.dir))):
            path.unlink(missing_ok=True)
            try:
                path.parent.rmdir()        # a job that failed before anything else was written
            except OSError:
                pass

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        from data_pipelines.errors import set_sweep_job_reported

        set_sweep_job_reported(_is_multirun(config))

    def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
        from hydra.core.utils import JobStatus

        from data_pipelines.errors import UserError, set_sweep_job_reported
        from data_pipelines.mesh_io import save_json

        set_sweep_job_reported(False)
        if not _is_multirun(config):
            return
        failed = job_return.status == JobStatus.FAILED
        exc = job_return._return_value if failed else None   # (its return_value property re-raises it)
        num = OmegaConf.select(config, "hydra.job.num")
        overrides = [str(o) for o in job_return.overrides or []]
        if failed:
            if isinstance(exc, UserError):
                print(f"error: {exc}", file=sys.stderr)
            else:
                print(f"job {num} ({' '.join(overrides)}) failed:", file=sys.stderr)
                traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
            sys.stderr.flush()
        rec = {"job": num, "status": "failed" if failed else "finished", "overrides": overrides,
               "error": error_line(exc) if failed else None}
        job_dir = Path(str(config.hydra.runtime.output_dir))
        try:
            job_dir.mkdir(parents=True, exist_ok=True)
            save_json(job_dir / OUTCOME_FILE, rec)
        except OSError as e:      # the summary then misses this job; the sweep still goes on
            print(f"warning: {job_dir / OUTCOME_FILE}: not written ({e.strerror or e})", file=sys.stderr)
        if failed:                # the sweeper re-raises a FAILED return and launches no later job
            job_return.status = JobStatus.COMPLETED
            job_return.return_value = None

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        recs = [r for r in (read_outcome(p.parent) for p in _outcome_files(sweep_dir)) if r is not None]
        recs.sort(key=lambda r: r["job"] if isinstance(r.get("job"), int) else float("inf"))
        failed = [r for r in recs if r.get("status") == "failed"]
        if not failed:
            return
        params = [_override_values(r) for r in recs]
        swept = [k for k in dict.fromkeys(k for p in params for k in p) if len({p.get(k) for p in params}) > 1]
        head = f"sweep {sweep_dir}: {len(recs)} jobs, {len(failed)} failed"
        lines = [f"{_job_label(r, swept)}: {r.get('error') or 'an error'}" for r in failed]
        if len(lines) == 1:
            print(f"{head}: {lines[0]}", file=sys.stderr)
        else:
            print(f"{head}:", *(f"  {line}" for line in lines), sep="\n", file=sys.stderr)
        sys.stderr.flush()
        sys.exit(1)
