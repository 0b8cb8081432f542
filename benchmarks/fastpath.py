"""Training fast path (issue 5): ``train.precision`` = ``fp32`` | ``bf16`` | ``auto``.

``auto`` is resolved per device by ``benchmarks.runtime.resolve_precision`` (bf16 only where it is
native and measures faster, else fp32); the functions below take the resolved ``fp32`` / ``bf16``.

``bf16`` runs the model's forward pass (and so its backward) under ``torch.autocast`` with
bfloat16: matrix products use bf16 inputs with fp32 accumulation (AMX-BF16 / AVX512-BF16 on recent
Intel CPUs, tensor cores on GPUs); parameters, optimiser state and the loss stay float32
(``forward_loss`` casts the prediction to float32 before the loss). Sphere coordinates are not
affected: the Fourier code is computed in float64 and only its float32 result enters a matmul.

Evaluation (``benchmarks.evaluate``) always runs in float32, so reported errors and the Table I time
column do not depend on this option. Tolerances of bf16 against fp32 are checked in
``tests/test_perf.py``; before/after throughput is in ``results/perf.md``.

``torch.compile`` was measured and rejected (results/perf.md): on 2 CPU cores it took ~150 s to
compile one training step and the compiled fp32 step was slower than eager.
"""
from __future__ import annotations

import contextlib
from typing import Any, Callable

import torch

from benchmarks.batches import target_of
from data_pipelines.errors import UserError

PRECISIONS = ("fp32", "bf16", "auto")


def check_precision(precision: str) -> str:
    p = str(precision or "fp32").lower()
    if p not in PRECISIONS:
        raise UserError(f"train.precision={precision!r}: unknown value (use one of {', '.join(PRECISIONS)})")
    return p


def autocast(precision: str, device: torch.device | str = "cpu"):
    """Context manager for the forward pass: ``nullcontext`` for fp32, bf16 autocast otherwise."""
    p = check_precision(precision)
    if p == "auto":
        raise ValueError("autocast: resolve train.precision=auto first (benchmarks.runtime.resolve_precision)")
    if p == "fp32":
        return contextlib.nullcontext()
    dev = torch.device(device).type
    return torch.autocast(device_type=dev, dtype=torch.bfloat16)


def forward_loss(model: torch.nn.Module, batch: dict[str, Any], loss_fn: Callable, precision: str = "fp32",
                 device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """(prediction float32, loss) of one batch: the forward under ``autocast(precision)``, the loss in fp32."""
    with autocast(precision, device):
        pred = model(batch)
    target = target_of(batch)
    check_prediction(model, pred, tuple(target.shape), "forward(batch)")
    pred = pred.float()
    return pred, loss_fn(pred, target)


def check_prediction(model: torch.nn.Module, pred: Any, expected: tuple[int, ...], call: str) -> None:
    """One clear error when a method's output is not a tensor of the ``expected`` shape."""
    name = getattr(model, "method_name", type(model).__name__)
    if not isinstance(pred, torch.Tensor):
        raise UserError(f"method {name}: {call} returned {type(pred).__name__}, expected a tensor of shape {expected}")
    if tuple(pred.shape) != tuple(expected):
        raise UserError(f"method {name}: {call} returned shape {tuple(pred.shape)}, expected {tuple(expected)} "
                        "(meshes, points, xyz)")
