"""Area-balanced sphere map: a conformal map, then a flip-free area correction (``map_method=balanced``).

A conformal map of a long limb squeezes it by about exp(−2π L/c) (notes §3.2): synth_body's arms get
sphere edges of 4e-6, far below what the paper's Fourier codes resolve. This module trades angle
for area, starting from the conformal map, until an explicit goal holds (default: log-area std
≤ 1.0 and every template edge ≥ 1e-3 on the unit sphere).

Energy (per face f, chordal sphere triangle with vertices s_i, s_j, s_k):

    E = Σ_f [ a_f + t_f²/a_f ]  +  α Σ_f [ D_f − a_f ],   a_f = ½ det(s_i, s_j, s_k),

with t_f = the face's share of the mesh area times the total a (so a_f = t_f minimises the first
term), D_f = ½ Σ_corners cot θ_c^mesh · |opposite sphere edge|² the Dirichlet energy of the linear map
mesh → chordal triangle, and D − a ≥ 0 its conformal energy (zero for a conformal map). The first
term is the symmetric area-ratio energy t(r + 1/r) of r = a/t: it is infinite at a = 0, a barrier
against fold-overs. This is the angle/area trade-off of Nadeem, Su, Zeng, Kaufman & Gu, "Spherical
parameterization balancing angle and area distortions" (IEEE TVCG 2017), with a barrier area term.

Minimisation: vertex-block Gauss–Seidel over a greedy colouring of the vertex graph (no two
neighbours move together, so every face has at most one moving vertex per phase). For one vertex,
a_f is *affine* in its tangent displacement u (a_f(u) = a_f + ½ u·(s_j × s_k)) and D_f is quadratic,
so its local energy is convex: one Newton step in the tangent plane, halved until the local energy
decreases, then p ↦ p/|p|. Positive scaling of one vertex keeps det(s_i, s_j, s_k)'s sign, and the
barrier keeps every a_f > 0: the map stays flip-free by construction, whatever the step.

The sweeps stop as soon as the goal holds (a conformal map that already meets it is returned
unchanged: "conformal first"), or after ``max_sweeps``; ``info["goal_reached"]`` says which.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from data_pipelines.spherical import _face_areas, face_dets, row_dets   # spherical imports this module only inside functions

__all__ = ["balanced_map", "area_figures", "vertex_colouring"]


def _corner_cot(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,3) cotangent of the mesh angle at corner k of each face."""
    out = np.empty((len(F), 3))
    for k in range(3):
        p = V[F[:, k]]
        u = V[F[:, (k + 1) % 3]] - p
        v = V[F[:, (k + 2) % 3]] - p
        out[:, k] = np.einsum("ij,ij->i", u, v) / np.linalg.norm(np.cross(u, v), axis=1)
    return out


def area_figures(V: np.ndarray, F: np.ndarray, S: np.ndarray) -> tuple[float, float]:
    """(std of log(normalised chordal sphere area / normalised mesh area), min sphere edge) over F."""
    As, Am = _face_areas(S, F), _face_areas(V, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.log((As / As.sum()) / (Am / Am.sum()))
    r = r[np.isfinite(r)]
    edge = np.linalg.norm(S[F] - S[np.roll(F, -1, axis=1)], axis=2).min() if len(F) else np.inf
    return (float(r.std()) if len(r) else float("inf")), float(edge)


def vertex_colouring(F: np.ndarray, n: int) -> np.ndarray:
    """Greedy colouring of the edge graph (highest degree first, ties by index): (n,) colour ids."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    A = (A + A.T).tocsr()
    col = np.full(n, -1, dtype=np.int64)
    for v in np.argsort(-np.diff(A.indptr), kind="stable"):
        used = set(col[A.indices[A.indptr[v]:A.indptr[v + 1]]].tolist())
        c = 0
        while c in used:
            c += 1
        col[v] = c
    return col


def balanced_map(V, F, S0, *, mass_faces=None, alpha: float = 0.5, goal_log_area_std: float = 1.0,
                 goal_min_edge: float = 1e-3, max_sweeps: int = 2000, check_every: int = 5):
    """Area-correct the flip-free sphere map ``S0`` of the closed mesh (V, F); see the module docstring.

    ``mass_faces``: faces the goal is measured on (an int k = the first k faces, i.e. the template
    faces before hole-fill faces; default all). ``alpha``: weight of the conformal energy (smaller =
    more area correction at convergence). Returns (S, info): S (n,3) unit vectors with det > 0 on
    every face; info = sweeps, goal_reached, log_area_std, min_sphere_edge (over ``mass_faces``),
    their values for S0, and seconds.
    """
    t0 = time.perf_counter()
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    X = np.array(S0, dtype=np.float64)
    n, nf = len(V), len(F)
    Fg = F[: int(mass_faces)] if np.isscalar(mass_faces) else (F if mass_faces is None else F[mass_faces])

    # one definition of a flip (spherical.row_dets) for the start map, the barrier and the final check
    det0 = face_dets(X, F) if np.isfinite(X).all() else None
    if det0 is None or not (det0 > 0).all():
        raise ValueError("balanced_map: the start map must be finite and flip-free (det > 0 on every face)")
    std0, edge0 = area_figures(V, Fg, X)
    info = {"alpha": float(alpha), "goal_log_area_std": float(goal_log_area_std),
            "goal_min_edge": float(goal_min_edge), "max_sweeps": int(max_sweeps),
            "start_log_area_std": std0, "start_min_sphere_edge": edge0}

    def goal(std, edge):
        return std <= goal_log_area_std and edge >= goal_min_edge

    Am = _face_areas(V, F)
    t = Am / Am.sum() * (0.5 * det0.sum())            # target areas, total fixed at the start map's
    cot = _corner_cot(V, F)
    col = vertex_colouring(F, n)
    fi = np.repeat(np.arange(nf), 3)                  # one entry per (face, corner)
    ci = np.tile(np.arange(3), nf)
    vi = F.ravel()
    phases = []
    for c in range(int(col.max()) + 1):
        g = np.flatnonzero(col[vi] == c)
        f, k = fi[g], ci[g]
        verts, pos = np.unique(vi[g], return_inverse=True)
        phases.append((verts, pos, vi[g], F[f, (k + 1) % 3], F[f, (k + 2) % 3], t[f],
                       cot[f, (k + 1) % 3], cot[f, (k + 2) % 3]))

    sweeps, std, edge = 0, std0, edge0
    while not goal(std, edge) and sweeps < max_sweeps:
        for verts, pos, v, j, l, tf, cj, cl in phases:
            xi, xj, xl = X[v], X[j], X[l]
            gf = 0.5 * np.cross(xj, xl)               # ∂a_f/∂p (a_f is affine in p)
            a0 = 0.5 * row_dets(xi, xj, xl)          # = xi·gf, evaluated without its round-off
            gf -= np.einsum("ij,ij->i", gf, xi)[:, None] * xi
            # local energy a + t²/a + α(D − a), D = ½ cot_j |p − x_l|² + ½ cot_l |p − x_j|² (+ const)
            dE = 1.0 - tf ** 2 / a0 ** 2 - alpha
            gD = cj[:, None] * (xi - xl) + cl[:, None] * (xi - xj)
            gD -= np.einsum("ij,ij->i", gD, xi)[:, None] * xi
            m = len(verts)
            G = np.zeros((m, 3))
            np.add.at(G, pos, dE[:, None] * gf + alpha * gD)
            H = np.zeros((m, 3, 3))
            np.add.at(H, pos, (2.0 * tf ** 2 / a0 ** 3)[:, None, None] * gf[:, :, None] * gf[:, None, :])
            hd = np.bincount(pos, alpha * (cj + cl), m)
            Xv = X[verts]
            nn = Xv[:, :, None] * Xv[:, None, :]
            H += np.maximum(hd, 0.0)[:, None, None] * (np.eye(3) - nn) + nn   # nn: the normal is not a DOF
            H += (1e-9 * np.trace(H, axis1=1, axis2=2))[:, None, None] * np.eye(3)
            ok = np.isfinite(H).all((1, 2)) & np.isfinite(G).all(1)
            u = np.zeros((m, 3))
            if ok.any():
                u[ok] = -np.linalg.solve(H[ok], G[ok][:, :, None])[:, :, 0]
            u -= np.einsum("ij,ij->i", u, Xv)[:, None] * Xv

            def local(s):
                du = (s[:, None] * u)[pos]
                p = xi + du
                a = 0.5 * row_dets(p, xj, xl)
                D = 0.5 * cj * ((p - xl) ** 2).sum(1) + 0.5 * cl * ((p - xj) ** 2).sum(1)
                safe = np.where(a > 0, a, 1.0)
                e = np.where(a > 0, a + tf ** 2 / safe + alpha * (D - a), np.inf)
                return np.bincount(pos, e, m)

            e0 = local(np.zeros(m))
            s = np.ones(m)
            for _ in range(40):
                worse = ~(local(s) <= e0)
                if not worse.any():
                    break
                s[worse] *= 0.5
            s[~(local(s) <= e0)] = 0.0
            X[verts] = Xv + s[:, None] * u
            X[verts] /= np.linalg.norm(X[verts], axis=1, keepdims=True)
        sweeps += 1
        if sweeps % check_every == 0 or sweeps == max_sweeps:
            std, edge = area_figures(V, Fg, X)
    if not (face_dets(X, F) > 0).all():             # cannot happen (barrier); never return a fold
        raise RuntimeError("balanced_map: a face flipped (numerical breakdown)")
    info.update(sweeps=sweeps, goal_reached=bool(goal(std, edge)), log_area_std=std, min_sphere_edge=edge,
                seconds=time.perf_counter() - t0)
    return X, info
