"""Small face-like templates for the methods tests (no data files).

``face_like()``: 3 closed components — a bumpy ellipsoid "head" and two small "eyeballs" — made from
Fibonacci-sphere points triangulated by their convex hull, so the sphere map of each part is simply
its normalised (centred) vertex positions. The hierarchy comes from ``data_pipelines.hierarchy``;
SR samples from ``data_pipelines.sampling``.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
from scipy.spatial import ConvexHull

from benchmarks.perf import fibonacci_sphere  # shared with the perf suite
from methods.context import TemplateContext




def hull_faces(S: np.ndarray) -> np.ndarray:
    F = ConvexHull(S).simplices.astype(np.int64)
    c = S[F].mean(1)
    n = np.cross(S[F[:, 1]] - S[F[:, 0]], S[F[:, 2]] - S[F[:, 0]])
    flip = (n * c).sum(1) < 0
    F[flip] = F[flip][:, ::-1]
    return F


@lru_cache(maxsize=None)
def face_like(n_head: int = 420, n_eye: int = 60):
    """(V, F, part, sphere): ~540 vertices in 3 components, metres, head ≈ 0.18 m wide."""
    Vs, Fs, parts, spheres, off = [], [], [], [], 0
    for p, (n, centre, radii) in enumerate([
            (n_head, (0.0, 0.0, 0.0), (0.08, 0.10, 0.09)),
            (n_eye, (0.03, 0.02, 0.085), (0.012,) * 3),
            (n_eye, (-0.03, 0.02, 0.085), (0.012,) * 3)]):
        S = fibonacci_sphere(n)
        F = hull_faces(S)
        bump = 1 + (0.08 * np.sin(3 * S[:, 0]) * np.cos(2 * S[:, 1]) if p == 0 else 0)
        V = S * np.asarray(radii) * np.asarray(bump)[..., None] + np.asarray(centre)
        Vs.append(V), Fs.append(F + off), parts.append(np.full(n, p)), spheres.append(S)
        off += n
    return np.concatenate(Vs), np.concatenate(Fs), np.concatenate(parts), np.concatenate(spheres)


@lru_cache(maxsize=None)
def hierarchy(n_head: int = 420, n_eye: int = 60):
    from data_pipelines.hierarchy import build_hierarchy
    V, F, _, _ = face_like(n_head, n_eye)
    return build_hierarchy(V, F)


def deform(V: np.ndarray, part: np.ndarray, t: float) -> np.ndarray:
    """A smooth expression-like deformation of the template (metres), intensity t."""
    out = V.copy()
    head = part == 0
    x, y, z = V[head].T
    out[head, 1] += t * 0.01 * np.exp(-((y + 0.05) / 0.03) ** 2) * np.sign(z)      # "jaw"
    out[head, 0] += t * 0.005 * np.sin(20 * y)
    for p in (1, 2):
        c = V[part == p].mean(0)
        a = 0.3 * t
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        out[part == p] = (V[part == p] - c) @ R.T + c                                     # gaze
    return out


def make_context(mean=None, std=None, name: str = "synth_face", **kw) -> TemplateContext:
    V, F, part, S = face_like(**kw)
    h = hierarchy(**kw)
    return TemplateContext.from_arrays(V, F, part, S, level_sizes=h.vertices, down=h.down, up=h.up,
                                       neighbours=h.neighbours, mean=mean, std=std,
                                       level_faces=h.faces, name=name)


def normalised_context_and_data(n_meshes: int = 8, seed: int = 0):
    """Context with per-vertex stats from a few deformed meshes, and those meshes (metres)."""
    V, F, part, _ = face_like()
    rng = np.random.default_rng(seed)
    X = np.stack([deform(V, part, t) for t in rng.uniform(-1, 1, n_meshes)])
    mean, std = X.mean(0), X.std(0)
    std = np.maximum(std, 1e-3)
    return make_context(mean=mean, std=std), X


def sr_batch(ctx: TemplateContext, x_norm: torch.Tensor, n_points: int = 200, seed: int = 0,
             subset: str = "per_batch") -> dict:
    """A super-resolution batch (contracts.md) drawn with data_pipelines.sampling."""
    from data_pipelines.sampling import SuperResolutionSampler
    sampler = SuperResolutionSampler(ctx.part.numpy(), ctx.sphere.numpy())
    s = sampler.sample(n_points, x_norm.shape[0], np.random.default_rng(seed), subset=subset).to_torch()
    pts = x_norm[torch.arange(x_norm.shape[0])[:, None], s.sample_ids]
    return {"x": x_norm, "sr": s, "points_xyz": pts}, sampler


def single_mesh():
    """(ctx, x (1,V,3) normalised): one deformed mesh of the face-like template."""
    ctx, X = normalised_context_and_data()
    x = ((torch.as_tensor(X, dtype=torch.float32) - ctx.mean) / ctx.std)[:1]
    return ctx, x


def overfit(model, batch: dict, target: torch.Tensor, steps: int, lr: float = 3e-3):
    """Adam on mean L1 for ``steps`` steps with a linear lr decay to 0 (a stable final value);
    returns (initial loss, final loss evaluated after the last step)."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1 - s / steps)
    first = None
    for _ in range(steps):
        opt.zero_grad()
        loss = (model(batch) - target).abs().mean()
        loss.backward()
        opt.step()
        sched.step()
        first = float(loss.detach()) if first is None else first
    with torch.no_grad():
        return first, float((model(batch) - target).abs().mean())


def grads_everywhere(model, loss) -> list[str]:
    """Names of trainable parameters that got no (or an all-zero) gradient."""
    loss.backward()
    return [n for n, p in model.named_parameters() if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)]


import pytest  # noqa: E402


@pytest.fixture(autouse=False)
def one_thread():
    """Run a test on one intra-op thread (2 contended cores: threads spin-wait); restore after."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
