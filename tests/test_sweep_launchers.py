"""Sweeps through Hydra launchers (subprocesses: the launchers are the point)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
APP = REPO / "tests" / "sweep_app.py"


def _run(args, cwd, timeout=120):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")]), "HYDRA_FULL_ERROR": "1"}
    p = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p


def test_sweep_config_composes_with_the_real_entry_point(tmp_path):
    p = _run(["-m", "benchmarks.train", "+experiment=sweep_sis_lr_latent", "hydra/launcher=local_joblib",
              "--cfg", "hydra"], cwd=REPO)
    assert "${paths.runs}/sweeps/sweep_sis_lr_latent/${profile_name}" in p.stdout
    assert "train.lr: 1e-3,3e-4" in p.stdout and "method.latent: 32,64" in p.stdout
    assert "JoblibLauncher" in p.stdout and "n_jobs: 2" in p.stdout


def test_two_job_sweep_with_joblib(tmp_path):
    sweep = tmp_path / "sweep"
    _run([str(APP), "-m", "+experiment=sweep_sis_lr_latent", "profile=test", "method.latent=8",
          "hydra/launcher=local_joblib", f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert [j.name for j in jobs] == ["0", "1"]
    lrs = set()
    for j in jobs:
        m = json.loads((j / "metrics.json").read_text())
        assert m["profile"] == "test" and (j / "checkpoints" / "last.pt").is_file()
        assert (j / ".hydra" / "config.yaml").is_file()
        run = json.loads((j / "run.json").read_text())
        lrs.add(run["config"]["train"]["lr"])
    assert lrs == {1e-3, 3e-4}
    assert (sweep / "multirun.yaml").is_file()


def test_one_job_through_submitit_local(tmp_path):
    pytest.importorskip("submitit")
    sweep = tmp_path / "sweep"
    _run([str(APP), "-m", "profile=test", "train.epochs=1", "hydra/launcher=local_submitit",
          "hydra.launcher.timeout_min=5", f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    m = json.loads((sweep / "0" / "metrics.json").read_text())
    assert m["epochs_trained"] == 1
    assert any((sweep / ".submitit").iterdir())


def test_other_sweep_into_the_same_folder_is_refused_before_multirun_yaml_changes(tmp_path):
    """A second, different multirun into a sweep folder: one error line, exit 2, multirun.yaml and
    the jobs untouched (benchmarks/sweep_guard.py)."""
    from omegaconf import OmegaConf

    sweep = tmp_path / "sweep"
    (sweep / "0").mkdir(parents=True)
    (sweep / "0" / "metrics.json").write_text("{}")
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {"task": ["profile=test", "train.lr=1e-3"]},
                                               "sweeper": {"params": None}}}), sweep / "multirun.yaml")
    before = {p: p.read_bytes() for p in sweep.rglob("*") if p.is_file()}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    other = subprocess.run([sys.executable, str(APP), "-m", "profile=test", "train.epochs=1", "train.lr=1e-2",
                            f"hydra.sweep.dir={sweep}"], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=120)
    assert other.returncode == 2
    assert other.stderr.strip().splitlines()[-1].startswith(f"error: {sweep / 'multirun.yaml'}: holds another sweep")
    assert {p: p.read_bytes() for p in sweep.rglob("*") if p.is_file()} == before


def test_the_same_sweep_again_is_allowed(tmp_path):
    """Rerunning the same sweep (e.g. after killed jobs) goes on; a different one stops (exit 2)."""
    from omegaconf import OmegaConf

    from benchmarks.sweep_guard import RefuseOtherSweep

    def cfg(lr):
        return OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "sweeper": {"params": None},
                                           "overrides": {"task": ["profile=test", f"train.lr={lr}"]}}})
    OmegaConf.save(cfg("1e-3"), tmp_path / "multirun.yaml")
    RefuseOtherSweep().on_multirun_start(cfg("1e-3"))
    with pytest.raises(SystemExit) as exc:
        RefuseOtherSweep().on_multirun_start(cfg("1e-2"))
    assert exc.value.code == 2


def test_the_same_sweep_reordered_is_refused_saying_why(tmp_path, capsys):
    """Hydra numbers the jobs in override order: the same overrides reordered would put other
    configs into the job folders, so the refusal says so and gives the recorded order."""
    from omegaconf import OmegaConf

    from benchmarks.sweep_guard import RefuseOtherSweep

    def cfg(*task):
        return OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "sweeper": {"params": None},
                                           "overrides": {"task": list(task)}}})
    OmegaConf.save(cfg("train.lr=1e-3,1e-2", "method.latent=16,32"), tmp_path / "multirun.yaml")
    with pytest.raises(SystemExit) as exc:
        RefuseOtherSweep().on_multirun_start(cfg("method.latent=16,32", "train.lr=1e-3,1e-2"))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "holds this sweep with its overrides in another order" in err
    assert "give them as recorded (train.lr=1e-3,1e-2 method.latent=16,32)" in err


def test_sweep_with_seeds_reports_one_row_per_setting(tmp_path):
    """-m with seeds=[…] (the real entry point defers Hydra's .hydra/ as here): each job folder holds
    its own .hydra/ and the seeds' aggregate, so the sweep table has one row per setting, the swept
    key beside it and the interval over seeds; the jobs' seed folders are not sweeps of their own."""
    from benchmarks import report as rep
    from benchmarks import tables

    sweep = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")]),
           "SISBENCH_HYDRA_OUTPUT_SUBDIR": ".hydra"}
    p = subprocess.run([sys.executable, str(APP), "-m", "profile=test", "train.epochs=1", "train.lr=1e-3,1e-2",
                        "seeds=[2,3]", "hydra.output_subdir=null", f"hydra.sweep.dir={sweep}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    for job in ("0", "1"):
        assert (sweep / job / ".hydra" / "overrides.yaml").is_file() and (sweep / job / "seed3" / ".hydra").is_dir()
    assert rep.find_sweeps(tmp_path) == [sweep]
    df, swept = tables.sweep_frame(sweep)
    assert swept == ["train.lr"] and sorted(df["train.lr"]) == [1e-3, 1e-2]
    assert df["n_seeds"].tolist() == [2, 2] and df["l2_mm_ci95_seeds"].notna().all()


# -- a failed job does not end the sweep (benchmarks/sweep_guard.py SweepOutcomes) -------------
def _sweep(args, cwd, timeout=300, module=False):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    env.pop("HYDRA_FULL_ERROR", None)
    cmd = [sys.executable, *(["-m", "benchmarks.train"] if module else [str(APP)]), *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _run_json(job: Path) -> dict:
    return json.loads((job / "run.json").read_text())


DIVERGED = "training diverged: loss is nan"


@pytest.mark.parametrize("launcher", ["basic", "local_joblib"])
def test_failed_jobs_do_not_stop_the_sweep(tmp_path, launcher):
    """Job 0 diverges (a UserError: its one error: line), job 1 raises a plain exception (its
    traceback), job 2 still runs and finishes; one summary at the end, exit status 1; each failed
    job's run.json says failed with its error; the sweep table says failed + error, not missing."""
    from benchmarks import tables

    if launcher != "basic":
        pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    sweep = tmp_path / "sweep"
    p = _sweep(["-m", "profile=test", "train.epochs=1", "train.lr=1e9,2e-3,1e-3", "+explode_lr=2e-3", f"hydra.sweep.dir={sweep}",
                *([f"hydra/launcher={launcher}"] if launcher != "basic" else [])], cwd=tmp_path)
    err = p.stderr
    assert p.returncode == 1, err[-3000:]
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        line for line in err.splitlines() if line.startswith(f"error: {DIVERGED}")]
    assert len([line for line in err.splitlines() if line.startswith("error:")]) == 1
    assert "Traceback" in err and "PlantedFailure: planted failure in forward" in err
    assert "Error executing job" not in err              # Hydra's re-raise of the first failure
    summary = err.strip().splitlines()[-3:]
    assert summary[0] == f"sweep {sweep}: 3 jobs, 2 failed:", err[-2000:]
    assert summary[1].startswith(f"  job 0 (train.lr=1000000000.0): {DIVERGED}")
    assert summary[2] == "  job 1 (train.lr=0.002): PlantedFailure: planted failure in forward"
    run0, run1, run2 = (_run_json(sweep / j) for j in "012")
    assert run0["status"] == "failed" and DIVERGED in run0["error"]
    assert run1["status"] == "failed" and run1["error"] == "PlantedFailure: planted failure in forward"
    assert run2["status"] == "finished" and (sweep / "2" / "metrics.json").is_file()
    outcomes = [json.loads((sweep / j / "job_outcome.json").read_text()) for j in "012"]
    assert [o["status"] for o in outcomes] == ["failed", "failed", "finished"]
    assert [o["job"] for o in outcomes] == [0, 1, 2] and "train.lr=0.002" in outcomes[1]["overrides"]
    df, swept = tables.sweep_frame(sweep)
    assert swept == ["train.lr"] and list(df.status) == ["failed", "failed", "ok"]
    assert df.error[0].startswith(DIVERGED) and df.error[1] == "PlantedFailure: planted failure in forward"


def test_failed_job_through_submitit_local(tmp_path):
    pytest.importorskip("submitit")
    sweep = tmp_path / "sweep"
    p = _sweep(["-m", "profile=test", "train.epochs=1", "train.lr=1e9,1e-3", "hydra/launcher=local_submitit",
                "hydra.launcher.timeout_min=5", f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    assert p.returncode == 1, p.stderr[-3000:]
    assert p.stderr.strip().splitlines()[-1].startswith(
        f"sweep {sweep}: 2 jobs, 1 failed: job 0 (train.lr=1000000000.0): {DIVERGED}")
    assert _run_json(sweep / "0")["status"] == "failed"
    assert _run_json(sweep / "1")["status"] == "finished" and (sweep / "1" / "metrics.json").is_file()


def test_real_entry_point_sweep_runs_every_job_after_a_diverged_one(tmp_path):
    """python -m benchmarks.train -m …: the diverged job's sys.exit(2) used to end the sweep there."""
    from reliability_helpers import write_run_inputs

    write_run_inputs(tmp_path / "data")
    sweep = tmp_path / "sweep"
    p = _sweep(["-m", "profile=test", f"paths.data={tmp_path / 'data'}", "train.epochs=1", "train.progress=false",
                "train.lr=1e9,1e-3", f"hydra.sweep.dir={sweep}"], cwd=tmp_path, module=True)
    assert p.returncode == 1, p.stderr[-3000:]
    lines = p.stderr.strip().splitlines()
    assert [x for x in lines if x.startswith("error:")] and all(x.startswith(f"error: {DIVERGED}")
                                                                for x in lines if x.startswith("error:"))
    assert lines[-1].startswith(f"sweep {sweep}: 2 jobs, 1 failed: job 0 (train.lr=1000000000.0): {DIVERGED}")
    assert _run_json(sweep / "0")["status"] == "failed"
    assert _run_json(sweep / "1")["status"] == "finished"


def test_single_run_failure_is_unchanged(tmp_path):
    """No -m: a UserError is still one error: line and exit status 2; no outcome file, no summary."""
    run = tmp_path / "run"
    p = _sweep(["profile=test", "train.epochs=1", "train.lr=1e9", f"hydra.run.dir={run}"], cwd=tmp_path)
    assert p.returncode == 2, p.stderr[-3000:]
    assert p.stderr.strip().splitlines()[-1].startswith(f"error: {DIVERGED}")
    assert "sweep " not in p.stderr and "Traceback" not in p.stderr
    assert not (run / "job_outcome.json").exists() and _run_json(run)["status"] == "failed"


def test_multirun_start_removes_the_last_runs_outcomes(tmp_path):
    """The same sweep again: the outcome files of its last run go (a job folder holding nothing
    else too), so the summary counts this run's jobs only."""
    from omegaconf import OmegaConf

    from benchmarks.sweep_guard import OUTCOME_FILE, SweepOutcomes

    for job, extra in (("0", "train.log"), ("1", None)):
        (tmp_path / job).mkdir()
        (tmp_path / job / OUTCOME_FILE).write_text(json.dumps({"job": int(job), "status": "failed", "error": "x"}))
        if extra:
            (tmp_path / job / extra).write_text("log\n")
    SweepOutcomes().on_multirun_start(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    assert not list(tmp_path.rglob(OUTCOME_FILE))
    assert (tmp_path / "0" / "train.log").is_file() and not (tmp_path / "1").exists()
