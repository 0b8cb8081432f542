"""Evaluation: re-scoring a run dir, super-resolution by input size with shared subsets, dense error."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from bench_helpers import compose_cfg, strip_s, tiny_data, tiny_method
from benchmarks.evaluate import evaluate
from benchmarks.train import train
from data_pipelines.errors import UserError

BASE = ["profile=test"]


@pytest.fixture(scope="module")
def data():
    return tiny_data()


def test_evaluate_rescores_the_best_checkpoint(tmp_path, data):
    cfg = compose_cfg(BASE, out_dir=tmp_path)
    m = train(cfg, data=data, build_method=tiny_method)
    timing = json.loads((tmp_path / "timing.json").read_text())
    e = evaluate(cfg, data=data, build_method=tiny_method)
    # the same metrics as training wrote, training's own keys (epochs, steps, best epoch) kept
    assert strip_s(e) == strip_s(m) and e["train_s"] == m["train_s"] and "eval_s" in e
    assert json.loads((tmp_path / "metrics.json").read_text())["l2_mm_mean"] == e["l2_mm_mean"]
    t = json.loads((tmp_path / "timing.json").read_text())
    assert t["environment"]["device"] == timing["environment"]["device"] and t["epochs_s"] == timing["epochs_s"]
    with pytest.raises(UserError, match="evaluate one seed at a time"):
        evaluate(compose_cfg(BASE + ["seeds=[2,3]"], out_dir=tmp_path), data=data, build_method=tiny_method)
    last = evaluate(compose_cfg(BASE + ["eval.checkpoint=last"], out_dir=tmp_path), data=data, build_method=tiny_method)
    assert last["checkpoint"] == "last"


def test_evaluate_without_checkpoint_is_a_clear_error(tmp_path, data):
    with pytest.raises(UserError, match="no checkpoint to evaluate"):
        evaluate(compose_cfg(BASE, out_dir=tmp_path), data=data, build_method=tiny_method)


def test_evaluate_refuses_checkpoint_of_other_config(tmp_path, data):
    train(compose_cfg(BASE, out_dir=tmp_path), data=data, build_method=tiny_method)
    with pytest.raises(UserError, match="different config"):
        evaluate(compose_cfg(BASE + ["train.laplacian=off"], out_dir=tmp_path), data=data, build_method=tiny_method)


class Interp(nn.Module):
    """BCI in model space (exact BCI with task.normalize=false): v(q) = Σ λ_k v_k."""

    continuous = True
    trainable = False

    def encode(self, batch):
        return batch["points_xyz"]

    def decode(self, code, query=None):
        sr = query["sr"]
        B = code.shape[0]
        tri, bary = sr.tri, sr.bary.to(code.dtype)
        g = torch.gather(code, 1, tri.reshape(B, -1)[..., None].expand(-1, -1, 3)).reshape(*tri.shape, 3)
        return (g * bary[..., None]).sum(2)

    def forward(self, batch):
        return self.decode(self.encode(batch), {"sr": batch["sr"]})


SR = BASE + ["task=super_resolution", "task.normalize=false"]


def test_super_resolution_reports_nominal_point_counts_with_shared_subsets(tmp_path, data):
    build = lambda cfg, d: Interp()
    a = train(compose_cfg(SR, out_dir=tmp_path / "a"), data=data, build_method=build)
    assert set(a["l2_mm_by_points"]) == {"500", "1000", "1500"}
    assert a["l2_mm_mean"] == pytest.approx(a["l2_mm_by_points"]["1000"])
    assert a["points"] == {"500": 8, "1000": 17, "1500": 25}   # scaled by V / 5023, V = 84
    assert all(v > 0 for v in a["l2_mm_by_points"].values())
    # the same seed gives the same subsets (another method would see the same points)
    b = train(compose_cfg(SR, out_dir=tmp_path / "b"), data=data, build_method=build)
    assert strip_s(a) == strip_s(b)
    c = train(compose_cfg(SR + ["seed=9"], out_dir=tmp_path / "c"), data=data, build_method=build)
    assert c["l2_mm_by_points"] != a["l2_mm_by_points"]
    # dense decoding through located dense queries
    assert a["dense_mode"] == "decoded" and np.isfinite(a["dense_l2_mm"])


def test_super_resolution_noise_changes_the_input_and_subset_only_training(tmp_path, data):
    """task.noise changes the evaluation inputs; task.subset governs only the training batches:
    evaluation always draws per test mesh (paired across methods, issue 10)."""
    build = lambda cfg, d: Interp()
    base = train(compose_cfg(SR, out_dir=tmp_path / "a"), data=data, build_method=build)
    noisy = train(compose_cfg(SR + ["task.noise=1.0"], out_dir=tmp_path / "b"), data=data, build_method=build)
    per_mesh = train(compose_cfg(SR + ["task.subset=per_mesh"], out_dir=tmp_path / "c"), data=data, build_method=build)
    assert noisy["l2_mm_mean"] != base["l2_mm_mean"] and noisy["sr_inputs"]["noise_mm"] == 1.0
    assert per_mesh["l2_mm_per_mesh"] == base["l2_mm_per_mesh"]


def test_trained_super_resolution_method(tmp_path, data):
    """A trainable SR method goes through the loop (sampled subsets during training)."""

    class Learned(Interp):
        trainable = True

        def __init__(self):
            super().__init__()
            self.scale = nn.Parameter(torch.ones(1))

        def forward(self, batch):
            return super().forward(batch) * self.scale

    m = train(compose_cfg(SR, out_dir=tmp_path), data=data, build_method=lambda cfg, d: Learned())
    assert m["epochs_trained"] == 2 and m["total_params"] == 1


def test_qualitative_npz_written_by_evaluate_model(tmp_path):
    """evaluate_model(out=...) leaves test mesh 0's prediction/target in metres for the report."""
    import numpy as np

    from benchmarks.evaluate import write_qualitative
    from benchmarks.report import load_qualitative

    pred = np.random.default_rng(0).normal(size=(10, 3))
    write_qualitative(tmp_path / "qualitative.npz", pred, pred + 0.001, np.array([[0, 1, 2]]), 1000)
    q = load_qualitative(tmp_path / "qualitative.npz")
    assert q is not None
    assert np.allclose(q["pred"], pred, atol=1e-6) and int(q["points"]) == 1000
    err_mm = np.linalg.norm(q["pred"] - q["target"], axis=1) * 1000
    assert np.allclose(err_mm, np.sqrt(3), atol=1e-3)


def test_super_resolution_methods_never_see_the_full_mesh(tmp_path, data):
    """The SR batch holds the sparse input only; the full mesh (the target) is withheld."""
    from benchmarks.batches import BatchMaker

    cfg = compose_cfg(SR, out_dir=tmp_path)
    bm = BatchMaker(data, cfg, torch.device("cpu"))
    b = bm.make(np.asarray(data.splits["train"][:2]), np.random.default_rng(0), 17)
    assert "x" not in b and b.get("x") is None and b.target.shape == (2, data.n_vertices, 3)
    with pytest.raises(UserError, match=r"read batch\['x'\].*withheld.*points_xyz"):
        b["x"]

    class Peeking(Interp):
        def forward(self, batch):
            return batch["x"]

    with pytest.raises(UserError, match="withheld"):
        train(compose_cfg(SR, out_dir=tmp_path / "peek"), data=data, build_method=lambda cfg, d: Peeking())
    rec = compose_cfg(BASE, out_dir=tmp_path)
    r = BatchMaker(data, rec, torch.device("cpu")).make(np.asarray(data.splits["train"][:2]))
    assert r["x"] is r.target


class ShapeOrNan(nn.Module):
    """Bad outputs a new method's author might produce (mode: shape | nan_eval | dense_shape)."""

    def __init__(self, data, mode):
        super().__init__()
        self.mode, self.w = mode, nn.Parameter(torch.zeros(1))
        self.continuous = mode == "dense_shape"
        self.sphere = torch.as_tensor(data.sphere, dtype=torch.float32)

    def encode(self, batch):
        return batch["x"]

    def decode(self, code, query=None):
        y = code + self.w
        if self.mode == "shape":
            y = y[..., :1]
        if self.mode == "nan_eval" and not torch.is_grad_enabled():
            y = y * float("nan")
        return y                      # dense_shape: ignores the query (template vertices only)

    def forward(self, batch):
        return self.decode(self.encode(batch))


@pytest.mark.parametrize("mode,match", [
    ("shape", r"method ShapeOrNan: forward\(batch\) returned shape \(\d+, \d+, 1\), expected \(\d+, \d+, 3\)"),
    ("nan_eval", r"prediction of val mesh 0 contains NaN or Inf"),
    ("dense_shape", r"decode\(code, query\) of the dense query returned shape \(\d+, 84, 3\), expected"),
])
def test_bad_method_outputs_are_one_clear_error_and_leave_a_failed_run(tmp_path, data, mode, match):
    with pytest.raises(UserError, match=match):
        train(compose_cfg(BASE, out_dir=tmp_path), data=data, build_method=lambda cfg, d: ShapeOrNan(d, mode))
    assert not (tmp_path / "metrics.json").exists()
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["status"] == "failed" and run["error"].startswith("UserError: method ShapeOrNan")


def test_run_data_check_accepts_runs_recorded_before_the_hierarchy_was(tmp_path, monkeypatch):
    """run.json written before the hierarchy was part of a run's identity lacks it: not recorded, not
    other data; a recorded one that differs, or another prepared file, is refused."""
    from benchmarks import evaluate as E

    monkeypatch.setattr(E, "data_identity", lambda data: {"train.npy": "t", "sphere": "s", "hierarchy": "h"})
    data = type("D", (), {"manifest": {"folder": "data/prepared/x"}})()
    for prev, ok in (({"train.npy": "t", "sphere": "s"}, True), ({"train.npy": "t", "sphere": "s", "hierarchy": "h"}, True),
                     ({"train.npy": "t", "sphere": "s", "hierarchy": "g"}, False),
                     ({"train.npy": "t", "sphere": "s", "labels.npy": "l"}, False)):
        (tmp_path / "run.json").write_text(json.dumps({"data": prev}))
        if ok:
            E.check_run_data(tmp_path, data)
        else:
            with pytest.raises(UserError, match="holds a run trained on other data"):
                E.check_run_data(tmp_path, data)
