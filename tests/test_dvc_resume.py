"""A train stage killed under `dvc exp run` (SIGKILL to DVC, the launcher and the training process)
continues from its last checkpoint when the same command is run again, and ends with exactly the
metrics of an uninterrupted run (the launcher trains in runs/.inprogress/, outside the outputs DVC
deletes or checks out, keyed by the stage's inputs, and moves the run into its output at the end).

The pipeline is a copy of this repository's real dvc.yaml, conf/ and code in a temporary git repo
(the venv linked in, not on PATH), with the small fixture dataset of tests/reliability_helpers.py
as the stage's data (recorded with `dvc commit`, so only the train stage runs).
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
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    env.update(DVC_NO_ANALYTICS="1", PYTHONDONTWRITEBYTECODE="1",
               PATH=os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                    if p and not (Path(p) / "dvc").exists()))
    data_stages = [f"{s}@synth_face" for s in ("prepare", "parameterize", "hierarchy")]
    subprocess.run([sys.executable, "-m", "dvc", "commit", "-f", "-q", *data_stages], cwd=root, env=env, check=True)
    subprocess.run(git + ["add", "-A"], cwd=root, check=True)
    subprocess.run(git + ["commit", "-qm", "pipeline"], cwd=root, check=True)
    return env


def test_killed_dvc_run_resumes_on_the_same_command(tmp_path):
    root = tmp_path / "repo"
    env = _pipeline(root)
    # DVC recomposes params.yaml from conf/ and -S on every `exp run` (hydra.enabled): the same -S as
    # params.yaml was written with keeps the committed data stages up to date
    cmd = [sys.executable, "-m", "dvc", "exp", "run", *(a for o in OVERRIDES for a in ("-S", o)), STAGE]
    run = root / "runs/test/synth_face-tiny/reconstruction/sis/seed2"
    work = root / "runs/.inprogress/test/synth_face-tiny/reconstruction"
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not (lasts := sorted(work.glob("sis-*/seed2/checkpoints/last.pt"))):
            assert proc.poll() is None, proc.communicate()[0].decode()[-3000:]
            assert time.monotonic() < deadline, "no checkpoint after 240 s"
            time.sleep(0.01)
        time.sleep(0.1)                                  # inside epoch 2 (64 steps)
        os.killpg(proc.pid, signal.SIGKILL)              # dvc, the launcher and train at once
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    (last,) = lasts
    assert load_checkpoint(last)["epoch"] == 1
    assert not (last.parent.parent / "metrics.json").exists() and not run.exists()

    res = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "an unfinished run of the same inputs: resuming it" in res.stdout
    assert "resuming from" in (run / "train.log").read_text()
    assert not work.exists()                             # moved into the stage's output

    full = train(compose_cfg(["dataset=synth_face", "method=sis", "task=reconstruction", *OVERRIDES,
                              f"paths.data={root / 'data'}"], out_dir=tmp_path / "full"))
    resumed = json.loads((run / "metrics.json").read_text())
    assert resumed["epochs_trained"] == 2
    assert strip_s(resumed) == strip_s(full)
    published = json.loads((root / "results/test/runs/reconstruction/synth_face/sis/metrics.json").read_text())
    assert strip_s(published) == strip_s(full)
