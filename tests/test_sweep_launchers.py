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
