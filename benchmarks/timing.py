"""Inference-time protocol (SPEC §6).

Wall time to run a model over the whole test set, with the batches already on the device (data
loading and SR point location excluded), under ``torch.no_grad``, after ``warmup`` warm-up
batches, CUDA-synchronised, as the median of ``repeats`` (≥ 3) full passes.
"""
from __future__ import annotations

import statistics
import time
from typing import Any, Callable, Sequence

import torch

from benchmarks.runtime import environment_info


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_inference(
    run_batch: Callable[[Any], Any],
    batches: Sequence[Any],
    device: torch.device | str = "cpu",
    repeats: int = 3,
    warmup: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, Any]:
    """Time ``run_batch`` over ``batches``; returns ``{"median_s", "repeats_s", ...environment}``.

    ``clock`` is injectable so tests can check the protocol with a fake clock.
    """
    if repeats < 3:
        raise ValueError(f"timing needs at least 3 repeats, got {repeats}")
    if not batches:
        raise ValueError("timing needs at least one batch")
    device = torch.device(device)
    times: list[float] = []
    with torch.no_grad():
        for _ in range(warmup):
            run_batch(batches[0])
        _sync(device)
        for _ in range(repeats):
            _sync(device)
            t0 = clock()
            for b in batches:
                run_batch(b)
            _sync(device)
            times.append(clock() - t0)
    info = environment_info(device)
    info.update(
        {
            "median_s": float(statistics.median(times)),
            "repeats_s": [float(t) for t in times],
            "warmup_batches": int(warmup),
            "batches": len(batches),
        }
    )
    return info
