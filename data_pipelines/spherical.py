"""Spherical conformal map of a closed genus-0 mesh, Möbius centring and map quality (SPEC §3.3).

Pipeline (all float64):

1. Choi, Lam & Lui, "FLASH: Fast landmark aligned spherical harmonic parameterization for genus-0
   closed brain surfaces" (SIAM J. Imaging Sci. 2015), linear method: a "big triangle" is mapped to a
   similar planar triangle, the cotangent Laplace equation is solved for the other vertices (SPD
   after eliminating the 3 fixed vertices; SuperLU), inverse stereographic projection, a dilation
   z ↦ λz balancing the big triangle against the southernmost face, then the south-pole step: fix
   the ~10 % vertices nearest the south pole and solve the linear Beltrami system (Lui et al.) with
   the Beltrami coefficient of (south-pole chart → surface), which makes the northern region conformal.
2. Möbius centring (Baden, Crane & Kazhdan, "Möbius registration", SGP 2018): Gauss–Newton on the
   mass-weighted centre of face directions until |C| < 1e-10; masses = original 3-D face areas
   (only the given ``mass_faces``, i.e. without hole-fill faces).
3. Validation (finite, unit rows, no face with det(s_i, s_j, s_k) ≤ 0 in face order). Every
   big-triangle candidate (Choi's most regular face, then large and regular faces) is mapped, on
   every part size; conformalized mean curvature flow (Kazhdan, Solomon & Ben-Chen, SGP 2012:
   frozen cotangent stiffness, lumped mass updated each step, 100 steps of δ = 0.1, radial
   projection) + centring is a further candidate on parts of ≤ ``compare_below`` vertices (on
   coarse, nearly round meshes Choi's map is markedly worse, notes §2.2) and the fallback when no
   Choi map is valid. Of the flip-free, centred candidates the one with the lowest mean angle error
   on the template faces is kept (which big triangle is best depends on the mesh: stopping at the
   first valid one left mirror-image limbs 0.8° apart). Cost: one Choi map per candidate (6 by
   default), i.e. about 5–6× the single map on large meshes. When every candidate folds somewhere
   (a badly triangulated mesh: obtuse corners make cotangent weights negative), Choi maps with the
   intrinsic Delaunay Laplacian (``intrinsic_delaunay_laplacian``: no negative weight) join the
   candidates, every folded candidate is untangled (``data_pipelines.untangle``: a few-ring disk
   around each flipped face re-embedded with positive mean-value weights) and centred again, and
   the best flip-free one is kept ("…+untangle+centre").
   If none is flip-free even then (a coarse, badly triangulated limb), the last resort is the
   mean-value Tutte embedding (``tutte_map``: planar-bijective by construction; "tutte…"), far from
   conformal; ``parameterize`` warns naming the part.
4. ``method="balanced"``: the map of 1–3, then ``data_pipelines.balanced.balanced_map`` (a
   flip-free area correction until log-area std and the shortest sphere edge meet a goal).

Orientation convention: every face has det(s_i, s_j, s_k) > 0 in the input's face order, whatever
the input's global orientation (an inward-oriented input gives the mirror image).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import igl
import numpy as np
import robust_laplacian
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from data_pipelines.errors import UserError

__all__ = ["SphereMap", "spherical_map", "theta_phi", "map_quality", "mobius_centre", "choi_map",
           "cmcf_map", "tutte_map", "mean_value_weights", "intrinsic_delaunay_laplacian", "face_dets", "row_dets",
           "big_triangle_candidates"]


@dataclass
class SphereMap:
    """Result of ``spherical_map``: unit vectors per vertex and how they were obtained."""

    sphere: np.ndarray                 # (n,3) float64 unit vectors
    method: str                        # e.g. "choi+centre", "cmcf+centre"
    seconds: float                     # wall time of spherical_map
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# small geometry helpers

def row_dets(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """det(a, b, c) per row, evaluated as ((b−a)×(c−a))·(a+b+c)/3: on a crowded sphere map (edges
    ~1e-11, dets ~1e-21) the plain triple product a·(b×c) errs by ~1e-16 and misjudges the sign."""
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), (a + b + c) / 3.0)


def face_dets(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """det(s_i, s_j, s_k) per face (``row_dets``: the round-off-safe form)."""
    return row_dets(S[F[:, 0]], S[F[:, 1]], S[F[:, 2]])


def _face_areas(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    a, b, c = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _corner_angles(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,3) interior angles (radians) at F[:,k], via atan2(|u×v|, u·v) (accurate for slivers)."""
    out = np.empty((len(F), 3))
    for k in range(3):
        p = X[F[:, k]]
        u = X[F[:, (k + 1) % 3]] - p
        v = X[F[:, (k + 2) % 3]] - p
        out[:, k] = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))
    return out


def _normalize(X: np.ndarray) -> np.ndarray:
    return X / np.linalg.norm(X, axis=-1, keepdims=True)


def _inv_stereo_north(z: np.ndarray) -> np.ndarray:
    """Inverse stereographic projection from the north pole: z=0 → south pole, ∞ → north pole."""
    r2 = (z * np.conj(z)).real
    return np.stack([2 * z.real, 2 * z.imag, r2 - 1.0], 1) / (1.0 + r2)[:, None]


def _inv_stereo_south(w: np.ndarray) -> np.ndarray:
    """Inverse of the projection from the south pole w = (x + iy)/(1 + z): w=0 → north pole."""
    r2 = (w * np.conj(w)).real
    return np.stack([2 * w.real, 2 * w.imag, 1.0 - r2], 1) / (1.0 + r2)[:, None]


def _solve_block(K: sp.spmatrix, fixed: np.ndarray, values: np.ndarray, spd: bool = True) -> np.ndarray:
    """Solve K x = 0 on the free rows with x[fixed] = values (K: a stiffness, rows of a Laplacian).

    ``values`` (k, c) real; returns x (n, c). The free block is factored once with SuperLU: ``spd``
    (a symmetric positive-definite block, e.g. cotangent weights) without pivoting, else (e.g. the
    non-symmetric mean-value weights) with SuperLU's default pivoting.
    """
    n = K.shape[0]
    free = np.ones(n, dtype=bool)
    free[fixed] = False
    K = K.tocsr()
    Kff = K[free][:, free].tocsc()
    rhs = -(K[free][:, fixed] @ values)
    if spd:
        # no pivoting needed; minimum degree on A+Aᵀ gives ~40 % less fill than COLAMD here
        lu = spla.splu(Kff, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    else:
        lu = spla.splu(Kff)
    x = np.empty((n, values.shape[1]))
    x[fixed] = values
    x[free] = lu.solve(np.ascontiguousarray(rhs))
    return x


# ----------------------------------------------------------------------------------------------
# Choi–Lam–Lui linear spherical conformal map

def _first_min(x: np.ndarray, rtol: float = 1e-9) -> int:
    """Index of the first entry within ``rtol`` (relative to the value range) of the minimum.

    A plain argmin picks among tied entries (the many congruent faces of a cylinder or an
    icosphere) by round-off, so a rigid motion of the input would change the result.
    """
    finite = x[np.isfinite(x)]
    tol = rtol * max(float(np.abs(finite).max()) if len(finite) else 0.0, 1e-300)
    return int(np.flatnonzero(x <= x.min() + tol)[0])


def _stable_order(x: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Ascending order of ``x`` with values equal up to ``rtol`` (of the range) kept in index order."""
    scale = max(float(np.abs(x).max()), 1e-300)
    return np.argsort(np.round(x / (rtol * scale)), kind="stable")


def big_triangle_candidates(V: np.ndarray, F: np.ndarray, k: int = 4) -> list[int]:
    """Big-triangle face ids to try, best first.

    First the most regular face (irregularity r = Σ|l_i/s − 1/3|, first minimum, as in Choi's code);
    then, because that face can be tiny on coarse meshes (notes §1.1), the most regular faces among the
    10 % largest, and the largest face.
    """
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    L = np.stack([np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)], 1)
    s = L.sum(1, keepdims=True)
    r = np.abs(L / s - 1.0 / 3.0).sum(1)
    area = _face_areas(V, F)
    out = [_first_min(r)]
    nbig = max(1, int(np.ceil(0.1 * len(F))))
    big = _stable_order(-area)[:nbig]
    for f in big[_stable_order(r[big])][:k]:
        if int(f) not in out:
            out.append(int(f))
    if int(big[0]) not in out:
        out.append(int(big[0]))
    return out


def beltrami_coefficient(P: np.ndarray, X: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-face Beltrami coefficient of the piecewise-linear map plane P (complex) → surface X (3-D).

    μ = (E − G + 2iF)/(E + G + 2√(EG − F²)) from the first fundamental form of X over (u, v).
    """
    q = np.stack([P.real, P.imag], -1)[F]              # (m,3,2)
    x = X[F]                                           # (m,3,3)
    D = ((q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1])
         - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0]))
    Xu = np.zeros((len(F), 3))
    Xv = np.zeros((len(F), 3))
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        e = q[:, k] - q[:, j]                          # edge opposite i; ∇φ_i = perp(e)/D, perp(x,y)=(−y,x)
        Xu += x[:, i] * (-e[:, 1] / D)[:, None]
        Xv += x[:, i] * (e[:, 0] / D)[:, None]
    E = (Xu * Xu).sum(1)
    G = (Xv * Xv).sum(1)
    Fm = (Xu * Xv).sum(1)
    return (E - G + 2j * Fm) / (E + G + 2.0 * np.sqrt(np.maximum(E * G - Fm * Fm, 0.0)))


def _lbs_stiffness(P: np.ndarray, F: np.ndarray, mu: np.ndarray) -> sp.csr_matrix:
    """P1 stiffness of div(A∇u) with A from μ (Lui et al.'s linear Beltrami solver); μ ≡ 0 → cot Laplacian."""
    q = np.stack([P.real, P.imag], -1)[F]
    D = ((q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1])
         - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0]))
    area = 0.5 * np.abs(D)
    rho, tau = mu.real, mu.imag
    s = 1.0 / (1.0 - np.abs(mu) ** 2)
    a11 = s * ((1 - rho) ** 2 + tau ** 2)
    a12 = s * (-2 * tau)
    a22 = s * ((1 + rho) ** 2 + tau ** 2)
    r = np.empty((len(F), 3, 2))
    for i in range(3):
        e = q[:, (i + 2) % 3] - q[:, (i + 1) % 3]
        r[:, i, 0] = -e[:, 1]
        r[:, i, 1] = e[:, 0]
    rows, cols, vals = [], [], []
    for i in range(3):
        for j in range(3):
            v = (r[:, i, 0] * (a11 * r[:, j, 0] + a12 * r[:, j, 1])
                 + r[:, i, 1] * (a12 * r[:, j, 0] + a22 * r[:, j, 1])) / (4 * area)
            rows.append(F[:, i]); cols.append(F[:, j]); vals.append(v)
    n = int(F.max()) + 1
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()


def _big_triangle_values(V: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(3,2) plane positions of the big triangle ``tri``: (0,0), (1,0) and its similar third corner."""
    a = V[tri[1]] - V[tri[0]]
    b = V[tri[2]] - V[tri[0]]
    aa = a @ a
    return np.array([[0.0, 0.0], [1.0, 0.0], [(a @ b) / aa, np.linalg.norm(np.cross(a, b)) / aa]])


def _balance_big_triangle(z: np.ndarray, F: np.ndarray, big_face: int) -> np.ndarray:
    """Centre the planar map z and dilate it (z ↦ λz) so the big triangle, seen from the north pole,
    and the southernmost face, seen from the south pole, get the same mean side (Choi et al. 2015)."""
    z = z - z.mean()
    sumabs = np.abs(z)[F].sum(1)
    sumabs[big_face] = np.inf
    f_in = _first_min(sumabs)
    zb = z[F[big_face]]
    n_side = np.mean(np.abs(zb - np.roll(zb, 1)))
    w_in = 1.0 / np.conj(z[F[f_in]])                  # projection of S from the south pole = 1/conj(z)
    s_side = np.mean(np.abs(w_in - np.roll(w_in, 1)))
    return z * np.sqrt(s_side / n_side)


def mean_value_weights(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """(n,n) mean-value weights, row i: w_ij = (tan(α/2) + tan(β/2)) / |v_i − v_j| (not symmetric;
    Floater, "Mean value coordinates", CAGD 2003). α, β: the 3-D angles at v_i of the two faces on
    edge ij. Positive for every non-degenerate face, unlike the cotangent weights."""
    A = _corner_angles(V, F)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, l = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        t = np.tan(0.5 * A[:, k])
        for o in (j, l):
            rows.append(i)
            cols.append(o)
            vals.append(t / np.maximum(np.linalg.norm(V[o] - V[i], axis=1), 1e-300))
    n = len(V)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def _stiffness(W: sp.spmatrix) -> sp.csr_matrix:
    """diag(Σ_j w_ij) − W: the rows of K x = 0 say x_i = Σ_j w_ij x_j / Σ_j w_ij (a convex combination)."""
    return (sp.diags(np.asarray(W.sum(1)).ravel()) - W).tocsr()


def tutte_map(V: np.ndarray, F: np.ndarray, big_face: int, W: sp.spmatrix | None = None) -> np.ndarray:
    """Mean-value Tutte embedding into the big triangle, inverse stereographic projection (notes §1.6).

    Every other vertex is the ``W``-weighted mean of its neighbours (default ``mean_value_weights``):
    positive weights and a convex boundary make the planar map an embedding (Tutte 1963; Floater,
    Math. Comp. 2003), and inverse stereographic projection keeps every face's orientation except
    faces whose image circle grows to great-circle size (the dilation of ``_balance_big_triangle``
    keeps the big triangle's cap small; where it is not enough, powers of 2 around it are tried).
    Far from conformal: the last resort when no conformal candidate is flip-free. Returns (n,3) unit
    vectors (validate).
    """
    W = mean_value_weights(V, F) if W is None else W
    xy = _solve_block(_stiffness(W), F[big_face], _big_triangle_values(V, F[big_face]), spd=False)
    z = _balance_big_triangle(xy[:, 0] + 1j * xy[:, 1], F, big_face)
    # the dilation decides which faces' image circles grow too big: the balanced one, else the
    # nearest power of 2 around it with the fewest flipped faces
    best = None
    for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6):
        S = _orient(_inv_stereo_north(z * 2.0 ** k), F)
        flips = _flip_count(S, F)
        if best is None or flips < best[0]:
            best = (flips, S)
        if flips == 0:
            break
    return best[1]


def intrinsic_delaunay_laplacian(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """(n,n) cotangent Laplacian of the intrinsic Delaunay triangulation of (V, F), negative
    semi-definite like ``igl.cotmatrix`` (Sharp & Crane, "A Laplacian for nonmanifold triangle
    meshes", SGP 2020; the ``robust-laplacian`` package). Its off-diagonal weights are ≥ 0 — obtuse
    corners make none negative — but its edges are the intrinsic triangulation's, not all mesh edges."""
    L, _ = robust_laplacian.mesh_laplacian(np.ascontiguousarray(V, dtype=np.float64),
                                           np.ascontiguousarray(F, dtype=np.int64))
    return (-L).tocsr()


def choi_map(V: np.ndarray, F: np.ndarray, big_face: int, L: sp.spmatrix | None = None,
             south_fraction: float = 0.1) -> np.ndarray:
    """Choi–Lam–Lui linear spherical conformal map with ``big_face`` as the big triangle.

    ``L``: optional precomputed Laplacian (default igl.cotmatrix; negative semi-definite, e.g.
    ``intrinsic_delaunay_laplacian``).
    Returns (n,3) unit vectors (may contain NaN or flips: validate).
    """
    n = len(V)
    if L is None:
        L = igl.cotmatrix(V, F)
    p = F[big_face]
    vals = _big_triangle_values(V, p)
    # north step: harmonic map into the triangle (−L is the positive stiffness)
    xy = _solve_block(-L, p, vals)
    z = _balance_big_triangle(xy[:, 0] + 1j * xy[:, 1], F, big_face)
    S = _inv_stereo_north(z)
    # south-pole step: quasi-conformal correction of the northern region. On coarse, long thin
    # parts (a limb of a few hundred vertices) the Beltrami system (its stiffness is not a Tutte
    # matrix) can fold faces that the north step had right: keep a correction only when it has no
    # more flipped faces than the north-step map (whose planar step has positive-weight rows
    # almost everywhere), else the north-step map itself.
    order = _stable_order(S[:, 2])
    best, best_flips = S, _flip_count(S, F)
    for frac in (south_fraction, min(0.5, 5 * south_fraction)):
        nfix = max(int(round(n * frac)), 3)
        fixed = order[:nfix]
        with np.errstate(divide="ignore", invalid="ignore"):
            P = 1.0 / np.conj(z)
            mu = beltrami_coefficient(P, V, F)
            K = _lbs_stiffness(P, F, mu)
            try:
                g = _solve_block(K, fixed, np.stack([P[fixed].real, P[fixed].imag], 1))
            except RuntimeError:     # "Factor is exactly singular": where the north step folds, |μ| ≥ 1
                continue             # makes K indefinite — the next fraction, else the north-step map
        g = g[:, 0] + 1j * g[:, 1]
        if np.isfinite(g).all():
            T = _inv_stereo_south(g)
            flips = _flip_count(T, F)
            if flips == 0 or flips <= best_flips:
                return T
    return best


def _flip_count(S: np.ndarray, F: np.ndarray) -> int:
    """Faces with det ≤ 0 (or non-finite) under the majority orientation (as ``_orient`` picks it)."""
    if not np.isfinite(S).all():
        return len(F)
    d = face_dets(S, F)
    return int(min((d <= 0).sum(), (d >= 0).sum()))


# ----------------------------------------------------------------------------------------------
# conformalized mean curvature flow

def cmcf_map(V: np.ndarray, F: np.ndarray, steps: int = 100, delta: float = 0.1, tol: float = 1e-4) -> np.ndarray:
    """Conformalized MCF (Kazhdan et al. 2012) then radial projection; returns (n,3) unit vectors.

    Stiffness frozen at the (centred, unit-area) input; lumped (barycentric) mass updated each step;
    each step solves (M_t + δ L₀) x = M_t x_t, then re-centres and re-scales to unit area. Stops
    early once no vertex moves more than ``tol`` (unit-area scale) in a step (0 = always ``steps``).
    """
    X = V - V.mean(0)
    X = X / np.sqrt(_face_areas(X, F).sum())
    L0 = -igl.cotmatrix(X, F)
    n = len(X)
    for _ in range(steps):
        A = _face_areas(X, F)
        m = np.bincount(F.ravel(), weights=np.repeat(A / 3.0, 3), minlength=n)
        lhs = (sp.diags(m) + delta * L0).tocsc()
        Y = spla.splu(lhs, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True}).solve(m[:, None] * X)
        A = _face_areas(Y, F)
        ctr = (A[:, None] * Y[F].mean(1)).sum(0) / A.sum()
        Y = (Y - ctr) / np.sqrt(A.sum())
        X, change = Y, np.abs(Y - X).max()
        if not np.isfinite(X).all() or change < tol:
            break
    return _normalize(X)


# ----------------------------------------------------------------------------------------------
# Möbius centring

def mobius_centre(S: np.ndarray, F: np.ndarray, mass: np.ndarray, tol: float = 1e-10,
                  max_iter: int = 100) -> tuple[np.ndarray, dict]:
    """Möbius-centre a spherical map so Σ m_T normalise(s_i+s_j+s_k) = 0 (Baden et al. 2018).

    Gauss–Newton: D = 2 Σ m_T (I − c_T c_Tᵀ), step a = −D⁻¹C (a point of the unit ball, shortened to
    |a| ≤ tanh 2 and halved until |C| decreases), applied as p ↦ (1−|a|²)(p+a)/|p+a|² + a, which maps
    the unit sphere to itself preserving orientation.
    """
    m = np.asarray(mass, dtype=np.float64)
    m = m / m.sum()

    def centre(X):
        c = _normalize(X[F].sum(1))
        return c, m @ c

    def apply(X, a):
        pa = X + a
        Y = (1.0 - a @ a) * pa / (pa * pa).sum(1, keepdims=True) + a
        return _normalize(Y)

    c, C = centre(S)
    it = 0
    for it in range(1, max_iter + 1):
        nC = np.linalg.norm(C)
        if nC < tol:
            break
        D = 2.0 * (np.eye(3) * m.sum() - np.einsum("t,ti,tj->ij", m, c, c))
        sigma = -np.linalg.solve(D, C)
        ns = np.linalg.norm(sigma)
        a = sigma / ns * np.tanh(min(ns, 2.0)) if ns > 0.5 else sigma
        for _ in range(40):
            Y = apply(S, a)
            c2, C2 = centre(Y)
            if np.isfinite(C2).all() and np.linalg.norm(C2) < nC:
                break
            a = 0.5 * a
        else:
            break
        S, c, C = Y, c2, C2
    return S, {"centre_iterations": it, "centroid_norm": float(np.linalg.norm(C))}


# ----------------------------------------------------------------------------------------------
# quality

def theta_phi(sphere: np.ndarray) -> np.ndarray:
    """Paper Eq. 2: θ̂ = atan2(√(x²+y²), z)/π ∈ [0,1], φ̂ = atan2(y, x)/(2π) + 0.5 ∈ [0,1]."""
    s = np.asarray(sphere, dtype=np.float64)
    th = np.arctan2(np.hypot(s[:, 0], s[:, 1]), s[:, 2]) / np.pi
    ph = np.arctan2(s[:, 1], s[:, 0]) / (2 * np.pi) + 0.5
    return np.stack([th, ph], 1)


def map_quality(V: np.ndarray, F: np.ndarray, sphere: np.ndarray) -> dict:
    """Statistics of a map mesh (V, F) → sphere over the faces F (SPEC §3.3).

    Angles: per corner |mesh angle − chordal sphere-triangle angle| in degrees. Areas: std of
    log((A_sphere/ΣA_sphere)/(A_mesh/ΣA_mesh)) over faces with finite values (chordal sphere areas).
    ``min_relative_area`` = min chordal area / (4π/#faces). ``centroid_norm`` = |Σ m_T c_T| with
    m_T the normalised mesh face areas and c_T the normalised face directions (0 after centring).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    S = np.asarray(sphere, dtype=np.float64)
    finite = bool(np.isfinite(S).all())
    det = face_dets(S, F)
    flipped = ~(det > 0)
    As = _face_areas(S, F)
    Am = _face_areas(V, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.degrees(np.abs(_corner_angles(S, F) - _corner_angles(V, F))).ravel()
        r = np.log((As / As.sum()) / (Am / Am.sum()))
        c = _normalize(S[F].sum(1))
        centroid = np.linalg.norm((Am / Am.sum()) @ c)
    d = d[np.isfinite(d)]
    rf = r[np.isfinite(r)]
    a, b, cc = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    geo = 2.0 * np.arctan2(np.abs(det), 1.0 + (a * b).sum(1) + (b * cc).sum(1) + (cc * a).sum(1))
    return {
        "faces": int(len(F)),
        "finite": finite,
        "flips": int(flipped.sum()),
        "flipped_area_fraction": float(As[flipped].sum() / As.sum()) if As.sum() > 0 else 1.0,
        "angle_error_mean": float(d.mean()) if len(d) else float("nan"),
        "angle_error_median": float(np.median(d)) if len(d) else float("nan"),
        "angle_error_p99": float(np.percentile(d, 99)) if len(d) else float("nan"),
        "angle_error_std": float(d.std()) if len(d) else float("nan"),
        "log_area_std": float(rf.std()) if len(rf) else float("nan"),
        "log_area_abs_mean": float(np.abs(rf).mean()) if len(rf) else float("nan"),
        "log_area_nonfinite": int(len(r) - len(rf)),
        "min_relative_area": float(As.min() / (4 * np.pi / len(F))),
        "centroid_norm": float(centroid),
        "unit_norm_error": float(np.abs(np.linalg.norm(S, axis=1) - 1.0).max()) if finite else float("inf"),
        "geodesic_area_fraction": float(geo.sum() / (4 * np.pi)),
    }


# ----------------------------------------------------------------------------------------------
# driver

def _orient(S: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Make det > 0 the majority in face order (negation = reflection through the origin)."""
    return -S if np.sum(np.sign(face_dets(S, F))) < 0 else S


def _valid(S: np.ndarray, F: np.ndarray) -> bool:
    return bool(np.isfinite(S).all()) and bool((face_dets(S, F) > 0).all())


def _angle_error(V, F, S) -> float:
    return float(np.degrees(np.abs(_corner_angles(S, F) - _corner_angles(V, F))).mean())


MAP_METHODS = ("auto", "choi", "cmcf", "balanced")


def candidate_figures(V, F, S) -> dict:
    """The figures ``quality.json`` lists for one candidate map over faces F: flips (det ≤ 0),
    mean angle error (degrees), std of the log area ratio and the shortest sphere edge."""
    if not np.isfinite(S).all():
        return {"flips": int(len(F)), "angle_error_mean": float("inf"), "log_area_std": float("inf"),
                "min_sphere_edge": 0.0}
    from data_pipelines.balanced import area_figures

    std, edge = area_figures(V, F, S)
    return {"flips": int((face_dets(S, F) <= 0).sum()), "angle_error_mean": _angle_error(V, F, S),
            "log_area_std": std, "min_sphere_edge": edge}


def spherical_map(V, F, *, mass_faces=None, method: str = "auto", centre: bool = True,
                  compare_below: int = 2000, max_triangles: int = 6, balanced: dict | None = None) -> SphereMap:
    """Map a closed genus-0 mesh to the unit sphere; see the module docstring.

    ``mass_faces``: faces used for the centring masses and for choosing between candidate maps
    (an int k = the first k faces, a boolean mask or an index array; default all faces).
    ``method``: "auto" (every Choi big-triangle candidate; cMCF as well on parts with at most
    ``compare_below`` vertices or when no Choi map is valid), "choi" (Choi candidates, cMCF only as
    fallback), "cmcf", or "balanced" (the "auto" map, then ``balanced.balanced_map`` with the
    keyword arguments ``balanced``). Of the candidates the flip-free, centred one with the lowest
    mean angle error on ``mass_faces`` is kept, whatever the part's size; ``info["attempts"]`` lists
    every candidate with its figures (``candidate_figures``) and seconds.
    """
    t0 = time.perf_counter()
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if method not in MAP_METHODS:
        raise ValueError(f"method must be one of {', '.join(MAP_METHODS)}, got {method!r}")
    if method == "balanced":
        from data_pipelines.balanced import balanced_map

        m = spherical_map(V, F, mass_faces=mass_faces, method="auto", centre=centre,
                          compare_below=compare_below, max_triangles=max_triangles)
        if not _valid(m.sphere, F):     # nothing flip-free to start from: report the conformal map
            return m
        k = mass_faces if mass_faces is None or np.isscalar(mass_faces) else np.asarray(mass_faces)
        S, binfo = balanced_map(V, F, m.sphere, mass_faces=k, **(balanced or {}))
        info = dict(m.info, balanced=binfo, conformal_method=m.method)
        return SphereMap(sphere=S, method=m.method + "+balanced", seconds=time.perf_counter() - t0, info=info)
    if mass_faces is None:
        mf = np.arange(len(F))
    elif np.isscalar(mass_faces):
        mf = np.arange(int(mass_faces))
    else:
        mf = np.asarray(mass_faces)
        mf = np.flatnonzero(mf) if mf.dtype == np.bool_ else mf.astype(np.int64)
    mass = _face_areas(V, F[mf])
    Fm = F[mf]

    def finish(S, name):
        """Orient, centre, validate; returns (name, S, info, valid, centred)."""
        S = _orient(S, F)
        info = {}
        if centre and np.isfinite(S).all():
            Sc, info = mobius_centre(S, Fm, mass)
            if _valid(Sc, F) and info["centroid_norm"] < 1e-8:
                return (name + "+centre", Sc, info, True, True)
            info["centre_rejected"] = True
        return (name, S, info, _valid(S, F), not centre)

    def good(r):
        return r[3] and r[4]

    attempts, results = [], []

    def record(r, base, t_start):
        r[2]["attempt"] = len(attempts)
        fig = candidate_figures(V, Fm, r[1])
        fig["flips"] = _flip_count_all(r[1], F)          # over every closed face, as validated
        attempts.append({**base, "method_name": r[0], "valid": r[3], "centred": r[4], **fig,
                         "seconds": round(time.perf_counter() - t_start, 6)})
        results.append(r)

    def big_triangle_maps(name, make):
        """Map and record ``make(f)`` for every big-triangle candidate f; the results (numerical
        failures are recorded as attempts with their error)."""
        out = []
        for f in big_triangle_candidates(V, F)[:max_triangles]:
            ts = time.perf_counter()
            try:
                with np.errstate(all="ignore"):
                    r = finish(make(f), name)
            except (RuntimeError, np.linalg.LinAlgError) as exc:   # e.g. a singular Beltrami system
                attempts.append({"method": name, "big_face": f, "valid": False, "centred": False,
                                 "error": f"{type(exc).__name__}: {exc}"})
                continue
            r[2]["big_face"] = f
            record(r, {"method": name, "big_face": f}, ts)
            out.append(r)
        return out

    if method in ("auto", "choi"):
        L = igl.cotmatrix(V, F)
        # every big-triangle candidate: which one gives the best map depends on the mesh, not on
        # its size (the first valid one left mirror-image parts with maps 0.8-2.4° apart)
        big_triangle_maps("choi", lambda f: choi_map(V, F, f, L))
    # cMCF costs 100 factorisations: on large parts only when no Choi map is valid
    if method == "cmcf" or not any(good(r) for r in results) or (method == "auto" and len(V) <= compare_below):
        for tol in (1e-4, 0.0):   # early-stopped flow first, the full 100 steps if that is not valid
            ts = time.perf_counter()
            try:
                with np.errstate(all="ignore"):
                    r = finish(cmcf_map(V, F, tol=tol), "cmcf")
            except (RuntimeError, np.linalg.LinAlgError) as exc:
                attempts.append({"method": "cmcf", "tol": tol, "valid": False, "centred": False,
                                 "error": f"{type(exc).__name__}: {exc}"})
                continue
            record(r, {"method": "cmcf", "tol": tol}, ts)
            if good(r):
                break

    def untangled(r):
        """Record the untangled (then re-centred) version of the candidate ``r``: a folded one, or a
        flip-free one whose centring folds it."""
        from data_pipelines.untangle import untangle

        ts = time.perf_counter()
        S = r[1]
        if r[3] and centre:               # flip-free, but centring folds it: untangle the centred map
            S, _ = mobius_centre(S, Fm, mass)
        best = None                       # (map, centred, centring info)
        for _ in range(3):                # centring moves every vertex a little: it may fold a sliver again
            S = untangle(V, F, S, W=W)
            if S is None:
                break
            best = (S, not centre, {})
            if not centre:
                break
            Sc, cinfo = mobius_centre(S, Fm, mass)
            if _valid(Sc, F):
                best = (Sc, cinfo["centroid_norm"] < 1e-8, cinfo)
                break
            S = Sc
        if best is None:
            attempts.append({"method": "untangle", "of_attempt": r[2]["attempt"], "valid": False,
                             "centred": False, "error": "no disk up to the largest ring count unfolds it"})
            return
        S, centred, cinfo = best
        name = r[0] + "+untangle" + ("+centre" if centre and centred else "")
        u = (name, S, dict(cinfo, untangled_from=r[2]["attempt"]), True, centred)
        record(u, {"method": "untangle", "of_attempt": r[2]["attempt"]}, ts)

    if not any(good(r) for r in results):
        W = mean_value_weights(V, F)      # the untangling's and the Tutte embedding's weights
    if results and not any(good(r) for r in results):
        # every candidate folds somewhere (obtuse corners make cotangent weights negative): Choi maps
        # with the intrinsic Delaunay Laplacian (no negative weight) as further candidates, then every
        # folded candidate untangled — a small disk around each flipped face re-embedded — and centred
        # again (data_pipelines.untangle)
        if method in ("auto", "choi"):
            L_idt = intrinsic_delaunay_laplacian(V, F)
            big_triangle_maps("choi-idt", lambda f: choi_map(V, F, f, L_idt))
        for r in [r for r in results if not good(r) and np.isfinite(r[1]).all()]:
            untangled(r)
    if not any(r[3] for r in results):
        # still nothing flip-free (a coarse, badly triangulated limb): the mean-value Tutte
        # embedding, planar-bijective by construction, untangled where the projection folds a face
        for r in big_triangle_maps("tutte", lambda f: tutte_map(V, F, f, W)):
            if not good(r) and np.isfinite(r[1]).all():
                untangled(r)

    def rank(r):
        err = _angle_error(V, Fm, r[1]) if np.isfinite(r[1]).all() else np.inf
        # rounded: candidates congruent by a symmetry of the mesh tie exactly, not by round-off
        # (a rigid motion of the input must not change the choice)
        return (not r[3], not r[4], round(err, 9))

    if not results:
        raise UserError("spherical map: every method failed numerically ("
                        + "; ".join(a.get("error", "") for a in attempts) + "); the part may be too long "
                        "and thin or badly triangulated — split it into shorter parts")
    name, S, info, _, _ = min(results, key=rank)     # min: the first of equal ranks (stable)
    for i, a in enumerate(attempts):
        a["chosen"] = i == info.get("attempt")
    info = dict(info, attempts=attempts)
    return SphereMap(sphere=S, method=name, seconds=time.perf_counter() - t0, info=info)


def _flip_count_all(S: np.ndarray, F: np.ndarray) -> int:
    """Faces with det ≤ 0 (or a non-finite map: all), as ``map_quality`` counts them."""
    return int(len(F)) if not np.isfinite(S).all() else int((face_dets(S, F) <= 0).sum())


# ----------------------------------------------------------------------------------------------
# synthetic test mesh and timing benchmark

def capsule_mesh(length_over_circumference: float, n_around: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Closed, outward-oriented capsule of radius 1 with nearly isotropic triangles (tests, benchmark).

    Total length = ``length_over_circumference`` · 2π; rings of ``n_around`` vertices spaced by the
    edge length around, alternately offset by half a step, one vertex at each pole.
    """
    c = 2 * np.pi
    total = length_over_circumference * c
    cyl = max(total - 2.0, 0.0)
    h = c / n_around
    prof = np.pi + cyl
    ns = max(int(round(prof / h)), 4)
    s = np.linspace(0.0, prof, ns + 1)[1:-1]
    a = np.clip(s, 0, np.pi / 2)
    t = np.clip(s - np.pi / 2 - cyl, 0, np.pi / 2)
    z = np.where(s < np.pi / 2, -cyl / 2 - np.cos(a), np.where(s < np.pi / 2 + cyl, -cyl / 2 + (s - np.pi / 2), cyl / 2 + np.sin(t)))
    r = np.where(s < np.pi / 2, np.sin(a), np.where(s < np.pi / 2 + cyl, 1.0, np.cos(t)))
    nr = len(s)
    k = np.arange(nr)[:, None]
    ang = (np.arange(n_around)[None, :] + 0.5 * (k % 2)) * 2 * np.pi / n_around
    ring = np.stack([r[:, None] * np.cos(ang), r[:, None] * np.sin(ang), np.broadcast_to(z[:, None], ang.shape)], -1)
    V = np.vstack([[0.0, 0.0, -cyl / 2 - 1.0], ring.reshape(-1, 3), [0.0, 0.0, cyl / 2 + 1.0]])
    idx = 1 + np.arange(nr * n_around).reshape(nr, n_around)
    i = np.arange(n_around)
    j = (i + 1) % n_around
    faces = [np.stack([np.zeros(n_around, np.int64), idx[0, j], idx[0, i]], 1)]
    for q in range(nr - 1):
        A, B = idx[q], idx[q + 1]
        if (q + 1) % 2:   # upper ring offset by +half a step
            faces += [np.stack([A[i], A[j], B[i]], 1), np.stack([B[i], A[j], B[j]], 1)]
        else:
            faces += [np.stack([A[i], A[j], B[j]], 1), np.stack([A[i], B[j], B[i]], 1)]
    top = len(V) - 1
    faces.append(np.stack([np.full(n_around, top), idx[-1, i], idx[-1, j]], 1))
    return V, np.vstack(faces).astype(np.int64)


def _benchmark() -> None:
    """Print spherical_map wall times at ~1k/5k/20k/50k vertices (python -m data_pipelines.spherical)."""
    import os
    import sys
    from pathlib import Path

    cases = []
    for m in (38, 86, 171, 271):
        V, F = capsule_mesh(0.5, m)
        bump = 1 + 0.1 * np.sin(2 * V[:, [0]]) * np.cos(3 * V[:, [1]] + V[:, [2]])   # smooth, asymmetric
        cases.append((f"bumpy capsule L/c 0.5, n_around {m}", V * bump, F))
    david = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "david.ply"
    if david.is_file():
        from data_pipelines.mesh_io import read_mesh
        V, F = read_mesh(david)
        cases.append(("david", V, F))
        Vu, Fu = igl.upsample(V, F)
        cases.append(("david upsampled x4", Vu, np.asarray(Fu, dtype=np.int64)))
    print(f"threads: {os.cpu_count()} cpus; numpy {np.__version__}; python {sys.version.split()[0]}")
    for name, V, F in cases:
        spherical_map(V, F)  # warm-up
        times = []
        for _ in range(3):
            m = spherical_map(V, F)
            times.append(m.seconds)
        q = map_quality(V, F, m.sphere)
        print(f"{name:40s} {len(V):7d} v  {m.method:12s} best {min(times):.3f} s  flips {q['flips']}  "
              f"angle error mean {q['angle_error_mean']:.3f} deg")


if __name__ == "__main__":
    _benchmark()
