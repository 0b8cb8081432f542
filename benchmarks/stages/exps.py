"""A readable ``dvc exp show``: one row per experiment × run, with the metrics that matter.

    python -m benchmarks.stages.exps [--metrics l2_mm_mean,dense_l2_mm] [--all]     (make exp-show)

``dvc exp show`` prints every composed parameter (over a thousand columns) and one column per run
and metric, with each profile's runs under other file names (``results/…`` vs ``results/test/…``).
This reads ``dvc exp show --json`` and prints, for the workspace, HEAD and each experiment, one line
per run (``<task>/<dataset>/<method>``) with its profile, seed, epochs and the chosen metrics, plus
the Hydra overrides its params.yaml was composed with (``profile=test train.epochs=3``). An
experiment's runs whose metrics equal its baseline's are left out (``--all``: every run).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable, Sequence

from data_pipelines.errors import UserError, report_user_errors

DEFAULT_METRICS = ("l2_mm_mean", "dense_l2_mm", "test_set_inference_s")


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) and v else {f"{prefix}{k}": v})
    return out


def _revs(show: list[dict]) -> Iterable[tuple[str, dict, str]]:
    """(label, data, state) for the workspace, each baseline and its experiments, in ``exp show``
    order; state is the experiment's executor state (success, failed, queued, running)."""
    for baseline in show:
        label = "workspace" if baseline.get("rev") == "workspace" else (baseline.get("name") or str(baseline.get("rev"))[:7])
        if baseline.get("data"):
            yield label, baseline["data"], "success"
        for exp in baseline.get("experiments") or []:
            state = str((exp.get("executor") or {}).get("state") or "success").lower()
            for rev in exp.get("revs") or []:
                if rev.get("error") and state == "success":
                    state = "failed"
                if rev.get("data") or state != "success":
                    yield f"  {exp.get('name') or rev.get('rev', '')[:7]}", rev.get("data") or {}, state


def overrides_of(params: dict) -> str:
    """The Hydra overrides that compose ``params`` from conf/ (``profile=test train.epochs=3``)."""
    from benchmarks.stages import launch

    try:
        choices, changed = launch.user_overrides(params)
    except Exception:       # params of an older conf/: not expressible against today's conf/
        return "(params of another conf/)"
    default = launch._default_choice("profile")
    parts = [f"{g}={c}" for g, c in choices.items() if g == "profile" and c != default]
    parts += [f"{k}={launch.format_value(v)}" for k, v in sorted(changed.items())]
    return " ".join(parts)


def rows(show: list[dict], metrics: Sequence[str] = DEFAULT_METRICS, every_run: bool = False) -> list[list[str]]:
    """Table rows: per workspace / baseline / experiment, one per run; an experiment's runs whose
    metrics equal its baseline's are left out unless ``every_run``."""
    base_runs: dict[str, dict] = {}
    out = []
    for label, data, state in _revs(show):
        params = ((data.get("params") or {}).get("params.yaml") or {}).get("data") or {}
        if state != "success":     # a failed / queued / running experiment: one row saying so
            out.append([label, f"({state}: `dvc queue logs {label.strip()}`)" if state == "failed" else f"({state})",
                        "", "", "", *([""] * len(metrics)), overrides_of(params) if params else ""])
            continue
        runs = {}
        for path, entry in sorted((data.get("metrics") or {}).items()):
            parts = Path(path).parts
            runs["/".join(parts[-4:-1]) if len(parts) >= 4 else path] = (entry or {}).get("data") or {}
        is_exp = label.startswith("  ")
        if label != "workspace" and not is_exp:
            base_runs = runs
        first = True
        for run, m in runs.items():
            if is_exp and not every_run and base_runs.get(run) == m:
                continue
            cells = [label if first else "", run, str(m.get("profile", "")), str(m.get("seeds") or m.get("seed", "")),
                     str(m.get("epochs_trained", ""))]
            cells += [_fmt(m.get(k)) for k in metrics]
            cells.append(overrides_of(params) if first and params else "")
            out.append(cells)
            first = False
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *body]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, body)])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stages.exps", description=__doc__.splitlines()[0])
    ap.add_argument("--metrics", default=",".join(DEFAULT_METRICS), help="comma-separated metrics.json keys")
    ap.add_argument("--all", action="store_true", help="every run of every experiment (default: runs that changed)")
    args = ap.parse_args(argv)
    res = subprocess.run([sys.executable, "-m", "dvc", "exp", "show", "--json"], capture_output=True, text=True)
    if res.returncode != 0:
        raise UserError(f"`dvc exp show --json` failed: {(res.stderr or res.stdout).strip().splitlines()[-1:]}")
    metrics = [m for m in args.metrics.split(",") if m]
    body = rows(json.loads(res.stdout or "[]"), metrics, args.all)
    print(table(["experiment", "run", "profile", "seed", "epochs", *metrics, "run with (overrides of conf/)"], body))
    return 0


if __name__ == "__main__":
    sys.exit(report_user_errors(main)())
