"""benchmarks.settings: numeric run settings outside their ranges are refused by name, before
anything is written, on the command line (every swept value) and in train/evaluate."""
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.settings import SETTINGS, check_setting, check_settings
from data_pipelines.errors import UserError

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("key, value, match", [
    ("train.epochs", 0, "train.epochs=0: must be an integer ≥ 1"),
    ("train.epochs", -1, "train.epochs=-1: must be an integer ≥ 1"),
    ("train.epochs", 2.5, "train.epochs=2.5: must be an integer"),
    ("train.lr", 0.0, "train.lr=0.0: must be a number > 0"),
    ("train.lr", float("nan"), "train.lr=nan: must be a number > 0"),
    ("train.lr_decay", 1.5, "train.lr_decay=1.5: must be a number > 0 and ≤ 1"),
    ("train.batch_size", True, "train.batch_size=true: must be an integer"),
    ("train.max_steps", 0, r"train.max_steps=0: must be an integer ≥ 1 \(or null\)"),
    ("eval.converged.window", 0, "eval.converged.window=0: must be a number > 0 and ≤ 1"),
    ("seed", -3, "seed=-3: must be an integer ≥ 0"),
    ("seeds", [2, -1], r"seeds=\[2,-1\]: every entry must be an integer ≥ 0"),
    ("seeds", [2, 2], r"seeds=\[2,2\]: a seed given twice"),
    ("eval.sr_points", [500, 0], r"eval.sr_points=\[500,0\]: every entry must be an integer ≥ 1"),
])
def test_out_of_range_values_are_refused_by_name(key, value, match):
    with pytest.raises(UserError, match=match):
        check_setting(key, value)


@pytest.mark.parametrize("key, value", [("train.epochs", 1), ("train.lr", 1e-3), ("train.lr_decay", 1.0),
                                        ("train.max_steps", None), ("seeds", [2, 3, 4]), ("seeds", None),
                                        ("eval.timing_warmup", 0), ("task.noise", 0.5), ("unknown.key", -5)])
def test_values_in_range_pass(key, value):
    check_setting(key, value)


@pytest.mark.parametrize("profile", ["test", "quick", "study", "paper"])
@pytest.mark.parametrize("task", ["reconstruction", "super_resolution"])
def test_every_profile_lies_in_range(profile, task):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"profile={profile}", f"task={task}"])
    check_settings(cfg)
    assert "train.epochs" in SETTINGS


def test_train_refuses_zero_epochs_before_writing(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "benchmarks.train", "profile=test", "train.epochs=0",
                        f"out_dir={out}", f"paths.data={tmp_path / 'data'}"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "error: train.epochs=0: must be an integer ≥ 1"
    assert not out.exists()


def test_a_sweep_value_out_of_range_is_refused_before_the_first_job(tmp_path):
    sweep = tmp_path / "sweep"
    r = subprocess.run([sys.executable, "-m", "benchmarks.train", "-m", "profile=test", "train.epochs=2,0",
                        f"hydra.sweep.dir={sweep}", f"paths.data={tmp_path / 'data'}"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "error: train.epochs=0: must be an integer ≥ 1"
    assert not sweep.exists()


def test_in_process_train_refuses_before_writing(tmp_path):
    from bench_helpers import compose_cfg
    from benchmarks.train import train

    cfg = compose_cfg(["profile=test", "train.lr=-1"], out_dir=str(tmp_path / "run"))
    with pytest.raises(UserError, match="train.lr=-1"):
        train(cfg)
    assert not (tmp_path / "run").exists()


def test_a_value_from_a_config_file_is_refused_and_its_run_folder_removed(tmp_path):
    """+experiment=<file with train.epochs: 0>: past the command-line check, refused in train, and the
    run folder Hydra made for it (train.log) removed with its empty parents up to paths.runs."""
    conf = tmp_path / "myconf" / "experiment"
    conf.mkdir(parents=True)
    (conf / "bad_epochs.yaml").write_text("# @package _global_\ntrain:\n  epochs: 0\n")
    runs = tmp_path / "runs"
    r = subprocess.run([sys.executable, "-m", "benchmarks.train", "+experiment=bad_epochs", "profile=test",
                        f"hydra.searchpath=[file://{tmp_path / 'myconf'}]", f"paths.runs={runs}",
                        f"paths.data={tmp_path / 'data'}"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "error: train.epochs=0: must be an integer ≥ 1"
    assert not runs.exists() or list(runs.iterdir()) == []
