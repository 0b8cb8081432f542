"""Helpers for the benchmark-loop tests: tiny in-memory data, a tiny MeshMethod, config composition."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from torch import nn

from benchmarks.rundata import RunData

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"


def _icosphere(level: int = 1):
    t = (1 + 5 ** 0.5) / 2
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7],
         [9, 8, 1]]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        cache, nF = {}, []

        def mid(a, b):
            k = (min(a, b), max(a, b))
            if k not in cache:
                m = V[a] + V[b]
                V.append(m / np.linalg.norm(m))
                cache[k] = len(V) - 1
            return cache[k]

        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nF += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = nF
    return np.array(V), np.array(F, dtype=np.int64)


def affine_frames(template_V, n, seed):
    """Meshes = per-mesh affine maps of the template (so the continuous truth is exactly linear)."""
    rng = np.random.default_rng(seed)
    A = np.eye(3)[None] + 0.05 * rng.standard_normal((n, 3, 3))
    t = 0.01 * rng.standard_normal((n, 1, 3))
    return A, t, (np.einsum("nij,vj->nvi", A, template_V) + t)


def tiny_data(n_train=48, n_val=8, n_test=12, seed=0, level=1) -> RunData:
    """Two closed parts (a head-sized sphere and a small 'eye'), metres, affine variation."""
    S, F0 = _icosphere(level)
    n0 = len(S)
    V = np.concatenate([0.09 * S, 0.012 * S + np.array([0.12, 0.0, 0.0])])
    F = np.concatenate([F0, F0 + n0])
    part = np.repeat([0, 1], n0)
    sphere = np.concatenate([S, S])
    A, t, X = affine_frames(V, n_train + n_val + n_test, seed)
    X = X.astype(np.float32)
    tr, va, te = X[:n_train], X[n_train:n_train + n_val], X[n_train + n_val:]
    mean = tr.mean(0)
    std = tr.std(0)
    std[std == 0] = 1
    offs = {"train": 0, "val": n_train, "test": n_train + n_val}

    def gt(split, face_ids, bary, rows=None):
        sl = np.arange({"train": n_train, "val": n_val, "test": n_test}[split]) if rows is None else np.asarray(rows)
        P = sum(V[F[face_ids][:, k]] * bary[:, k, None] for k in range(3))
        g = offs[split] + sl
        return np.einsum("nij,qj->nqi", A[g], P) + t[g]

    tp = np.stack([np.arctan2(np.hypot(sphere[:, 0], sphere[:, 1]), sphere[:, 2]) / np.pi,
                   np.arctan2(sphere[:, 1], sphere[:, 0]) / (2 * np.pi) + 0.5], 1)
    return RunData(name="synth_face", template_V=V, F=F, splits={"train": tr, "val": va, "test": te},
                   mean=mean.astype(np.float32), std=std.astype(np.float32), part=part, sphere=sphere,
                   theta_phi=tp, nominal_vertices=5023, synthetic=True, dense_gt=gt)


class TinyMethod(nn.Module):
    """A miniature SIS-like MeshMethod: global encoder → latent; decoder MLP on [z, sphere, part]."""

    continuous = True

    def __init__(self, data: RunData, latent: int = 8, width: int = 16):
        super().__init__()
        V = data.n_vertices
        self.enc = nn.Linear(V * 3, latent)
        self.dec = nn.Sequential(nn.Linear(latent + 4, width), nn.GELU(), nn.Linear(width, 3))
        self.mixing = nn.Parameter(torch.ones(V, 1))  # stands in for per-vertex mixing matrices
        self.register_buffer("sphere", torch.as_tensor(data.sphere, dtype=torch.float32))
        self.register_buffer("part", torch.as_tensor(data.part, dtype=torch.float32))

    def no_weight_decay(self):
        return ["mixing"]

    def encode(self, batch):
        return self.enc(batch["x"].flatten(1))

    def decode(self, code, query=None):
        if query is None:
            s, p, mix = self.sphere, self.part, self.mixing
        else:
            s, p, mix = query["sphere"].float(), query["part"].float(), 1.0
        B, Q = code.shape[0], s.shape[0]
        inp = torch.cat([code[:, None].expand(B, Q, -1), s[None].expand(B, -1, -1), p[None, :, None].expand(B, -1, 1)], -1)
        return self.dec(inp) * mix

    def forward(self, batch):
        return self.decode(self.encode(batch))

    def decoder_parameters(self):
        return sum(p.numel() for p in self.dec.parameters()) + self.mixing.numel()

    def total_parameters(self):
        return sum(p.numel() for p in self.parameters())


def tiny_method(cfg, data):
    return TinyMethod(data)


def compose_cfg(overrides=(), out_dir=None):
    """Compose conf/config.yaml in-process (hydra.compose) with ``overrides``."""
    ov = list(overrides)
    if not (CONF / "method" / "sis.yaml").is_file():  # until the methods' configs land
        ov = ["~method", "+method.name=tiny"] + ov
    if out_dir is not None:
        ov.append(f"out_dir={out_dir}")
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base=None):
        return compose("config", overrides=ov)


def strip_s(metrics: dict) -> dict:
    """Metrics without timing fields (keys ending in _s)."""
    return {k: v for k, v in metrics.items() if not k.endswith("_s")}


def close(a, b):
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
