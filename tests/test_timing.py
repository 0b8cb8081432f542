"""Inference-timing protocol with a fake model and a fake clock (no wall-time thresholds)."""
from __future__ import annotations

import pytest
import torch

from benchmarks.timing import time_inference


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def make_model(clock, costs):
    """A 'model' whose n-th call advances the fake clock by costs[n] and records grad mode."""
    calls = []

    def run(batch):
        calls.append((batch, torch.is_grad_enabled()))
        clock.t += costs[len(calls) - 1]

    return run, calls


def test_median_of_repeats_and_warmup_excluded():
    clock = FakeClock()
    # warm-up call costs 100; then 3 repeats over 2 batches: (1+2), (5+5), (2+2)
    run, calls = make_model(clock, [100, 1, 2, 5, 5, 2, 2])
    res = time_inference(run, ["a", "b"], "cpu", repeats=3, warmup=1, clock=clock)
    assert res["repeats_s"] == [3, 10, 4]
    assert res["median_s"] == 4
    assert res["warmup_batches"] == 1 and res["batches"] == 2
    assert [c[0] for c in calls] == ["a", "a", "b", "a", "b", "a", "b"]
    assert not any(grad for _, grad in calls)        # torch.no_grad
    for key in ("device", "threads", "torch"):
        assert key in res
    assert res["device"] == "cpu"


def test_at_least_three_repeats():
    clock = FakeClock()
    run, _ = make_model(clock, [0] * 10)
    with pytest.raises(ValueError):
        time_inference(run, ["a"], repeats=2, clock=clock)
    with pytest.raises(ValueError):
        time_inference(run, [], repeats=3, clock=clock)


def test_more_repeats_odd_median():
    clock = FakeClock()
    run, _ = make_model(clock, [0, 9, 1, 7, 3, 5])
    assert time_inference(run, ["x"], repeats=5, warmup=1, clock=clock)["median_s"] == 5
