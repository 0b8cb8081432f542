"""synth_body: a procedural DFAUST-like body dataset (SPEC §2.1).

Template (DFAUST/SMPL-like: one closed genus-0 surface, 6,890 vertices and 13,776 faces at full
size): the zero level set of a smooth union of round cones and ellipsoids around a 17-joint
skeleton in an A-pose (height ≈ 1.72 m, y up, z forward, +x the subject's left), meshed with
``igl.marching_cubes``, decimated with ``igl.decimate`` to exactly 2V − 4 faces and projected
back onto the level set; the result is
checked to be closed, manifold, genus 0 and free of degenerate faces.

Part labels: head, torso, left/right arm, left/right leg (6), optionally + left/right hand and
foot (10). Labels come from clean planes across the neck, each upper arm, each thigh (and wrists,
ankles), so splitting by label (a face belongs to a part iff its 3 vertices do) gives connected
genus-0 parts whose cuts open one boundary loop per cut (torso: neck + 2 shoulders + 2 hips).

Variation: subjects (height, limb lengths, girths: per-bone affine maps blended with the skinning
weights) and motions (13 DFAUST-like sequences, each with a per-sequence time warp and a slow
stance drift, so no two frames coincide) posed by linear blend skinning. The skinning
weights are a softmax of the per-bone signed distance of the rest position, so every frame is a
continuous function of the rest-pose position (continuous ground truth at any surface point).
"""
from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from data_pipelines.mesh_io import sha256_arrays
from data_pipelines.synthetic import (
    GENERATOR_VERSION,
    SyntheticDataset,
    rotation_matrix,
    sequence_layout,
    smoothstep,
)

TEMPLATE_SIZES = {
    # around: target vertices around each limb cross-section (limb density warp, below); tiny
    # cannot afford more within 600 vertices; full (DFAUST-like) has ≥ 12 unwarped (k = 1)
    "tiny": dict(vertices=600, grid=0.012, around=4.5),
    "small": dict(vertices=1250, grid=0.010, around=6),
    "full": dict(vertices=6890, grid=0.007, around=9),  # DFAUST / SMPL: 6,890 vertices, 13,776 faces
}
SEQUENCE_SIZES = {
    "tiny": dict(subjects=2, motions=6, frames=(14, 16)),      # ≤ 192 meshes
    "small": dict(subjects=4, motions=8, frames=(28, 34)),     # ≈ 1,000 meshes
    "full": dict(subjects=10, motions=13, frames=(260, 340)),  # ≈ 39k meshes (DFAUST ≈ 41k)
}
MOTIONS = [
    "jumping_jacks", "knee_bends", "punching", "running_on_spot", "hip_sway", "arm_swing",
    "chicken_wings", "one_leg_jump", "shake_arms", "light_hopping", "shake_shoulders", "twist",
    "head_nod",
]  # DFAUST-like motion names (peers §1.3); smaller sizes take a prefix

PARTS6 = ["head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"]
PARTS10 = PARTS6 + ["left_hand", "right_hand", "left_foot", "right_foot"]

# ---------------------------------------------------------------- skeleton (rest A-pose, metres)
ARM_ANGLE = np.radians(47.0)  # arm direction below the horizontal
_aL = np.array([np.cos(ARM_ANGLE), -np.sin(ARM_ANGLE), 0.0])
_aR = _aL * np.array([-1.0, 1.0, 1.0])
_shL, _shR = np.array([0.175, 1.40, 0.0]), np.array([-0.175, 1.40, 0.0])
UPPER_ARM, FOREARM, HAND = 0.29, 0.255, 0.18


def _side(v, s):
    return np.asarray(v, dtype=np.float64) * np.array([s, 1.0, 1.0])


JOINT_NAMES = ["pelvis", "spine", "chest", "neck", "head",
               "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
               "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"]
PARENTS = np.array([-1, 0, 1, 2, 3, 2, 5, 6, 2, 8, 9, 0, 11, 12, 0, 14, 15])
J_REST = np.array([
    [0.0, 0.95, 0.0], [0.0, 1.10, 0.0], [0.0, 1.28, 0.0], [0.0, 1.46, 0.0], [0.0, 1.56, 0.0],
    _shL, _shL + UPPER_ARM * _aL, _shL + (UPPER_ARM + FOREARM) * _aL,
    _shR, _shR + UPPER_ARM * _aR, _shR + (UPPER_ARM + FOREARM) * _aR,
    [0.095, 0.92, 0.0], [0.12, 0.50, 0.0], [0.135, 0.085, -0.01],
    [-0.095, 0.92, 0.0], [-0.12, 0.50, 0.0], [-0.135, 0.085, -0.01],
])
HEEL = {s: _side([0.14, 0.045, -0.04], s) for s in (1, -1)}
TOE = {s: _side([0.15, 0.035, 0.15], s) for s in (1, -1)}
SOLE_Y = 0.003  # rest height of the sole reference points (heel and toe bottoms)


def _bone_dir(b):
    """Rest direction of bone b (towards its child / end point)."""
    ends = {0: [0, 1.10, 0], 1: [0, 1.28, 0], 2: [0, 1.46, 0], 3: [0, 1.56, 0], 4: [0, 1.72, 0],
            7: J_REST[7] + HAND * _aL, 10: J_REST[10] + HAND * _aR,
            13: TOE[1], 16: TOE[-1]}
    children = {5: 6, 6: 7, 8: 9, 9: 10, 11: 12, 12: 13, 14: 15, 15: 16}
    end = J_REST[children[b]] if b in children else np.asarray(ends[b], dtype=np.float64)
    d = end - J_REST[b]
    return d / np.linalg.norm(d)


BONE_DIRS = np.array([_bone_dir(b) for b in range(len(J_REST))])


def _primitives():
    """SDF primitives: (kind, params, bone). kinds: 'cone' (a, b, ra, rb), 'ell' (c, R, radii)."""
    I = np.eye(3)
    P = [
        ("ell", (np.array([0.0, 0.94, -0.005]), I, np.array([0.155, 0.12, 0.105])), 0),
        ("ell", (np.array([0.0, 1.10, 0.005]), I, np.array([0.14, 0.13, 0.10])), 1),
        ("ell", (np.array([0.0, 1.28, 0.0]), I, np.array([0.165, 0.17, 0.11])), 2),
        ("cone", (np.array([-0.15, 1.40, -0.01]), np.array([0.15, 1.40, -0.01]), 0.055, 0.055), 2),
        ("cone", (np.array([0.0, 1.38, 0.0]), np.array([0.0, 1.56, 0.005]), 0.056, 0.05), 3),
        ("ell", (np.array([0.0, 1.615, 0.015]), I, np.array([0.078, 0.105, 0.095])), 4),
        ("ell", (np.array([0.0, 1.60, 0.105]), I, np.array([0.014, 0.025, 0.02])), 4),  # nose
    ]
    for s, (sh, el, wr), a in ((1, (5, 6, 7), _aL), (-1, (8, 9, 10), _aR)):
        P.append(("cone", (J_REST[sh], J_REST[el], 0.048, 0.038), sh))
        P.append(("cone", (J_REST[el], J_REST[wr], 0.036, 0.027), el))
        Rh = np.stack([a, np.cross([0.0, 0.0, 1.0], a), [0.0, 0.0, 1.0]], axis=1)  # columns: along, across, depth
        P.append(("ell", (J_REST[wr] + 0.085 * a, Rh, np.array([0.10, 0.045, 0.021])), wr))
    for s, (hp, kn, an) in ((1, (11, 12, 13)), (-1, (14, 15, 16))):
        P.append(("cone", (J_REST[hp], J_REST[kn], 0.078, 0.052), hp))
        P.append(("cone", (J_REST[kn], J_REST[an], 0.05, 0.034), kn))
        P.append(("cone", (HEEL[s], TOE[s], 0.042, 0.032), an))
    return P


PRIMITIVES = _primitives()
BLEND = 0.025  # smooth-union radius (m)
# Skinning softness (m): weights = softmax(−bone_distance / TAU). 0.035 blends a joint over about
# 4·TAU ≈ 14 cm of distance difference (SMPL-like wide shoulder / hip / knee / elbow weights). The
# former 0.012 (a 5 cm band) folded LBS triangles inside out at flexed joints (hip flexion in
# knee_bends / running_on_spot, shoulders in jumping_jacks / punching, knees and elbows at full):
# 7 / 17 face-frames at tiny seeds 0 / 1, 34 / 77 at small, 226 in every 10th full frame; now 0.
TAU = 0.035
# Left / right bones get +SIDE_GATE·(distance past the midplane x = 0) added to their distance, so
# the wide blend never drags one thigh's inner side (or one side of the chest) with the other leg
# (arm): other-side weight ≤ 1 % at 4 cm from the midplane (without the gate: 9 %).
BONE_SIDE = np.array([0, 0, 0, 0, 0, 1, 1, 1, -1, -1, -1, 1, 1, 1, -1, -1, -1], dtype=np.float64)
SIDE_GATE = 2.0


def _sdf_prim(p, kind, prm):
    if kind == "cone":
        a, b, ra, rb = prm
        ab = b - a
        h = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(p - (a + h[:, None] * ab), axis=1) - (ra + (rb - ra) * h)
    c, R, r = prm
    q = (p - c) @ R  # local coordinates
    k0 = np.linalg.norm(q / r, axis=1)
    k1 = np.linalg.norm(q / (r * r), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _smin(a, b, k):
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def body_sdf(p):
    d = None
    for kind, prm, _ in PRIMITIVES:
        di = _sdf_prim(p, kind, prm)
        d = di if d is None else _smin(d, di, BLEND)
    return d


def skin_weights(p):
    """(n, J) LBS weights: softmax over bones of −(side-gated distance to the bone's primitives)/TAU."""
    n_j = len(J_REST)
    D = np.full((len(p), n_j), np.inf)
    for kind, prm, bone in PRIMITIVES:
        D[:, bone] = np.minimum(D[:, bone], _sdf_prim(p, kind, prm))
    D += SIDE_GATE * np.maximum(0.0, -np.outer(p[:, 0], BONE_SIDE))
    logits = -D / TAU
    logits -= logits.max(axis=1, keepdims=True)
    W = np.exp(np.maximum(logits, -60.0))  # clamp (continuous): no subnormals, which make BLAS crawl
    return W / W.sum(axis=1, keepdims=True)


# ---------------------------------------------------------------- template mesh

def _edges(F):
    return np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)


def _euler_and_edges(V, F):
    u, c = np.unique(_edges(F), axis=0, return_counts=True)
    return len(V) - len(u) + len(F), c


@functools.lru_cache(maxsize=4)
def body_mesh(size: str):
    """(V, F) of the closed genus-0 body template at ``size`` (marching cubes + qslim)."""
    import igl

    cfg = TEMPLATE_SIZES[size]
    hgrid = cfg["grid"]
    lo = np.array([-0.78, -0.02, -0.14])
    hi = np.array([0.78, 1.75, 0.21])
    n = np.ceil((hi - lo) / hgrid).astype(int) + 1
    xs, ys, zs = (lo[i] + hgrid * np.arange(n[i]) for i in range(3))
    # igl layout: S(x + y*nx + z*nx*ny)
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    GV = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    S = _narrow_band_sdf(xs, ys, zs, hgrid) + 1e-7  # never exactly 0 at a corner (no degenerate faces)
    V, F, _ = igl.marching_cubes(S, GV, int(n[0]), int(n[1]), int(n[2]), 0.0)
    V, F = _largest_component(V, F)
    target_faces = 2 * cfg["vertices"] - 4
    # igl.decimate (shortest-edge collapse, midpoint placement) keeps triangles well shaped (qslim
    # makes long slivers along the limbs). It spends vertices uniformly by area, which leaves a
    # coarse template only ~5 vertices around a forearm; so it runs in a warped space where the thin
    # limb segments are scaled up (``_limb_warp``), and each vertex is mapped back by the warp's
    # exact inverse, then projected back onto the level set.
    region, profiles = _limb_warp(V, F, cfg["vertices"], cfg["around"])
    Vw = _apply_limb_warp(V, region, profiles)
    U, G, _, I = igl.decimate(np.asfortranarray(Vw), np.asfortranarray(F.astype(np.int32)), int(target_faces))
    used = np.unique(G)
    U, G = _compact(U, G)
    U = _apply_limb_warp(U, region[np.asarray(I)[used]], profiles, inverse=True)
    U = _project_to_surface(U, G)
    if _signed_volume(U, G) < 0:
        G = G[:, [0, 2, 1]]
    _check_closed_genus0(U, G, f"synth_body/{size} template")
    return np.ascontiguousarray(U), np.ascontiguousarray(G)


# Limb density warp. Each limb is a straight chain (arm: shoulder → hand along the arm axis; leg:
# hip → ankle axis, the foot lying beyond the ankle) with axial coordinate t and radial offset q.
# The warp maps o + t·a + q to o + s(t)·a + k(t)·q with s' = k^WARP_AXIAL: a diffeomorphism of
# space (Jacobian triangular with positive diagonal), the identity for t ≤ t0, so it is continuous
# with the unwarped torso; its inverse is exact (t from the monotone s, then q / k).
# k(t) = max(1, around · ROUND_SPACING · h / (2π R(t))) (non-decreasing down the limb, at most
# WARP_MAX), with R(t) the limb radius of the SDF primitives and h the mean edge length the
# decimator will reach in the warped space (fixed point: h depends on the warped area): every limb
# section keeps ≈ ``around`` (TEMPLATE_SIZES) vertices around its circumference (DFAUST/SMPL: ≥ ~10
# around a forearm). At full size k = 1 throughout (the template is the plain decimation).
ROUND_SPACING = 1.1      # spacing of the vertices around a limb ≈ 1.1 × mean edge length (measured)
WARP_MAX = 3.0           # at most 3× more vertices around a limb than plain decimation gives
WARP_AXIAL = 0.5         # axial scale = k**0.5: triangles ≤ √k elongated along the limb, cost ∝ k^1.5
ARM_RAMP = (0.10, 0.22)  # k ramps in from 1 over this t range (m along the arm from the shoulder)
LEG_RAMP = (0.22, 0.40)  # … and along the leg from the hip joint (well below the crotch)


def _limb_chains():
    """Per limb: origin, unit axis, radius profile (t, R) from the SDF primitives, ramp, side."""
    def ellipse_radius(a, b):  # radius of the circle with the ellipse's perimeter (Ramanujan)
        return 0.5 * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))

    out = []
    for s, (sh, el, wr), (hp, kn, an) in ((1, (5, 6, 7), (11, 12, 13)), (-1, (8, 9, 10), (14, 15, 16))):
        o, a = J_REST[sh], (_aL if s == 1 else _aR)
        cones = {prm[0].tobytes(): prm for kind, prm, b in PRIMITIVES if kind == "cone" and b in (sh, el)}
        up, fo = cones[J_REST[sh].tobytes()], cones[J_REST[el].tobytes()]
        hand = next(prm for kind, prm, b in PRIMITIVES if kind == "ell" and b == wr)
        t_el, t_wr = (J_REST[el] - o) @ a, (J_REST[wr] - o) @ a
        r_hand = ellipse_radius(hand[2][1], hand[2][2])
        prof = [(0.0, up[2]), (t_el, up[3]), (t_el, fo[2]), (t_wr, fo[3]), (t_wr + 0.05, r_hand), (2.0, r_hand)]
        out.append(dict(o=o, a=a, prof=np.array(prof), ramp=ARM_RAMP, kind="arm", side=s))
        o = J_REST[hp]
        a = (J_REST[an] - o) / np.linalg.norm(J_REST[an] - o)
        cones = [prm for kind, prm, b in PRIMITIVES if kind == "cone" and b in (hp, kn, an)]
        th, sn, ft = cones  # thigh, shin, foot (primitive order)
        t_kn, t_an = (J_REST[kn] - o) @ a, (J_REST[an] - o) @ a
        prof = [(0.0, th[2]), (t_kn, th[3]), (t_kn, sn[2]), (t_an, sn[3]), (t_an + 0.05, ft[3]), (2.0, ft[3])]
        out.append(dict(o=o, a=a, prof=np.array(prof), ramp=LEG_RAMP, kind="leg", side=s))
    return out


def _limb_regions(V):
    """Chain index per vertex (−1: torso / head, not warped). Below its ramp a chain is the identity."""
    region = np.full(len(V), -1, dtype=np.int64)
    for i, c in enumerate(_limb_chains()):
        P = V - c["o"]
        t = P @ c["a"]
        r = np.linalg.norm(P - t[:, None] * c["a"], axis=1)
        m = t > c["ramp"][0] - 0.02
        m &= (r < 0.11) if c["kind"] == "arm" else (c["side"] * V[:, 0] > 0)
        if np.any(region[m] >= 0):
            raise RuntimeError("synth_body: limb warp regions overlap")
        region[m] = i
    return region


def _warp_profile(c, h, around):
    """Tabulated (t, k, s) of chain c for decimation edge length h."""
    t = np.linspace(-0.2, 2.0, 22001)
    R = np.interp(t, c["prof"][:, 0], c["prof"][:, 1])
    k = np.clip(around * ROUND_SPACING * h / (2 * np.pi * R), 1.0, WARP_MAX)
    k = np.maximum.accumulate(k)  # limbs taper: never fewer vertices around further down
    k = 1.0 + (k - 1.0) * smoothstep(np.clip((t - c["ramp"][0]) / (c["ramp"][1] - c["ramp"][0]), 0.0, 1.0))
    ka = k ** WARP_AXIAL
    s = t[0] + np.concatenate([[0.0], np.cumsum(0.5 * (ka[1:] + ka[:-1]) * np.diff(t))])
    return t, k, s


def _limb_warp(V, F, n_vertices, around, iters=8):
    """(region per vertex, per-chain profiles or None) for decimating (V, F) to n_vertices."""
    region = _limb_regions(V)
    area = lambda X: 0.5 * np.linalg.norm(np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]), axis=1).sum()
    A = area(V)
    profiles = None
    for _ in range(iters):
        h = np.sqrt(2.0 * A / (np.sqrt(3.0) * n_vertices))  # closed mesh: 2n faces of (√3/4)h²
        profiles = [_warp_profile(c, h, around) for c in _limb_chains()]
        if all(p[1].max() == 1.0 for p in profiles):
            return region, None
        A = area(_apply_limb_warp(V, region, profiles))
    return region, profiles


def _apply_limb_warp(V, region, profiles, inverse=False):
    if profiles is None:
        return V
    W = np.array(V, dtype=np.float64)
    for i, (c, (t_, k_, s_)) in enumerate(zip(_limb_chains(), profiles)):
        m = region == i
        P = W[m] - c["o"]
        t = P @ c["a"]
        q = P - t[:, None] * c["a"]
        if inverse:
            t2 = np.interp(t, s_, t_)
            q2 = q / np.interp(t2, t_, k_)[:, None]
        else:
            t2 = np.interp(t, t_, s_)
            q2 = q * np.interp(t, t_, k_)[:, None]
        W[m] = c["o"] + t2[:, None] * c["a"] + q2
    return W


def _narrow_band_sdf(xs, ys, zs, h, step=4):
    """SDF on the grid (z, y, x order, flattened), exact only in a band around the surface.

    Coarse samples every ``step`` cells; a fine sample whose nearest coarse sample (at most
    √3·step/2 cells away) is more than that + 2 cells from the surface keeps the coarse value: the
    SDF is ≈ 1-Lipschitz, so neither it nor its grid neighbours can change sign there.
    """
    cz, cy, cx = np.arange(0, len(zs), step), np.arange(0, len(ys), step), np.arange(0, len(xs), step)
    CZ, CY, CX = np.meshgrid(zs[cz], ys[cy], xs[cx], indexing="ij")
    coarse = body_sdf(np.stack([CX.ravel(), CY.ravel(), CZ.ravel()], 1)).reshape(CZ.shape)
    iz = np.minimum(np.round(np.arange(len(zs)) / step).astype(int), len(cz) - 1)
    iy = np.minimum(np.round(np.arange(len(ys)) / step).astype(int), len(cy) - 1)
    ix = np.minimum(np.round(np.arange(len(xs)) / step).astype(int), len(cx) - 1)
    S = coarse[np.ix_(iz, iy, ix)].copy()
    band = np.abs(S) < (0.5 * np.sqrt(3.0) * step + 2.0) * h  # nearest coarse sample + 2 cells
    kz, ky, kx = np.nonzero(band)
    S[band] = body_sdf(np.stack([xs[kx], ys[ky], zs[kz]], 1))
    return S.ravel()


def _face_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def _project_to_surface(V, F, steps=3, eps=1e-5):
    """Newton steps onto body_sdf = 0, undone for any vertex whose faces would turn > 60°."""
    n0 = _face_normals(V, F)
    U = V.copy()
    for _ in range(steps):
        d = body_sdf(U)
        g = np.stack([(body_sdf(U + eps * e) - body_sdf(U - eps * e)) / (2 * eps) for e in np.eye(3)], 1)
        U = U - (d / np.maximum((g * g).sum(1), 1e-12))[:, None] * g
    bad = (_face_normals(U, F) * n0).sum(1) < 0.5
    U[np.unique(F[bad])] = V[np.unique(F[bad])]
    return U


def _compact(V, F):
    used = np.unique(F)
    remap = -np.ones(len(V), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.asarray(V[used], dtype=np.float64), remap[np.asarray(F, dtype=np.int64)]


def _largest_component(V, F):
    F = np.asarray(F, dtype=np.int64)
    A = _vertex_adjacency(F, len(V))
    nc, lab = connected_components(A, directed=False)
    if nc > 1:
        big = np.bincount(lab[F[:, 0]]).argmax()
        F = F[lab[F[:, 0]] == big]
    return _compact(np.asarray(V, dtype=np.float64), F)


def _vertex_adjacency(F, n):
    E = _edges(F)
    return sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()


def _signed_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _check_closed_genus0(V, F, where):
    chi, counts = _euler_and_edges(V, F)
    dbl = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    nc, _ = connected_components(_vertex_adjacency(F, len(V)), directed=False)
    if chi != 2 or counts.min() != 2 or counts.max() != 2 or nc != 1 or dbl.min() <= 1e-12:
        raise RuntimeError(f"{where}: not a closed connected genus-0 mesh (χ={chi}, edge uses "
                           f"{counts.min()}..{counts.max()}, components={nc}, min 2·area={dbl.min():.3g})")


# ---------------------------------------------------------------- part labels

def _line_dist(p, c, a):
    d = p - c
    return np.linalg.norm(d - (d @ a)[:, None] * a, axis=1)


def raw_labels(V, parts, return_depth=False):
    """Per-vertex part label from cut planes (before clean-up).

    ``return_depth``: also return each vertex's signed distance past the cut plane of its part
    (≥ 0 inside the part; 0 for the torso), which ``clean_labels`` uses to keep repaired cuts near
    their planes.
    """
    lab = np.full(len(V), PARTS6.index("torso"), dtype=np.int64)
    depth = np.zeros(len(V))
    names = PARTS10 if parts == 10 else PARTS6
    for s, side in ((1, "left"), (-1, "right")):
        hip = J_REST[11 if s == 1 else 14]
        ank = J_REST[13 if s == 1 else 16]
        a = (ank - hip) / np.linalg.norm(ank - hip)
        d = (V - (hip + 0.15 * a)) @ a
        leg = (d > 0) & (_line_dist(V, hip, a) < 0.2) & (s * V[:, 0] > 0)
        lab[leg], depth[leg] = names.index(f"{side}_leg"), d[leg]
        if parts == 10:
            d = (V - (ank - 0.03 * a)) @ a
            foot = leg & (d > 0)
            lab[foot], depth[foot] = names.index(f"{side}_foot"), d[foot]
        sh = J_REST[5 if s == 1 else 8]
        wr = J_REST[7 if s == 1 else 10]
        a = _aL if s == 1 else _aR
        d = (V - (sh + 0.075 * a)) @ a
        arm = (d > 0) & (_line_dist(V, sh, a) < 0.11)
        lab[arm], depth[arm] = names.index(f"{side}_arm"), d[arm]
        if parts == 10:
            d = (V - (wr - 0.06 * a)) @ a
            hand = arm & (d > 0)  # cut on the forearm: tiny hands stay parts
            lab[hand], depth[hand] = names.index(f"{side}_hand"), d[hand]
    head = (V[:, 1] > 1.475) & (np.hypot(V[:, 0], V[:, 2]) < 0.16)
    lab[head], depth[head] = names.index("head"), V[head, 1] - 1.475
    return (lab, depth) if return_depth else lab


def _parent_part(names):
    """Label → label of the part it is cut from (torso for head/arms/legs, arm/leg for hand/foot)."""
    out = {}
    for i, n in enumerate(names):
        if n.endswith("_hand"):
            out[i] = names.index(n.replace("_hand", "_arm"))
        elif n.endswith("_foot"):
            out[i] = names.index(n.replace("_foot", "_leg"))
        elif n != "torso":
            out[i] = names.index("torso")
    return out


def clean_labels(F, lab, n_vertices, names=PARTS6, max_iter=100, depth=None):
    """Relabel stray vertices so each part (faces with 3 equal labels) is one manifold patch.

    A vertex moves to the most common other label among its neighbours (to the parent part when
    adjacent) when it has no face of its own part, is the tip of a single "ear" face of a cut-off
    part (a jagged loop that hole filling folds), pinches its part's boundary (boundary degree
    > 2), or lies in a minor component. A vertex still bad after moving to its parent (e.g. a
    valence-4 zigzag vertex, an ear in either part) pulls child-part neighbours into the parent:
    with ``depth`` (``raw_labels(..., return_depth=True)``) only the one nearest the cut plane per
    round, so the repaired cut stays within about an edge of its plane; without, all of them
    (which can cascade down a limb, e.g. along the heel: a strongly non-planar loop).
    """
    lab = lab.copy()
    parent = _parent_part(list(names))
    children = {}
    for c, p in parent.items():
        children.setdefault(p, []).append(c)
    moved = np.zeros(n_vertices, dtype=bool)
    A = _vertex_adjacency(F, n_vertices)
    A = (A + A.T).tocsr()
    for _ in range(max_iter):
        bad = np.zeros(n_vertices, dtype=bool)
        fl = lab[F]
        same = (fl[:, 0] == fl[:, 1]) & (fl[:, 1] == fl[:, 2])
        count = np.bincount(F[same].ravel(), minlength=n_vertices)
        bad |= count == 0  # no face of its own part
        child = np.isin(lab, list(parent))
        bad |= child & (count == 1)  # a lone "ear" face of a cut-off part sticking across the cut
        for l in np.unique(lab):
            Fl = F[same & (fl[:, 0] == l)]
            if len(Fl) == 0:
                continue
            u, c = np.unique(_edges(Fl), axis=0, return_counts=True)
            be = u[c == 1]
            deg = np.bincount(be.ravel(), minlength=n_vertices)
            bad |= deg > 2
            nc, comp = connected_components(_vertex_adjacency(Fl, n_vertices), directed=False)
            verts = np.unique(Fl)
            cv = comp[verts]
            if len(np.unique(cv)) > 1:
                main = np.bincount(cv).argmax()
                bad[verts[cv != main]] = True
        if not bad.any():
            return lab
        # Move towards the parent part when adjacent; a vertex still bad after such a move pulls
        # its child-part neighbours into the parent too (parents only grow, so this terminates).
        new = lab.copy()
        for v in np.flatnonzero(bad):
            l = int(lab[v])
            nb = A.indices[A.indptr[v]:A.indptr[v + 1]]
            other = lab[nb][lab[nb] != l]
            par = parent.get(l)
            if moved[v]:
                kids = nb[np.isin(lab[nb], children.get(l, []))]
                if depth is not None and len(kids):
                    kids = kids[[np.argmin(depth[kids])]]
                new[kids] = l
                moved[kids] = True
            elif par is not None and np.any(other == par):
                new[v] = par
                moved[v] = True
            elif len(other):
                new[v] = np.bincount(other).argmax()
        lab = new
    raise RuntimeError("synth_body: part labels did not converge to clean cuts")


@functools.lru_cache(maxsize=8)
def body_template(size: str, parts: int):
    V, F = body_mesh(size)
    lab, depth = raw_labels(V, parts, return_depth=True)
    lab = clean_labels(F, lab, len(V), PARTS10 if parts == 10 else PARTS6, depth=depth)
    for a in (V, F, lab):
        a.setflags(write=False)
    return V, F, lab


# ---------------------------------------------------------------- motions

EX, EY, EZ = np.eye(3)


def _fwd_axis(b):
    """Axis whose positive rotation swings bone b's rest direction towards +z (forward)."""
    ax = np.cross(BONE_DIRS[b], EZ)
    return ax / np.linalg.norm(ax)


def soft_cap_scale(theta, knee, top):
    """Factor c/θ that maps an angle θ ≥ 0 to its soft cap c: θ ≤ knee unchanged, above it
    c = knee + (top − knee)·tanh((θ − knee)/(top − knee)) (C¹, increasing, < top)."""
    if theta <= knee:
        return 1.0
    w = top - knee
    return (knee + w * np.tanh((theta - knee) / w)) / theta


# Soft limit (knee, top) in radians of a sequence's peak shoulder rotation (72°, 83° from the
# A-pose; the stance drift adds a few degrees). LBS folds the armpit past ≈ 1.5 rad even with wide
# weights: jumping_jacks raised the arms by 1.5·amp ≤ 1.73 rad, punching swung them forward by
# ≈ 1.31·amp ≤ 1.5 rad. The cap scales that shoulder motion of the sequence as a whole (its timing
# is kept); amp ≤ 0.83 (jumping_jacks) / 0.95 (punching) is unchanged, other motions stay < 1.25.
SHOULDER_CAP = (1.25, 1.45)


def motion_pose(name, t, cycles, amp):
    """Local joint rotation vectors (J,3), hop height (m) and root offset (3,) at phase t ∈ [0,1].

    Every motion starts and ends at the rest pose (t = 0, 1) and is symmetric under t → 1 − t, so
    callers pass a warped phase (``BodyModel``: u = t**γ per sequence) to make it non-palindromic.
    """
    env = np.sin(np.pi * t) ** 2
    ph = 2 * np.pi * cycles * t
    S = np.sin(ph)
    C1 = 0.5 * (1 - np.cos(ph))
    C2 = 0.5 * (1 + np.cos(ph))
    r = np.zeros((len(J_REST), 3))
    hop = 0.0
    off = np.zeros(3)
    a = amp * env
    shL, elL, wrL, shR, elR, wrR = 5, 6, 7, 8, 9, 10
    hpL, knL, anL, hpR, knR, anR = 11, 12, 13, 14, 15, 16

    def arm(sh, el, s, fwd=0.0, up=0.0, elbow=0.0):
        r[sh] += fwd * _fwd_axis(sh) + up * s * EZ
        r[el] += elbow * _fwd_axis(el)

    def leg(hp, kn, an, s, flex=0.0, knee=0.0, out=0.0):
        r[hp] += -flex * EX + out * s * EZ
        r[kn] += knee * EX
        r[an] += -(knee - flex) * EX  # keep the foot level

    if name == "jumping_jacks":
        k = 1.5 * soft_cap_scale(1.5 * amp, *SHOULDER_CAP)  # peak raise 1.5·amp, capped
        arm(shL, elL, 1, up=k * a * C1)
        arm(shR, elR, -1, up=k * a * C1)
        leg(hpL, knL, anL, 1, out=0.22 * a * C1)
        leg(hpR, knR, anR, -1, out=0.22 * a * C1)
        hop = 0.05 * a * np.sin(ph) ** 2
    elif name == "knee_bends":
        for (hp, kn, an, s) in ((hpL, knL, anL, 1), (hpR, knR, anR, -1)):
            leg(hp, kn, an, s, flex=1.0 * a * C1, knee=1.7 * a * C1)
        r[1] += 0.35 * a * C1 * EX
        arm(shL, elL, 1, fwd=0.9 * a * C1)
        arm(shR, elR, -1, fwd=0.9 * a * C1)
    elif name == "punching":
        k = soft_cap_scale(np.hypot(1.3, 0.15) * amp, *SHOULDER_CAP)  # peak: full extension (fwd ⟂ up)
        arm(shL, elL, 1, fwd=k * a * (0.4 + 0.9 * C1), up=-0.15 * k * a * C1, elbow=a * 1.1 * (1 - C1))
        arm(shR, elR, -1, fwd=k * a * (0.4 + 0.9 * C2), up=-0.15 * k * a * C2, elbow=a * 1.1 * (1 - C2))
        r[2] += 0.3 * a * (C2 - C1) * EY
    elif name == "running_on_spot":
        leg(hpL, knL, anL, 1, flex=1.0 * a * C1, knee=1.6 * a * C1)
        leg(hpR, knR, anR, -1, flex=1.0 * a * C2, knee=1.6 * a * C2)
        arm(shL, elL, 1, fwd=0.6 * a * (C2 - C1), elbow=1.3 * a)
        arm(shR, elR, -1, fwd=0.6 * a * (C1 - C2), elbow=1.3 * a)
        hop = 0.02 * a * np.sin(ph) ** 2
    elif name == "hip_sway":
        off = np.array([0.05 * a * S, 0.0, 0.0])
        r[0] += 0.12 * a * S * EZ
        r[1] -= 0.12 * a * S * EZ
        r[hpL] -= 0.12 * a * S * EZ
        r[hpR] -= 0.12 * a * S * EZ
        arm(shL, elL, 1, up=0.3 * a)
        arm(shR, elR, -1, up=0.3 * a)
    elif name == "arm_swing":
        arm(shL, elL, 1, fwd=0.8 * a * S, elbow=0.35 * a)
        arm(shR, elR, -1, fwd=-0.8 * a * S, elbow=0.35 * a)
    elif name == "chicken_wings":
        arm(shL, elL, 1, fwd=-0.2 * a, up=0.7 * a * C1, elbow=2.0 * a)
        arm(shR, elR, -1, fwd=-0.2 * a, up=0.7 * a * C1, elbow=2.0 * a)
    elif name == "one_leg_jump":
        leg(hpL, knL, anL, 1, flex=0.4 * a, knee=1.3 * a)
        arm(shL, elL, 1, up=0.4 * a)
        arm(shR, elR, -1, up=0.4 * a)
        hop = 0.07 * a * np.sin(ph) ** 2
    elif name == "shake_arms":
        S3 = np.sin(3 * ph)
        arm(shL, elL, 1, up=0.35 * a * S3 + 0.3 * a, elbow=0.4 * a * (1 + S3) / 2)
        arm(shR, elR, -1, up=-0.35 * a * S3 + 0.3 * a, elbow=0.4 * a * (1 - S3) / 2)
        r[wrL] += 0.5 * a * S3 * _fwd_axis(wrL)
        r[wrR] -= 0.5 * a * S3 * _fwd_axis(wrR)
    elif name == "light_hopping":
        for (hp, kn, an, s) in ((hpL, knL, anL, 1), (hpR, knR, anR, -1)):
            leg(hp, kn, an, s, flex=0.15 * a * C1, knee=0.3 * a * C1)
        hop = 0.035 * a * np.sin(2 * ph) ** 2
    elif name == "shake_shoulders":
        arm(shL, elL, 1, up=0.3 * a * S, elbow=0.3 * a)
        arm(shR, elR, -1, up=-0.3 * a * S, elbow=0.3 * a)
        r[2] += 0.08 * a * S * EZ
    elif name == "twist":
        r[1] += 0.35 * a * S * EY
        r[2] += 0.35 * a * S * EY
        r[4] -= 0.3 * a * S * EY
        arm(shL, elL, 1, up=0.5 * a)
        arm(shR, elR, -1, up=0.5 * a)
    elif name == "head_nod":
        r[3] += 0.35 * a * S * EX
        r[4] += 0.5 * a * np.sin(0.5 * ph) * EY
        r[1] += 0.15 * a * EX
    else:  # pragma: no cover - names come from MOTIONS
        raise ValueError(name)
    return r, hop, off


# Per-sequence time warp and stance drift. A motion alone is palindromic (frame i == frame n−1−i)
# and returns to the exact rest pose at both ends, so every sequence of a subject would share its
# first / last frame. The phase is warped, u = t**γ (γ ∈ TIME_WARP: slower onset, faster release),
# and a slow stance drift is added to every motion: static joint rotations interpolated linearly
# (in t) from a start stance to an end stance. Each drift angle starts anywhere in ±amp and moves
# by 0.5–1 × amp (sign random, reflected to stay within ±amp), so a sequence's first and last
# frames always differ. Amplitudes are a few degrees (a subject never stands exactly the same way
# twice); the ankles undo the hip drift, so the feet stay flat on the ground.
TIME_WARP = (1.15, 1.4)
STANCE_JOINTS = np.array([1, 2, 3, 4, 5, 8, 11, 14])  # spine, chest, neck, head, shoulders, hips
STANCE_AMP = np.radians([2.5, 2.0, 3.0, 4.0, 4.0, 4.0, 2.5, 2.5])  # per joint, per axis


def draw_stance(rng, n_seq):
    """(n_seq, 2, len(STANCE_JOINTS), 3) start / end stance rotation vectors (radians)."""
    shape = (n_seq, len(STANCE_JOINTS), 3)
    start = rng.uniform(-1.0, 1.0, shape)
    step = rng.uniform(0.5, 1.0, shape) * rng.choice([-1.0, 1.0], shape)
    step = np.where(np.abs(start + step) > 1.0, -step, step)  # reflected end stays within ±1
    return np.stack([start, start + step], axis=1) * STANCE_AMP[None, None, :, None]


def stance_pose(stance, t):
    """Local joint rotation vectors (J,3) of a stance drift (2, len(STANCE_JOINTS), 3) at time t."""
    r = np.zeros((len(J_REST), 3))
    r[STANCE_JOINTS] = (1.0 - t) * stance[0] + t * stance[1]
    for hp, an in ((11, 13), (14, 16)):  # no knee drift: R(d) R(−d) = I keeps the foot level
        r[an] -= r[hp]
    return r


class BodyModel:
    """Subject shape + LBS posing of the body template; see the module docstring."""

    def __init__(self, V, F, subjects, seq_subject, seq_motion, seq_len, seq_amp, seq_cycles,
                 seq_gamma=None, seq_stance=None):
        self.V, self.F = V, F
        self.subjects = subjects
        self.seq_subject, self.seq_motion, self.seq_len = seq_subject, seq_motion, seq_len
        self.seq_amp, self.seq_cycles = seq_amp, seq_cycles
        n_seq = len(seq_len)
        self.seq_gamma = np.ones(n_seq) if seq_gamma is None else seq_gamma
        self.seq_stance = np.zeros((n_seq, 2, len(STANCE_JOINTS), 3)) if seq_stance is None else seq_stance
        self._subject_cache = {}
        self._vertex_query = self.prepare_points(V, None)
        self.frame_sequence = self.frame_index = None

    def prepare_points(self, P, face_ids):
        return {"P": P, "W": skin_weights(P)}

    def subject_shape(self, k):
        """Per-bone linear maps L (J,3,3) and subject rest joints Js (J,3) of subject k."""
        if k in self._subject_cache:
            return self._subject_cache[k]
        sub = self.subjects[k]
        groups = {0: "torso", 1: "torso", 2: "torso", 3: "torso", 4: "head",
                  5: "arm", 6: "arm", 7: "arm", 8: "arm", 9: "arm", 10: "arm",
                  11: "leg", 12: "leg", 13: "leg", 14: "leg", 15: "leg", 16: "leg"}
        L = np.empty((len(J_REST), 3, 3))
        for b in range(len(J_REST)):
            g = groups[b]
            a = BONE_DIRS[b]
            aa = np.outer(a, a)
            if g == "head":
                L[b] = sub["height"] * sub["head"] * np.eye(3)
            else:
                L[b] = sub["height"] * (sub[f"len_{g}"] * aa + sub[f"girth_{g}"] * (np.eye(3) - aa))
        Js = np.empty_like(J_REST)
        Js[0] = J_REST[0]
        for b in range(1, len(J_REST)):
            p = PARENTS[b]
            Js[b] = Js[p] + L[p] @ (J_REST[b] - J_REST[p])
        self._subject_cache[k] = (L, Js)
        return L, Js

    def bone_transforms(self, i):
        """Per-bone affine maps rest → posed: (A (J,3,3), t (J,3)) for frame i."""
        s = int(self.frame_sequence[i])
        t = self.frame_index[i] / max(self.seq_len[s] - 1, 1)
        L, Js = self.subject_shape(int(self.seq_subject[s]))
        u = t ** self.seq_gamma[s]  # monotone warp of the motion phase (non-palindromic)
        rot, hop, off = motion_pose(MOTIONS[int(self.seq_motion[s])], u, self.seq_cycles[s], self.seq_amp[s])
        rot = rot + stance_pose(self.seq_stance[s], t)
        n = len(J_REST)
        Rg = np.empty((n, 3, 3))
        X = np.empty((n, 3))
        for b in range(n):
            R = rotation_matrix(rot[b])
            p = PARENTS[b]
            if p < 0:
                Rg[b], X[b] = R, Js[b] + off
            else:
                Rg[b] = Rg[p] @ R
                X[b] = X[p] + Rg[p] @ (Js[b] - Js[p])
        A = Rg @ L
        tr = X - np.einsum("bij,bj->bi", A, J_REST)
        # ground contact: lowest sole reference point at rest sole height (+ hop)
        soles = []
        for an, s_ in ((13, 1), (16, -1)):
            for q in (HEEL[s_], TOE[s_]):
                soles.append(A[an] @ (q - np.array([0.0, 0.042 if q is HEEL[s_] else 0.032, 0.0])) + tr[an])
        lift = SOLE_Y - min(p_[1] for p_ in soles) + hop
        tr[:, 1] += lift
        return A, tr

    def deform_vertices(self, i):
        return self.deform(self._vertex_query, i)

    def deform(self, q, i):
        A, tr = self.bone_transforms(i)
        W, P = q["W"], q["P"]
        M = np.concatenate([A.reshape(len(A), 9), tr], axis=1)  # (J, 12)
        WM = np.einsum("nj,jk->nk", W, M)  # (n, 12); einsum, not BLAS: small GEMMs thrash threads
        return np.einsum("nij,nj->ni", WM[:, :9].reshape(-1, 3, 3), P) + WM[:, 9:]


def make_body(size: str, seed: int, parts: int = 6) -> SyntheticDataset:
    """synth_body at ``size`` from ``seed`` with 6 or 10 labelled parts."""
    V, F, lab = body_template(size, parts)
    cfg = SEQUENCE_SIZES[size]
    rng = np.random.default_rng([seed, 6890])
    n_sub, n_mot = cfg["subjects"], cfg["motions"]
    subjects = []
    for _ in range(n_sub):
        subjects.append({
            "height": rng.uniform(0.92, 1.08), "head": rng.uniform(0.95, 1.05),
            "len_torso": rng.uniform(0.94, 1.06), "len_arm": rng.uniform(0.93, 1.07), "len_leg": rng.uniform(0.93, 1.07),
            "girth_torso": rng.uniform(0.85, 1.25), "girth_arm": rng.uniform(0.85, 1.2), "girth_leg": rng.uniform(0.85, 1.2),
        })
    seq_subject = np.repeat(np.arange(n_sub), n_mot)
    seq_motion = np.tile(np.arange(n_mot), n_sub)
    n_seq = n_sub * n_mot
    lo, hi = cfg["frames"]
    seq_len = rng.integers(lo, hi + 1, n_seq).astype(np.int64)
    seq_amp = rng.uniform(0.8, 1.15, n_seq)
    seq_cycles = np.maximum(1, np.round(seq_len / 75.0)).astype(np.float64)
    # drawn after all the above, so the other per-sequence parameters keep their values
    seq_gamma = rng.uniform(*TIME_WARP, n_seq)
    seq_stance = draw_stance(rng, n_seq)
    frame_sequence, frame_index = sequence_layout(seq_len)
    model = BodyModel(V, F, subjects, seq_subject, seq_motion, seq_len, seq_amp, seq_cycles,
                      seq_gamma, seq_stance)
    model.frame_sequence, model.frame_index = frame_sequence, frame_index
    names = [f"subject{int(k):02d}/{MOTIONS[int(m)]}" for k, m in zip(seq_subject, seq_motion)]
    part_names = PARTS10 if parts == 10 else PARTS6
    params = {
        "name": "synth_body", "size": size, "seed": int(seed), "generator_version": GENERATOR_VERSION,
        "parts": int(parts), "subjects": n_sub, "motions": MOTIONS[:n_mot], "sequences": n_seq,
        "frames": int(seq_len.sum()), "frames_per_sequence": [int(lo), int(hi)],
        "template_vertices": int(len(V)), "template_faces": int(len(F)),
        "part_vertices": [int((lab == j).sum()) for j in range(len(part_names))],
        "template_sha256": sha256_arrays(V, F, lab),  # detects a template that regenerates differently
    }
    return SyntheticDataset(
        name="synth_body", template_V=V, F=F, labels=np.asarray(lab), part_names=list(part_names),
        sequence_names=names, frame_sequence=frame_sequence, frame_index=frame_index,
        params=params, model=model,
    )
