"""Workflows as users run them: one run layout for train / params / DVC / report, benchmarks.params
never touching a training run, and `dvc queue start` that never hangs silently."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig

from benchmarks import layout
from benchmarks.stages import launch

REPO = Path(__file__).resolve().parents[1]


def _hydra_run_dir(overrides: list[str]) -> Path:
    """conf/config.yaml's hydra.run.dir as Hydra resolves it for ``python -m benchmarks.train <overrides>``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
        return Path(str(cfg.hydra.run.dir))


@pytest.mark.parametrize("overrides", [
    ["profile=test", "method=sis_local", "task=super_resolution", "seed=3"],
    ["dataset=synth_body", "method=tdeform"],
    ["profile=test", "seeds=[2,3,4]"],
])
def test_standalone_run_dir_is_the_dvc_stage_folder(overrides):
    """A standalone benchmarks.train writes exactly where the DVC train stage of the same config
    trains (so the report, reading either, sees one run)."""
    params = launch.composed_params(overrides)
    item = {"dataset": params["dataset"]["name"], "method": params["method"]["name"], "task": params["task"]["name"]}
    cmd, cfg = launch.build_command("train", item, params)
    assert cmd[-1] == f"hydra.run.dir={_hydra_run_dir(overrides)}"
    seeds = params.get("seeds")
    expected = layout.run_dir("runs", params["profile_name"], item["dataset"], params["dataset"]["size"],
                              item["task"], item["method"], params["seed"], seeds)
    assert _hydra_run_dir(overrides) == expected
    if seeds:   # a multi-seed run is the method folder; its seeds go to seed<k>/ inside it
        assert expected == layout.method_dir("runs", "test", "synth_face", "tiny", "reconstruction", "sis")
    else:
        assert expected.name == f"seed{params['seed']}"


def test_params_never_writes_into_a_training_run_folder(tmp_path):
    """`benchmarks.params … train.epochs=99` used to leave `epochs: 99` in the finished run's
    .hydra/config.yaml (its Hydra run dir was the run's folder); now it has a folder of its own,
    where the report looks."""
    run = layout.run_dir(tmp_path / "runs", "test", "synth_face", "tiny", "reconstruction", "sis", 2)
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("train:\n  epochs: 2\n")
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-m", "benchmarks.params", "dataset=synth_face", "profile=test",
                          "train.epochs=99", f"paths.runs={tmp_path / 'runs'}", f"paths.data={tmp_path / 'nodata'}"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = Path(res.stdout.strip().splitlines()[-1])
    assert out == layout.params_dir(tmp_path / "runs", "test", "synth_face", "tiny") / "params.json"
    assert isinstance(json.loads(out.read_text()), list)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    assert (out.parent / ".hydra" / "config.yaml").is_file()


def test_queue_start_without_dvc_on_path_is_one_clear_error(tmp_path):
    """DVC would spawn its worker as `dvc` from PATH, fail inside its daemon and leave the tasks
    Queued forever; the queue command refuses first, saying what to run instead."""
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and not (Path(p) / "dvc").exists())
    env["PYTHONPATH"] = str(REPO)
    res = subprocess.run([sys.executable, "-m", "benchmarks.stages.queue", "start"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("error: dvc queue start: ") and "sh benchmarks/stages/dvc queue start" in line


def test_queue_status_parsing():
    from benchmarks.stages.queue import workers_and_queued

    status = ("Task     Name    Created    Status\n0a1b2c3  lrq-1   10:01 AM   Queued\n"
              "4d5e6f7  lrq-2   10:01 AM   Success\n\nWorker status: 0 active, 1 idle\n")
    assert workers_and_queued(status) == (1, 1)
    assert workers_and_queued("No experiment tasks in the queue.\nWorker status: 0 active, 0 idle") == (0, 0)
    from benchmarks.stages.queue import pending, tasks
    status += "89abcde  lrq-3   Dec 21, 2026   Failed\n"
    assert tasks(status) == {"0a1b2c3": ("lrq-1", "Queued"), "4d5e6f7": ("lrq-2", "Success"),
                             "89abcde": ("lrq-3", "Failed")}
    assert pending(status) == {"0a1b2c3"}


def test_exp_table_is_one_line_per_experiment_and_run():
    """`make exp-show`: per experiment only the runs it changed, with the overrides it ran with."""
    from benchmarks.stages.exps import rows

    quick = launch.composed_params()
    test = launch.composed_params(["train.lr=0.01"])

    def rev(params, l2):
        metrics = {f"results/runs/reconstruction/synth_face/{m}/metrics.json":
                   {"data": {"l2_mm_mean": v, "profile": params["profile_name"], "seed": 2, "epochs_trained": 2}}
                   for m, v in l2.items()}
        return {"params": {"params.yaml": {"data": params}}, "metrics": metrics}

    show = [{"rev": "workspace", "data": rev(quick, {"sis": 1.0, "tdeform": 2.0})},
            {"rev": "abc", "name": "main", "data": rev(quick, {"sis": 1.0, "tdeform": 2.0}),
             "experiments": [{"name": "lrx", "revs": [{"rev": "def", "data": rev(test, {"sis": 0.5, "tdeform": 2.0})}]}]}]
    body = rows(show, ["l2_mm_mean"])
    assert [r[:2] for r in body] == [["workspace", "reconstruction/synth_face/sis"], ["", "reconstruction/synth_face/tdeform"],
                                     ["main", "reconstruction/synth_face/sis"], ["", "reconstruction/synth_face/tdeform"],
                                     ["  lrx", "reconstruction/synth_face/sis"]]
    assert body[-1][2:] == ["quick", "2", "2", "0.5", "train.lr=0.01"]
    assert body[0][-1] == "" and len(rows(show, ["l2_mm_mean"], every_run=True)) == 6
    # a failed and a queued experiment: one row each, saying so (they had blank rows or none)
    show[1]["experiments"] += [
        {"name": "q-2", "executor": {"state": "failed"}, "revs": [{"rev": "f00", "data": {"params": {"params.yaml": {"data": test}}}}]},
        {"name": "q-3", "executor": {"state": "queued"}, "revs": [{"rev": "f01", "data": None}]}]
    body = rows(show, ["l2_mm_mean"])
    assert body[-2][:2] == ["  q-2", "(failed: `dvc queue logs q-2`)"] and body[-2][-1] == "train.lr=0.01"
    assert body[-1][:2] == ["  q-3", "(queued)"]


def test_ctrl_c_at_an_entry_point_is_one_line_and_exit_130(capsys):
    """Ctrl-C: no traceback, exit status 130, and what the user can rely on (atomic outputs, resume)."""
    from data_pipelines.errors import report_user_errors

    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as exc:
        report_user_errors(interrupted)()
    assert exc.value.code == 130
    err = capsys.readouterr().err
    assert err.startswith("interrupted: ") and "resumes a training run" in err and len(err.splitlines()) == 1


def test_queue_wait_retries_a_failing_status_and_does_not_hang_without_workers(monkeypatch, capsys):
    """`make queue` (`queue start --wait`): one failing `dvc queue status` is retried, not read as failed
    experiments; tasks left Queued with no worker are an error after a while, not an endless wait."""
    import types

    from benchmarks.stages import queue as Q
    from data_pipelines.errors import UserError

    def reply(text, rc=0):
        return types.SimpleNamespace(returncode=rc, stdout=text, stderr="" if rc == 0 else "boom")

    head = "Task     Name    Created    Status\n"
    replies = iter([reply("", 1), reply(head + "abcdef1  q-1  10:00 AM  Running\nWorker status: 1 active, 0 idle\n"),
                    reply(head + "abcdef1  q-1  10:00 AM  Success\nWorker status: 0 active, 0 idle\n")])
    monkeypatch.setattr(Q, "_dvc", lambda *a: next(replies))
    assert Q.wait_for({"abcdef1"}, poll_s=0) == 0
    assert "queue: 1 of 1 experiment(s) succeeded" in capsys.readouterr().out
    stuck = reply(head + "abcdef1  q-1  10:00 AM  Queued\nWorker status: 0 active, 0 idle\n")
    monkeypatch.setattr(Q, "_dvc", lambda *a: stuck)
    with pytest.raises(UserError, match=r"1 task\(s\) still Queued and no worker for"):
        Q.wait_for({"abcdef1"}, poll_s=0.01, idle_s=0.05)
    monkeypatch.setattr(Q, "_dvc", lambda *a: reply("", 1))
    with pytest.raises(UserError, match="dvc queue status failed 3 times in a row"):
        Q.wait_for({"abcdef1"}, poll_s=0)
