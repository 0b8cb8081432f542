"""Batch construction shared by training and evaluation (docs/contracts.md, "methods").

A batch (``Batch``, a dict) is ``{"x": (B,V,3) float32}`` in model space (normalised when
``task.normalize``). The super-resolution task gives the method ``"sr"`` (an ``SRSample`` whose
fields are tensors) and ``"points_xyz"`` (B,S,3) input coordinates in model space (with
``task.noise`` σ mm added in metres first) and **no** ``"x"``: the full mesh is its target, so a
super-resolution method never sees what it is scored against (reading ``batch["x"]`` there is one
clear error). The training target travels beside the dict, as ``Batch.target``.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from benchmarks.rundata import RunData
from data_pipelines.errors import UserError


def is_sr(cfg: DictConfig) -> bool:
    return str(cfg.task.name) == "super_resolution"


def actual_points(nominal: int, data: RunData) -> int:
    """Nominal SR point count (for full-size templates) scaled by V / nominal vertices, rounded."""
    from data_pipelines.sampling import scaled_points

    return scaled_points(int(nominal), data.n_vertices, int(data.nominal_vertices))


class Batch(dict):
    """A method's input (a dict) and, beside it, ``target`` (B,V,3): the full mesh in model space.

    Reconstruction: ``batch["x"] is batch.target``. Super-resolution: no ``"x"`` key; asking for it
    raises one ``UserError`` saying what the method may read."""

    target: torch.Tensor

    def __missing__(self, key):
        if key == "x" and "sr" in self:
            raise UserError("super-resolution: the method read batch['x'], the full mesh it is scored against; "
                            "it is withheld: read the sparse input batch['points_xyz'] (B,S,3) and batch['sr']")
        raise KeyError(key)


def target_of(batch: dict) -> torch.Tensor:
    """The training target of ``batch`` (``Batch.target``; a plain dict: its ``"x"``)."""
    target = getattr(batch, "target", None)
    return batch["x"] if target is None else target


class BatchMaker:
    """Turns (B,V,3) metre arrays into model batches on ``device``."""

    def __init__(self, data: RunData, cfg: DictConfig, device: torch.device):
        self.data = data
        self.cfg = cfg
        self.device = device
        self.normalize = bool(cfg.task.get("normalize", True))
        self.mean = torch.as_tensor(np.asarray(data.mean, dtype=np.float32), device=device)
        self.std = torch.as_tensor(np.asarray(data.std, dtype=np.float32), device=device)
        self.sr = is_sr(cfg)
        self.sampler = None
        if self.sr:
            from data_pipelines.sampling import SuperResolutionSampler

            # paired evaluation draws hundreds of subsets per run: allow more redraws of a part whose
            # few sampled points miss the centre (identical results whenever 100 would have sufficed)
            self.sampler = SuperResolutionSampler(data.part, data.sphere, max_redraws=1000)
            self.subset = str(cfg.task.get("subset", "per_batch"))
            self.noise_m = float(cfg.task.get("noise", 0.0) or 0.0) / 1000.0

    # model space <-> metres -----------------------------------------------------------------
    def to_model(self, x_m: torch.Tensor, ids: torch.Tensor | None = None) -> torch.Tensor:
        if not self.normalize:
            return x_m
        mean, std = (self.mean, self.std) if ids is None else (self.mean[ids], self.std[ids])
        return (x_m - mean) / std

    def to_metres(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean if self.normalize else x

    # batches --------------------------------------------------------------------------------
    def make(self, x_m: np.ndarray, rng: np.random.Generator | None = None, n_points: int | None = None,
             inputs: "tuple[Any, np.ndarray | None] | None" = None) -> Batch:
        """``x_m`` (B,V,3) metres → batch dict (SR needs ``rng`` and the actual ``n_points``, or
        ``inputs`` = (SRSample, noise (B,S,3) metres or None) drawn beforehand, see ``paired_inputs``)."""
        xm = torch.as_tensor(np.asarray(x_m, dtype=np.float32), device=self.device)
        # "normalized": the model space of this batch (task.normalize), for methods that convert to metres (BCI)
        batch = Batch(normalized=self.normalize)
        batch.target = self.to_model(xm)
        if not self.sr:
            batch["x"] = batch.target
        else:
            if inputs is not None:
                s, noise = inputs
            else:
                assert rng is not None and n_points is not None
                s = self.sampler.sample(n_points, xm.shape[0], rng, subset=self.subset)
                noise = (rng.normal(0.0, self.noise_m, size=(xm.shape[0], s.sample_ids.shape[1], 3))
                         if self.noise_m > 0 else None)
            ids = torch.as_tensor(np.asarray(s.sample_ids), dtype=torch.long, device=self.device)  # (B,S)
            pts = torch.gather(xm, 1, ids[..., None].expand(-1, -1, 3))
            if noise is not None:
                pts = pts + torch.as_tensor(np.asarray(noise, dtype=np.float32), device=self.device)
            batch["points_xyz"] = self.to_model(pts, ids) if self.normalize else pts
            batch["sr"] = s.to_torch(self.device)
        return batch


# -- paired evaluation inputs (issue 10) --------------------------------------------------------
SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
_SR_TAG = 0x5352   # "SR": keeps these streams apart from the training draws ([seed, epoch, step, 1])


def sr_input_rng(seed: int, split: str, mesh: int, repeat: int, nominal_points: int) -> np.random.Generator:
    """The generator of one evaluation input: it depends only on (seed, split, mesh index in the
    split, repeat, nominal point count), so every method is scored on exactly the same subsets."""
    return np.random.default_rng([int(seed), _SR_TAG, SPLIT_CODES[split], int(mesh), int(repeat), int(nominal_points)])


def paired_inputs(bm: BatchMaker, seed: int, split: str, rows: np.ndarray, repeat: int, nominal_points: int,
                  n_points: int) -> tuple[Any, np.ndarray | None]:
    """(SRSample of the meshes ``rows``, one subset each, noise (B,S,3) metres or None) for ``BatchMaker.make``."""
    from data_pipelines.sampling import SRSample

    samples, noises = [], []
    for i in np.asarray(rows, dtype=np.int64):
        rng = sr_input_rng(seed, split, int(i), repeat, nominal_points)
        s = bm.sampler.sample(n_points, 1, rng, subset="per_mesh")
        samples.append(s)
        if bm.noise_m > 0:
            noises.append(rng.normal(0.0, bm.noise_m, size=(1, s.sample_ids.shape[1], 3)))
    s0 = samples[0]
    stacked = SRSample(np.concatenate([s.sample_ids for s in samples]), s0.part_offsets,
                       np.concatenate([s.tri for s in samples]), np.concatenate([s.bary for s in samples]), s0.query_ids)
    return stacked, (np.concatenate(noises) if noises else None)
