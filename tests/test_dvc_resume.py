"""A train stage killed under `dvc repro` (SIGKILL to DVC, the launcher and the training process)
continues from its last checkpoint when the same command is run again, and ends with exactly the
metrics of an uninterrupted run (train outputs are `persist: true`; the launcher keeps the folder
of an unfinished run of the same inputs).

The pipeline is a copy of this repository's real dvc.yaml, conf/ and code in a temporary git repo
(the venv linked in, not on PATH), with the small fixture dataset of tests/reliability_helpers.py
as the stage's data; only that one train stage runs (`--single-item`).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench_helpers import REPO, compose_cfg, strip_s
from benchmarks.runtime import load_checkpoint
from benchmarks.stages import launch
from benchmarks.train import train
from reliability_helpers import one_thread, write_run_inputs  # noqa: F401

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("one_thread")]

STAGE = "train_reconstruction@synth_face-sis"
# 64 training meshes in batches of 1: an epoch lasts long enough to be killed in its middle
OVERRIDES = ["profile=test", "train.epochs=2", "train.steps_per_epoch=null", "train.batch_size=1",
             "train.threads=1", "train.progress=false"]


def _pipeline(root: Path) -> dict:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for rel in ("dvc.yaml", ".dvcignore", ".dvc/config", ".dvc/.gitignore", "conf", "benchmarks", "methods",
                "data_pipelines"):
        src, dst = REPO / rel, root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(src, dst, ignore=ignore) if src.is_dir() else shutil.copy2(src, dst)
    (root / ".venv").symlink_to(Path(sys.prefix))
    (root / ".gitignore").write_text(".venv\n/runs/\n/data/\n")
    launch.write_params(root / "params.yaml", OVERRIDES)
    write_run_inputs(root / "data")
    git = ["git", "-c", "user.email=test@example.invalid", "-c", "user.name=test"]
    subprocess.run(git + ["init", "-q"], cwd=root, check=True)
    subprocess.run(git + ["add", "-A"], cwd=root, check=True)
    subprocess.run(git + ["commit", "-qm", "pipeline"], cwd=root, check=True)
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    env.update(DVC_NO_ANALYTICS="1", PYTHONDONTWRITEBYTECODE="1",
               PATH=os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                    if p and not (Path(p) / "dvc").exists()))
    return env


def test_killed_dvc_run_resumes_on_the_same_command(tmp_path):
    root = tmp_path / "repo"
    env = _pipeline(root)
    cmd = [sys.executable, "-m", "dvc", "repro", "--single-item", STAGE]
    run = root / "runs/test/synth_face-tiny/reconstruction/sis/seed2"
    last = run / "checkpoints" / "last.pt"
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not last.exists():
            assert proc.poll() is None, proc.communicate()[0].decode()[-3000:]
            assert time.monotonic() < deadline, "no checkpoint after 240 s"
            time.sleep(0.01)
        time.sleep(0.1)                                  # inside epoch 2 (64 steps)
        os.killpg(proc.pid, signal.SIGKILL)              # dvc, the launcher and train at once
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert load_checkpoint(last)["epoch"] == 1
    assert not (run / "metrics.json").exists()

    res = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "an unfinished run of the same inputs: resuming it" in res.stdout
    assert "resuming from" in (run / "train.log").read_text()
    stamp = json.loads((run.parent / "launch.json").read_text())
    assert stamp["status"] == "finished"

    full = train(compose_cfg(["dataset=synth_face", "method=sis", "task=reconstruction", *OVERRIDES,
                              f"paths.data={root / 'data'}"], out_dir=tmp_path / "full"))
    resumed = json.loads((run / "metrics.json").read_text())
    assert resumed["epochs_trained"] == 2
    assert strip_s(resumed) == strip_s(full)
    published = json.loads((root / "results/test/runs/reconstruction/synth_face/sis/metrics.json").read_text())
    assert strip_s(published) == strip_s(full)
