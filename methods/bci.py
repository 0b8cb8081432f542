"""BCI baseline: barycentric interpolation of the sampled input points (SPEC §4; no parameters).

v̂(q) = Σ_k λ_k v_k over the containing spherical triangle (1, 2, 3) of the query's samples, with
the same triangles and central barycentric weights λ the learned SR models use.
``space: metric`` (default) interpolates in metres — input points are de-normalised with their own
per-vertex mean/std and the result is normalised with the query's — so BCI equals the reference
code's interpolation of raw metres; ``space: input`` interpolates the inputs as given. A batch whose
``normalized`` flag is False (``task.normalize=false``, the reference variant) is in metres already:
both spaces then interpolate it as given, and the result is in metres (what the caller expects).
"""
from __future__ import annotations

import torch

from data_pipelines.errors import UserError

from .base import MeshMethod, query_sr, sr_tensors

SPACES = ("metric", "input")


class BCI(MeshMethod):
    continuous = True
    trainable = False
    method_name = "bci"
    tasks = ("super_resolution",)

    def __init__(self, context, name: str | None = None, family: str | None = None, space: str = "metric"):
        super().__init__(context, name, family)
        if space not in SPACES:
            raise UserError(f"method.space: unknown value {space!r} (expected one of {SPACES})")
        self.space = space
        self.register_buffer("mean", context.mean.clone(), persistent=False)
        self.register_buffer("std", context.std.clone(), persistent=False)

    def decoder_parameters(self) -> int:
        return 0

    def encode(self, batch: dict) -> dict:
        sr = sr_tensors(batch, self.method_name)
        pts = sr["points_xyz"].to(torch.float64)
        # de-normalise only what is normalised: dividing metres by the std of a rigid part (~1e-12) gave
        # 1e15 mm errors under task.normalize=false
        convert = self.space == "metric" and bool(batch.get("normalized", True))
        if convert:
            ids = sr["sample_ids"].to(self.std.device)
            pts = pts.to(self.std.device) * self.std[ids].double() + self.mean[ids].double()
        return {"points": pts, "sr": sr, "convert": convert}

    def decode(self, code: dict, query: dict | None = None) -> torch.Tensor:
        pts, sr = code["points"], code["sr"]
        convert = code.get("convert", self.space == "metric")
        if query is None:
            qids = sr["query_ids"].to(self.std.device)
            tri, bary = sr["tri"], sr["bary"]
            mean, std = self.mean[qids], self.std[qids]
        else:
            tri, bary = query_sr(query, self.method_name)
            mean, std = query.get("mean"), query.get("std")
            if convert and (mean is None or std is None):
                raise UserError("bci: a metric-space query needs 'mean' and 'std'")
        B, S, _ = pts.shape
        if tri.numel() and (tri.min() < 0 or tri.max() >= S):
            raise UserError("bci: sr.tri indices outside the samples")
        tri, bary = tri.to(pts.device), bary.to(pts.device)
        flat = (tri + torch.arange(B, device=pts.device)[:, None, None] * S).reshape(-1)
        vk = pts.reshape(B * S, 3).index_select(0, flat).reshape(*tri.shape, 3)
        v = (bary.to(torch.float64)[..., None] * vk).sum(2)
        if convert:
            v = (v - torch.as_tensor(mean).to(v.device).double()) / torch.as_tensor(std).to(v.device).double()
        return v.float()
