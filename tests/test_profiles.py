"""Profiles compose to what they promise; the paper profile runs one optimisation step."""
from __future__ import annotations

import pytest
import torch

from bench_helpers import compose_cfg, tiny_data, tiny_method
from benchmarks.train import train


def test_default_profile_is_quick_and_labelled():
    cfg = compose_cfg()
    assert cfg.profile_name == "quick"
    assert cfg.dataset.size == "small"
    assert cfg.params.budget_scale == 0.125
    assert cfg.task.name == "reconstruction" and cfg.seed == 2


def test_test_profile_is_tiny():
    cfg = compose_cfg(["profile=test"])
    assert cfg.dataset.size == "tiny" and cfg.train.steps_per_epoch and cfg.train.epochs <= 3


def test_paper_profile_is_spec_section_5():
    cfg = compose_cfg(["profile=paper", "dataset=synth_body"])
    t = cfg.train
    assert (t.epochs, t.batch_size, t.lr, t.lr_decay, t.weight_decay) == (200, 64, 1e-3, 0.98, 5e-5)
    assert t.laplacian == "uniform_l1" and t.laplacian_weight == 0.05 and t.steps_per_epoch is None
    assert cfg.dataset.size == "full" and cfg.params.budget_scale == 1.0 and cfg.seed == 2
    assert cfg.task.normalize is True and cfg.eval.batch_size == 64
    # the profile wins over the dataset's default size, the command line over the profile
    assert compose_cfg(["profile=paper", "dataset.size=small"]).dataset.size == "small"


@pytest.mark.parametrize("task", ["reconstruction", "super_resolution"])
def test_task_configs(task):
    cfg = compose_cfg([f"task={task}"])
    assert cfg.task.name == task
    if task == "super_resolution":
        assert (cfg.task.points, cfg.task.subset, cfg.task.noise) == (1000, "per_batch", 0.0)
        assert list(cfg.eval.sr_points) == [500, 1000, 1500]


def test_paper_profile_one_optimisation_step(tmp_path):
    """The paper's hyper-parameters drive a real step (tiny data so it stays fast)."""
    seen = {}

    def build(cfg, data):
        m = tiny_method(cfg, data)
        seen["model"] = m
        return m

    cfg = compose_cfg(["profile=paper", "train.max_steps=1"], out_dir=tmp_path)
    m = train(cfg, data=tiny_data(n_train=70), build_method=build)
    assert m["steps_trained"] == 1 and m["epochs_trained"] == 1 and m["profile"] == "paper"
    ck = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)
    groups = ck["optimizer"]["param_groups"]
    assert groups[0]["weight_decay"] == 5e-5 and groups[1]["weight_decay"] == 0.0
    assert groups[0]["lr"] == pytest.approx(1e-3 * 0.98)      # StepLR stepped once
    assert ck["scheduler"]["gamma"] == 0.98


@pytest.mark.parametrize("method", ["sis", "lsa_small", "tdeform"])
def test_paper_profile_one_step_with_real_method_and_paper_budget(tmp_path, method):
    """The real method at the paper's decoder budget (face 378K ± 1 %) takes one Adam step."""
    from data_pipelines.hierarchy import build_hierarchy

    data = tiny_data(level=2, n_train=70)
    data.hierarchy = build_hierarchy(data.template_V, data.F)
    cfg = compose_cfg(["profile=paper", "train.max_steps=1", f"method={method}", "eval.dense=false"], out_dir=tmp_path)
    m = train(cfg, data=data)
    assert m["steps_trained"] == 1 and m["method"] == method
    assert abs(m["decoder_params"] - 378_000) <= 3_780
