"""Error metrics (SPEC §6) and the dense (arbitrary-resolution) query points.

Everything here is plain numpy / torch with no I/O, so it is unit-tested on known displacements.
Units: inputs in metres, reported errors in millimetres.
"""
from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np
import torch


# ---------------------------------------------------------------------------- normalisation

def denormalize(x, mean, std):
    """Normalised coordinates → metres: ``x * std + mean`` (per vertex, per coordinate)."""
    return x * std + mean


def normalize(x, mean, std):
    return (x - mean) / std


# ---------------------------------------------------------------------------- L2 in mm

def l2_mm_per_mesh(pred_m, target_m) -> np.ndarray:
    """Mean over vertices of the Euclidean error ‖v̂ − v‖₂, in mm, one value per mesh.

    ``pred_m``, ``target_m``: (N, V, 3) in metres (numpy or torch).
    """
    return _distances_m(pred_m, target_m).mean(axis=1) * 1000.0    # mean, then mm: the published numbers' order


def l2_mm_per_vertex(pred_m, target_m) -> np.ndarray:
    """The Euclidean error ‖v̂ − v‖₂ of every vertex of every mesh, in mm: (N, V) float64."""
    return _distances_m(pred_m, target_m) * 1000.0


def _distances_m(pred_m, target_m) -> np.ndarray:
    """‖v̂ − v‖₂ per vertex, in metres: (N, V) float64; inputs (N, V, 3) numpy or torch."""
    if isinstance(pred_m, torch.Tensor):
        pred_m = pred_m.detach().to("cpu", torch.float64).numpy()
    if isinstance(target_m, torch.Tensor):
        target_m = target_m.detach().to("cpu", torch.float64).numpy()
    pred_m = np.asarray(pred_m, dtype=np.float64)
    target_m = np.asarray(target_m, dtype=np.float64)
    if pred_m.shape != target_m.shape or pred_m.ndim != 3 or pred_m.shape[-1] != 3:
        raise ValueError(f"l2_mm_per_mesh: shapes {pred_m.shape} vs {target_m.shape}, expected equal (N, V, 3)")
    return np.linalg.norm(pred_m - target_m, axis=-1)


def vertex_stats(per_vertex_mm, prefix: str = "l2_mm") -> dict:
    """``<prefix>_vertex_std`` (population) and ``<prefix>_vertex_median`` over all per-vertex errors
    of all test meshes: the "mean ± std | median" of COMA's computeErrors.py and spiralnet++'s
    eval_error (their mean is ``<prefix>_mean``), e.g. the COMA paper's 0.845 ± 0.994 mm, median 0.496.
    ``per_vertex_mm``: an array, or a list of arrays (input draws) pooled."""
    parts = per_vertex_mm if isinstance(per_vertex_mm, (list, tuple)) else [per_vertex_mm]
    a = np.concatenate([np.asarray(p, dtype=np.float64).ravel() for p in parts]) if parts else np.zeros(0)
    if not len(a):
        return {}
    return {f"{prefix}_vertex_std": float(a.std()), f"{prefix}_vertex_median": float(np.median(a))}


def l2_mm_by_part(pred_m, target_m, part: np.ndarray, names: Sequence[str] | None = None) -> dict[str, float]:
    """Mean per-vertex error (mm) over all meshes and the vertices of each part (key: part name,
    else ``component<id>``: a template without labels is split into its connected components, named
    as data_pipelines.parameterize names them), in part-id order. Where a whole-mesh error comes
    from, e.g. the limbs."""
    pred_m = np.asarray(pred_m, dtype=np.float64)
    target_m = np.asarray(target_m, dtype=np.float64)
    if pred_m.shape != target_m.shape or pred_m.ndim != 3:
        raise ValueError(f"l2_mm_by_part: shapes {pred_m.shape} vs {target_m.shape}, expected equal (N, V, 3)")
    part = np.asarray(part)
    per_vertex = np.linalg.norm(pred_m - target_m, axis=-1).mean(axis=0) * 1000.0   # (V,)
    out = {}
    for pid in np.unique(part):
        name = names[int(pid)] if names is not None and 0 <= int(pid) < len(names) else f"component{int(pid)}"
        out[str(name)] = float(per_vertex[part == pid].mean())
    return out


def summarize_l2(per_mesh: Iterable[float], prefix: str = "l2_mm") -> dict:
    """mean / median / std (population) / per-mesh list of per-mesh errors.

    The mean of per-mesh means equals the mean over meshes and vertices (every mesh has V vertices).
    """
    a = np.asarray(list(per_mesh), dtype=np.float64)
    return {
        f"{prefix}_mean": float(a.mean()),
        f"{prefix}_median": float(np.median(a)),
        f"{prefix}_std": float(a.std()),
        f"{prefix}_per_mesh": [float(v) for v in a],
    }


# ---------------------------------------------------------------------------- multi-seed

def t_quantile_975(dof: int) -> float:
    """Two-sided 95 % Student-t critical value."""
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_ci95(values: Iterable[float]) -> tuple[float, float | None]:
    """Mean and half-width of the 95 % t confidence interval (None for a single value: n/a, not 0)."""
    a = np.asarray(list(values), dtype=np.float64)
    m = float(a.mean())
    if len(a) < 2:
        return m, None
    return m, float(t_quantile_975(len(a) - 1) * a.std(ddof=1) / math.sqrt(len(a)))


def ci_key(key: str) -> str:
    """Name of the CI field for ``key``; timing keys keep their ``_s`` suffix (``train_s`` → ``train_ci95_s``)."""
    if key.endswith("_s"):
        return key[:-2] + "_ci95_s"
    return key + "_ci95"


# labels of one seed's evaluation: copied when equal, else kept as the per-seed list
PER_SEED_KEYS = ("seed", "sr_inputs", "test_split", "best_epoch", "epochs_trained", "steps_trained")


def _num_list(x) -> bool:
    return isinstance(x, list) and bool(x) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x)


def aggregate_seeds(per_seed: list[dict]) -> dict:
    """Combine per-seed metrics: numbers → mean + ``*_ci95`` (None for one seed), an integer all seeds
    share → itself; dicts of numbers →
    per key; per-mesh lists (also inside dicts) → element-wise mean; ``converged`` → all seeds
    converged; anything else (labels) must agree and is copied (a list of the values if not)."""
    out: dict = {}
    first = per_seed[0]
    for key, v0 in first.items():
        vals = [m.get(key) for m in per_seed]
        if key == "converged":
            out[key] = None if any(v is None for v in vals) else all(bool(v) for v in vals)
        elif key in PER_SEED_KEYS:
            out[key] = v0 if all(v == v0 for v in vals) else vals
        elif isinstance(v0, bool) or isinstance(v0, str) or v0 is None:
            out[key] = v0 if all(v == v0 for v in vals) else vals
        elif isinstance(v0, (int, float)):
            if key.endswith("_params") or key == "seed":
                out[key] = v0 if all(v == v0 for v in vals) else vals
                continue
            if isinstance(v0, int) and all(type(v) is int and v == v0 for v in vals):
                out[key] = v0          # a count every seed shares (n_test, budget_target): no mean, no CI
                continue
            out[key], out[ci_key(key)] = mean_ci95(vals)
        elif isinstance(v0, dict) and all(isinstance(x, (int, float)) for x in v0.values()):
            out[key] = {}
            out[ci_key(key)] = {}
            for k in v0:
                out[key][k], out[ci_key(key)][k] = mean_ci95([m[key][k] for m in per_seed])
        elif isinstance(v0, list) and v0 and all(isinstance(x, (int, float)) for x in v0):
            out[key] = [float(x) for x in np.mean(np.asarray(vals, dtype=np.float64), axis=0)]
        elif isinstance(v0, dict) and v0 and all(_num_list(x) for x in v0.values()):
            out[key] = {k: [float(x) for x in np.mean(np.asarray([m[key][k] for m in per_seed], dtype=np.float64), axis=0)]
                        for k in v0}
        else:
            out[key] = v0
    return out


# ---------------------------------------------------------------------------- dense points

def subdivision_barycentrics(F: np.ndarray, levels: int = 1, faces: np.ndarray | None = None):
    """Points of a ``levels``-times midpoint subdivision of the faces ``F[faces]``, deduplicated.

    Returns ``face_ids`` (Q,) int64 (rows of F), ``bary`` (Q,3) float64 (weights of F[face_ids]'s
    corners), ordered: original vertices first (ascending id), then new points. A point shared by
    several faces (vertex, edge point) appears once, attached to the first face holding it.
    """
    F = np.asarray(F, dtype=np.int64)
    faces = np.arange(len(F)) if faces is None else np.asarray(faces, dtype=np.int64)
    n = 2 ** int(levels)
    grid = np.array([(i, j, n - i - j) for i in range(n + 1) for j in range(n + 1 - i)], dtype=np.int64)  # (G,3)
    G = len(grid)
    fid = np.repeat(faces, G)                       # (P,)
    w = np.tile(grid, (len(faces), 1))              # (P,3) integer weights
    vid = F[fid]                                    # (P,3)
    # canonical key: (vertex id, weight) pairs sorted by vertex id, zero weights blanked
    vkey = np.where(w > 0, vid, -1)
    order = np.argsort(vkey, axis=1, kind="stable")
    vkey = np.take_along_axis(vkey, order, axis=1)
    wkey = np.take_along_axis(np.where(w > 0, w, 0), order, axis=1)
    key = np.concatenate([vkey, wkey], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    fid, w = fid[first], w[first]
    is_vertex = (w == n).any(axis=1)
    vert_of = np.where(is_vertex, F[fid, np.argmax(w, axis=1)], -1)
    rank = np.lexsort((np.arange(len(fid)), vert_of, ~is_vertex))  # vertices first by id, then the rest in order
    fid, w = fid[rank], w[rank]
    return fid.astype(np.int64), w.astype(np.float64) / n


def part_faces(F: np.ndarray, part: np.ndarray) -> np.ndarray:
    """Rows of F whose three vertices lie in the same part (faces across part borders have no
    sphere coordinates and are left out of dense evaluation)."""
    pf = np.asarray(part)[np.asarray(F)]
    return np.flatnonzero((pf[:, 0] == pf[:, 1]) & (pf[:, 1] == pf[:, 2]))


def barycentric_upsample(values, F, face_ids, bary):
    """Per-vertex ``values`` (..., V, C) → (..., Q, C) at the points (face id, barycentric)."""
    F = np.asarray(F)
    corners = F[np.asarray(face_ids)]  # (Q,3)
    if isinstance(values, torch.Tensor):
        c = torch.as_tensor(corners, device=values.device)
        b = torch.as_tensor(bary, dtype=values.dtype, device=values.device)
        return sum(values[..., c[:, k], :] * b[:, k, None] for k in range(3))
    values = np.asarray(values)
    return sum(values[..., corners[:, k], :] * bary[:, k, None] for k in range(3))


def sphere_points(sphere: np.ndarray, F: np.ndarray, face_ids, bary) -> np.ndarray:
    """Normalised barycentric interpolation of the corner sphere points (unit vectors, float64)."""
    s = barycentric_upsample(np.asarray(sphere, dtype=np.float64), F, face_ids, np.asarray(bary, dtype=np.float64))
    return s / np.linalg.norm(s, axis=-1, keepdims=True)


def theta_phi(sphere: np.ndarray) -> np.ndarray:
    """Paper Eq. 2 (delegates to data_pipelines.spherical when it is available)."""
    try:
        from data_pipelines.spherical import theta_phi as tp

        return tp(sphere)
    except ImportError:
        x, y, z = sphere[:, 0], sphere[:, 1], sphere[:, 2]
        return np.stack([np.arctan2(np.hypot(x, y), z) / np.pi, np.arctan2(y, x) / (2 * np.pi) + 0.5], axis=1)


def dense_query(template_V, F, part, sphere, levels: int = 1) -> dict:
    """The dense query points of SPEC §6 as numpy arrays (see docs/contracts.md, "dense query")."""
    part = np.asarray(part)
    face_ids, bary = subdivision_barycentrics(F, levels, part_faces(F, part))
    corners = np.asarray(F)[face_ids]
    s = sphere_points(sphere, F, face_ids, bary)
    return {
        "face_ids": face_ids,
        "bary": bary,
        "vertex_ids": corners,
        "part": part[corners[:, 0]],
        "sphere": s,
        "theta_phi": theta_phi(s),
        "template_xyz": barycentric_upsample(np.asarray(template_V, dtype=np.float64), F, face_ids, bary),
    }
