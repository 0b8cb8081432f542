"""The common method interface (SPEC §4; docs/contracts.md ``MeshMethod``).

Every method is an ``nn.Module`` built by ``hydra.utils.instantiate(cfg.method, context=ctx)``
with ``ctx`` a ``methods.context.TemplateContext``. It provides

* ``continuous`` — can it decode at arbitrary query points (Table I ✓/✗ column);
* ``encode(batch)`` — batch ``{"x": (B,V,3) normalised}`` (+ ``"sr"``, ``"points_xyz"`` for
  super-resolution) → a latent / feature code;
* ``decode(code, query=None)`` → (B,Q,3) in normalised space; ``None`` = the template vertices;
  a query dict comes from ``TemplateContext.query_from_faces`` / ``query_from_sphere``;
* ``forward(batch)`` = ``decode(encode(batch))`` → (B,V,3);
* ``decoder_parameters()`` / ``total_parameters()`` (SPEC §4.8; the paper counts the decoder only)
  and ``parameter_count(kind)`` for ``params.count``;
* ``budget_target`` — the decoder target the widths were solved for (None: widths given/no budget).

A user's own method needs nothing from this package beyond following the same interface
(subclassing ``MeshMethod`` is optional but gives the batch checks and counting for free).
"""
from __future__ import annotations

from typing import Any, Iterable

import torch
from torch import nn

from data_pipelines.errors import UserError


TASKS = ("reconstruction", "super_resolution")
NO_DECAY_RULES = ("per_vertex", "reference")     # train.no_decay (MeshMethod.no_weight_decay)


class MeshMethod(nn.Module):
    continuous: bool = False
    method_name: str = "method"
    budget_target: int | None = None
    # what encode() reads: the whole mesh (reconstruction) or the sparse input points of a
    # super-resolution batch; a method used for another task would be scored on the wrong input
    tasks: tuple[str, ...] = ("reconstruction",)

    def __init__(self, context, name: str | None = None, family: str | None = None):
        super().__init__()
        if name:
            self.method_name = str(name)
        if context is None:
            raise UserError(f"method {type(self).__name__}: a TemplateContext is required "
                            "(hydra.utils.instantiate(cfg.method, context=ctx))")
        self.context = context
        # dataset family (face | body | generic): picks the paper budget and default layouts;
        # configs pass ``dataset.kind``, else it is guessed from the dataset name
        self.family = str(family) if family else getattr(context, "family", "generic")
        if self.family not in ("face", "body", "generic"):
            raise UserError(f"dataset.kind: unknown family {family!r} (expected face or body)")

    # -- interface -------------------------------------------------------------------------------
    def encode(self, batch: dict) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def decode(self, code: Any, query: dict | None = None) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    def forward(self, batch: dict) -> torch.Tensor:
        return self.decode(self.encode(batch))

    def decoder_modules(self) -> Iterable[nn.Module]:
        """Modules whose parameters form the decoder (default: everything)."""
        return [self]

    def decoder_parameters(self) -> int:
        seen, n = set(), 0
        for m in self.decoder_modules():
            for p in m.parameters():
                if id(p) not in seen:
                    seen.add(id(p))
                    n += p.numel()
        return n

    def total_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def parameter_count(self, kind: str = "decoder") -> int:
        if kind not in ("decoder", "total"):
            raise UserError(f"params.count: unknown value {kind!r} (expected 'decoder' or 'total')")
        return self.decoder_parameters() if kind == "decoder" else self.total_parameters()

    def no_weight_decay(self, rule: str = "per_vertex") -> list[str]:
        """Parameters without weight decay (``train.no_decay``), as each layer lists them in its
        ``no_decay`` map. ``per_vertex`` (SPEC §5): the per-vertex parameters — LSA-Conv's per-vertex
        mixing matrices, LSA-small's per-vertex coefficients. ``reference``: what the author's code
        exempts, every parameter it names ``adjweight`` — LSA-Conv's per-vertex matrices and
        LSA-small's 8 shared bases (its per-vertex coefficients are decayed there)."""
        if rule not in NO_DECAY_RULES:
            raise UserError(f"train.no_decay: unknown value {rule!r} (expected one of {NO_DECAY_RULES})")
        out = []
        for prefix, module in self.named_modules():
            for name in getattr(module, "no_decay", {}).get(rule, ()):
                out.append(f"{prefix}.{name}" if prefix else name)
        return out

    # -- batch checks ----------------------------------------------------------------------------
    def check_x(self, batch: dict) -> torch.Tensor:
        if not isinstance(batch, dict) or "x" not in batch:
            raise UserError(f"{self.method_name}: batch must be a dict with 'x' (B,V,3)")
        x = torch.as_tensor(batch["x"])
        V = self.context.n_vertices
        if x.dim() != 3 or x.shape[1:] != (V, 3):
            raise UserError(f"{self.method_name}: batch 'x' has shape {tuple(x.shape)}, expected (B,{V},3) "
                            "for this template")
        if not torch.isfinite(x).all():
            raise UserError(f"{self.method_name}: batch 'x' contains NaN or Inf")
        return x.float()


def check_task(model: nn.Module, task: str) -> None:
    """Refuse a method for a task it does not implement (``tasks``; classes without it: any), and a
    module without ``forward`` (a plain ``nn.Module`` with only ``encode``/``decode``: torch's own
    error would come as a traceback from the first training step)."""
    if type(model).forward is nn.Module.forward:
        name = getattr(model, "method_name", type(model).__name__)
        raise UserError(f"method {name}: {type(model).__module__}.{type(model).__qualname__} has no forward(batch) "
                        "(→ (B, points, 3)); define it (e.g. `return self.decode(self.encode(batch))`) or subclass "
                        "methods.base.MeshMethod, which does")
    tasks = getattr(model, "tasks", None)
    if tasks is None or task in tasks:
        return
    name = getattr(model, "method_name", type(model).__name__)
    raise UserError(f"method {name}: does not do task={task} (its tasks: {', '.join(tasks)}); "
                    f"use task={tasks[0]}" + (" or another method" if len(tasks) == 1 else ""))


def query_sr(query: dict, name: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(tri, bary) of a dense SR query: ``query["sr"]`` (SRSample from
    ``SuperResolutionSampler.locate_queries``, as tensors) or ``query["tri"]``/``query["bary"]``."""
    src = query.get("sr", query)
    get = (lambda k: src.get(k)) if isinstance(src, dict) else (lambda k: getattr(src, k, None))
    tri, bary = get("tri"), get("bary")
    if tri is None or bary is None:
        raise UserError(f"{name}: a query needs 'sr' (located SRSample) or 'tri'/'bary' (B,Q,3)")
    return torch.as_tensor(tri).long(), torch.as_tensor(bary).to(torch.float64)


def sr_tensors(batch: dict, name: str) -> dict:
    """The SRSample of a super-resolution batch as a dict of tensors (accepts a dataclass or dict)."""
    if "sr" not in batch or "points_xyz" not in batch:
        raise UserError(f"{name}: super-resolution batch needs 'sr' (SRSample) and 'points_xyz'")
    sr = batch["sr"]
    get = (lambda k: sr[k]) if isinstance(sr, dict) else (lambda k: getattr(sr, k))
    out = {}
    for k in ("sample_ids", "part_offsets", "tri", "bary", "query_ids"):
        try:
            v = get(k)
        except (KeyError, AttributeError):
            raise UserError(f"{name}: batch 'sr' lacks field '{k}'") from None
        out[k] = torch.as_tensor(v)
    out["bary"] = out["bary"].to(torch.float64)
    for k in ("sample_ids", "part_offsets", "tri", "query_ids"):
        out[k] = out[k].long()
    pts = torch.as_tensor(batch["points_xyz"]).float()
    if not torch.isfinite(pts).all() or not torch.isfinite(out["bary"]).all():
        raise UserError(f"{name}: 'points_xyz' or 'sr.bary' contains NaN or Inf")
    B, S = out["sample_ids"].shape
    if pts.shape != (B, S, 3) or out["tri"].shape[0] != B or out["tri"].shape != out["bary"].shape:
        raise UserError(f"{name}: inconsistent SR batch shapes: points_xyz {tuple(pts.shape)}, "
                        f"sample_ids {(B, S)}, tri {tuple(out['tri'].shape)}, bary {tuple(out['bary'].shape)}")
    out["points_xyz"] = pts
    return out
