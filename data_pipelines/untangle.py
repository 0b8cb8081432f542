"""Remove the few flipped faces a spherical map of a badly triangulated mesh is left with.

On meshes with many obtuse corners (negative cotangent weights), every linear conformal map may
leave a handful of faces with det(s_i, s_j, s_k) ≤ 0, typically one sliver with a ~130° corner.
``untangle`` re-embeds a small disk around each cluster of such faces and leaves the rest of the
map exactly as it was:

1. the disk: the vertices of the cluster's faces grown by ``k`` rings; its vertices are free, the
   other vertices of the faces touching them are held fixed;
2. a chart: the sphere rotated so the cluster's centre is the south pole, then the stereographic
   projection from the north pole (conformal; the disk lands near the origin);
3. the free vertices are placed by the convex-combination solve x_i = Σ_j w_ij x_j / Σ_j w_ij
   with the mean-value weights of the 3-D mesh, w_ij = (tan(α_ij/2) + tan(β_ij/2)) / |x_i − x_j|
   (Floater, "Mean value coordinates", CAGD 2003): positive for any triangle fan, unlike the
   cotangent weights, which obtuse corners make negative (that is what folded the map). Measured on
   a head with 6,500 obtuse corners: clamping the negative cotangent weights instead costs 2–10× the
   mean-value weights' angle error and fails on more disks;
4. the result is kept if every face touching a free vertex has det > 0 on the sphere; otherwise
   the disk grows (``rings``).

Convex-combination maps with a convex fixed boundary are embeddings (Tutte 1963; Floater, "One-to-
one piecewise linear mappings over triangulations", Math. Comp. 2003); a k-ring's boundary on a
near-conformal map is close to a circle, so a small disk almost always suffices — and the check in
step 4, not the theorem, is what the result is held to.

Inputs → outputs, no hidden state: ``untangle(V, F, S)`` returns a new (n,3) array, or None when no
disk up to the largest ring count (or ``max_fraction`` of the vertices) removes the flips.
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from data_pipelines.spherical import _inv_stereo_north, _solve_block, _stiffness, face_dets, mean_value_weights
from data_pipelines.synthetic import rotation_matrix

__all__ = ["untangle"]

RINGS = (0, 1, 2, 3, 4, 6, 8, 12)


def _rotation_to_south(c: np.ndarray) -> np.ndarray:
    """Rotation matrix R with R c = (0, 0, −1) (c a unit vector)."""
    t = np.array([0.0, 0.0, -1.0])
    v = np.cross(c, t)
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.eye(3) if c @ t > 0 else np.diag([1.0, -1.0, -1.0])
    return rotation_matrix(v / s * np.arctan2(s, c @ t))


def _grow(seed: np.ndarray, k: int, A: sp.csr_matrix) -> np.ndarray:
    """Mask of the vertices within ``k`` rings of ``seed`` (A: vertex adjacency)."""
    mask = np.zeros(A.shape[0], bool)
    mask[seed] = True
    for _ in range(k):
        mask |= (A @ mask.astype(np.float64)) > 0
    return mask


def _clusters(F: np.ndarray, bad: np.ndarray, n: int) -> list[np.ndarray]:
    """Flipped faces grouped by shared vertices (sorted face ids per group, groups by first face)."""
    Fb = F[bad]
    m = len(bad)
    rows = np.repeat(np.arange(m), 3)
    inc = sp.csr_matrix((np.ones(3 * m), (rows, Fb.ravel())), shape=(m, n))
    ncomp, lab = sp.csgraph.connected_components(inc @ inc.T, directed=False)
    return [bad[lab == c] for c in range(ncomp)]


def _re_embed(S, free, K):
    """Place the free vertices by the convex-combination solve in the cluster's chart; new S.
    ``K``: the mean-value weights' ``_stiffness``."""
    c = S[free].sum(0)
    c = c / np.linalg.norm(c)
    R = _rotation_to_south(c)
    X = S @ R.T
    z = (X[:, 0] + 1j * X[:, 1]) / np.maximum(1.0 - X[:, 2], 1e-300)
    fixed = np.flatnonzero(~free)
    try:
        xy = _solve_block(K, fixed, np.stack([z[fixed].real, z[fixed].imag], 1), spd=False)
    except RuntimeError:                           # a singular block (degenerate weights): rejected
        return np.full_like(S, np.nan)
    idx_free = np.flatnonzero(free)
    z = xy[idx_free, 0] + 1j * xy[idx_free, 1]
    out = S.copy()
    out[idx_free] = _inv_stereo_north(z) @ R
    out[idx_free] /= np.linalg.norm(out[idx_free], axis=1, keepdims=True)
    return out


def untangle(V: np.ndarray, F: np.ndarray, S: np.ndarray, *, rings=RINGS, max_fraction: float = 0.25,
             max_rounds: int = 20, W: sp.spmatrix | None = None) -> np.ndarray | None:
    """A copy of the sphere map ``S`` of the closed mesh (V, F) with every face det > 0, or None.

    Only vertices within a few rings of a flipped face move (see the module docstring); the map is
    returned unchanged (a copy) when it has no flipped face. ``W``: the mesh's
    ``mean_value_weights`` when the caller has them (computed here otherwise).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    S = np.array(S, dtype=np.float64)
    n = len(V)
    if not np.isfinite(S).all():
        return None
    A = igl.adjacency_matrix(F).tocsr()
    inc = sp.csr_matrix((np.ones(3 * len(F)), (np.arange(len(F)).repeat(3), F.ravel())), shape=(len(F), n))
    K = None                                       # the stiffness, built at the first flipped face
    for _ in range(max_rounds):
        bad = np.flatnonzero(~(face_dets(S, F) > 0))
        if not len(bad):
            return S
        if K is None:
            W = mean_value_weights(V, F) if W is None else W
            K = _stiffness(W)
        fixed_cluster = False
        for cluster in _clusters(F, bad, n):
            seed = np.unique(F[cluster])
            for k in rings:
                free = _grow(seed, k, A)
                if free.sum() > max_fraction * n:
                    break
                rows = np.flatnonzero((inc @ free.astype(np.float64)) > 0)   # faces touching a free vertex
                with np.errstate(all="ignore"):
                    T = _re_embed(S, free, K)
                if np.isfinite(T).all() and (face_dets(T, F[rows]) > 0).all():
                    S = T
                    fixed_cluster = True
                    break
        if not fixed_cluster:
            return None
    return S if (face_dets(S, F) > 0).all() else None
