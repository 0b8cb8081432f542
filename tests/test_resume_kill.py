"""A training run killed with SIGKILL in the middle of an epoch resumes from its last checkpoint and
ends with exactly the metrics of an uninterrupted run; checkpoints and metrics are written atomically.

The killed run is a real ``python -m benchmarks.train`` subprocess (SIGKILL: no handler, no clean-up);
the restart and the uninterrupted reference run in-process (same thread count).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from bench_helpers import REPO, compose_cfg, strip_s
from benchmarks.runtime import load_checkpoint, save_checkpoint
from benchmarks.train import train
from data_pipelines.mesh_io import save_json
from reliability_helpers import one_thread, write_run_inputs  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")


def overrides(data_root: Path) -> list[str]:
    # 64 training meshes in batches of 1 = 64 steps per epoch: each epoch lasts long enough to be
    # killed in its middle; dense evaluation off (the fixture is not a procedural dataset anyway)
    return ["profile=test", "method=sis", f"paths.data={data_root}", "train.epochs=2", "train.steps_per_epoch=null",
            "train.batch_size=1", "train.threads=1", "train.progress=false"]


def test_sigkill_mid_epoch_then_restart_matches_uninterrupted_run(tmp_path):
    data_root = tmp_path / "data"
    write_run_inputs(data_root)
    killed = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "benchmarks.train", *overrides(data_root), f"out_dir={killed}",
           f"hydra.run.dir={killed}"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    last = killed / "checkpoints" / "last.pt"
    try:
        deadline = time.monotonic() + 120
        while not last.exists():
            assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
            assert time.monotonic() < deadline, "no checkpoint after 120 s"
            time.sleep(0.01)
        time.sleep(0.1)                      # inside epoch 2 (64 steps)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert load_checkpoint(last)["epoch"] == 1              # killed before epoch 2 ended
    assert not (killed / "metrics.json").exists()
    assert json.loads((killed / "run.json").read_text())["status"] == "running"

    resumed = train(compose_cfg(overrides(data_root), out_dir=killed))
    full = train(compose_cfg(overrides(data_root), out_dir=tmp_path / "full"))
    assert resumed["epochs_trained"] == 2
    assert strip_s(resumed) == strip_s(full)
    assert strip_s(json.loads((killed / "metrics.json").read_text())) == strip_s(json.loads((tmp_path / "full" / "metrics.json").read_text()))
    assert "resuming from" in (killed / "train.log").read_text()
    assert json.loads((killed / "run.json").read_text())["status"] == "finished"


def test_checkpoint_and_metrics_writes_are_atomic(tmp_path, monkeypatch):
    """A crash while writing leaves the previous file intact and no temporary file behind."""
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint(path, {"epoch": 1})
    real_save = torch.save

    def half_then_crash(obj, f, *a, **k):
        real_save(obj, f, *a, **k)
        f.flush()
        f.truncate(10)          # save_checkpoint writes through a file object
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(torch, "save", half_then_crash)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"epoch": 2})
    monkeypatch.undo()
    assert load_checkpoint(path)["epoch"] == 1
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]

    metrics = tmp_path / "metrics.json"
    save_json(metrics, {"l2_mm_mean": 1.0})
    with pytest.raises(TypeError):
        save_json(metrics, {"l2_mm_mean": object()})          # fails half-way through serialising
    assert json.loads(metrics.read_text()) == {"l2_mm_mean": 1.0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints", "metrics.json"]
