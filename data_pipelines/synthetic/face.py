"""synth_face: a procedural COMA-like face dataset (SPEC §2.1).

Template (FLAME/COMA-like topology: COMA has 5,023 vertices = 3,931 head + 2 × 546 eyeballs, three
connected components): a head surface (face + scalp + neck) that is a sphere with two holes (a
mouth slit and a neck opening, so χ = 0, genus 0) and two closed eyeballs (χ = 2). The head is a
Delaunay triangulation of points on a parameter sphere (denser towards the face, sparser on the
scalp: a Möbius dilation of a Fibonacci point set), done in the stereographic chart from the neck
pole (stereographic projection preserves circles, so this is the spherical Delaunay triangulation),
then mapped to 3D by an analytic head shape (ellipsoid + smooth nose, brows, sockets, cheeks, lips,
chin, ears; neck stretched along a tilted axis). Metres, y up, z forward (the face looks along +z),
+x is the subject's left.

Variation: identities (symmetric random low-frequency Fourier offsets ≈ 5–10 mm + a small scale),
expressions (localised Gaussian displacement fields, a jaw rotation about a hinge with smooth
weight falloff, eyeball gaze rotation) with an intensity that rises and falls smoothly (and
asymmetrically) over each sequence, plus a slow per-sequence gaze / jaw drift, so the neutral
first and last frames differ. All fields are functions of the rest position (eyes: rigid per
component), so the model can be evaluated at any template surface point.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import ConvexHull, Delaunay

from data_pipelines.mesh_io import sha256_arrays
from data_pipelines.synthetic import (
    GENERATOR_VERSION,
    SyntheticDataset,
    fibonacci_sphere,
    rotation_matrix,
    sequence_layout,
    smoothstep,
)

# Template resolution per size: head vertices (incl. rings), eye vertices, mouth / neck ring counts.
TEMPLATE_SIZES = {
    "tiny": dict(head=420, eye=60, mouth=18, neck=22, lip=3),
    "small": dict(head=1000, eye=150, mouth=26, neck=34, lip=4),
    "full": dict(head=3931, eye=546, mouth=48, neck=64, lip=6),  # COMA: 3,931 + 2 × 546 = 5,023
}  # lip: rings of mouth-ring size across the inward lip roll (the roll is resolved at every size)
# Sequences per size: identities, expressions, frames per sequence [lo, hi].
SEQUENCE_SIZES = {
    "tiny": dict(identities=3, expressions=4, frames=(14, 16)),       # ≤ 192 meshes
    "small": dict(identities=6, expressions=6, frames=(24, 32)),      # ≈ 1,000 meshes
    "full": dict(identities=12, expressions=12, frames=(110, 170)),   # ≈ 20k meshes (COMA 20,466)
}

# Head shape (metres): ellipsoid semi-axes; face width ≈ 2·AX plus cheeks.
AX, AY, AZ = 0.083, 0.115, 0.098
NECK_AXIS = np.array([0.0, -0.944, -0.33]) / np.linalg.norm([0.0, -0.944, -0.33])
NECK_COS = np.cos(np.radians(40.0))  # neck opening: directions within 40° of the neck pole
MOUTH_DIR = np.array([0.0, -0.42, 0.907]) / np.linalg.norm([0.0, -0.42, 0.907])
MOUTH_A, MOUTH_B = 0.30, 0.045  # gnomonic half-width / half-height of the slit on the parameter sphere
# Lips roll inward into the mouth (COMA's mouth loop: 32 vertices, ≈ 52 × 19 × 10 mm, far from
# planar): the band of parameter offsets 0..LIP_ZONE outside the slit ellipse is rolled about an
# axis behind the lip, by LIP_ROLL (radians) with radius LIP_RADIUS (metres); (middle of the
# lips, mouth corners). The roll tightens towards the corners, where the upper and lower lips meet.
LIP_ZONE = 0.07
LIP_ROLL = (1.0 * np.pi, 0.5 * np.pi)
LIP_RADIUS = (0.0055, 0.0025)
# Neck opening: a saddle (sides lower than front and back) that flares towards the shoulders,
# like COMA's (30 vertices, ≈ 207 × 47 × 131 mm): flare per perpendicular axis (x, front/back)
# and saddle amplitude (metres), blended in over the last part of the neck.
NECK_FLARE = (1.45, 0.48)
NECK_SADDLE = 0.010
FRONT_DIR = np.array([0.0, -0.1, 1.0]) / np.linalg.norm([0.0, -0.1, 1.0])
DENSITY_DILATION = 1.55  # Möbius dilation towards the face: density ratio front/back ≈ λ⁴
CHIN_FADE_DIR = np.array([0.0, -1.0, -1.0]) / np.sqrt(2.0)
EYE_RADIUS = 0.0125  # human eyeball ≈ 24 mm diameter
EYE_DIRS = [np.array([s * 0.30, 0.18, 0.935]) for s in (1.0, -1.0)]  # left (+x), right

EXPRESSIONS = [
    "mouth_open", "high_smile", "eyebrow", "mouth_side", "bareteeth", "cheeks_in",
    "lips_back", "lips_up", "mouth_down", "mouth_extreme", "mouth_middle", "mouth_up",
]  # COMA's 12 expression names (peers §1.1); smaller sizes take a prefix


def _normalize(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _tangent_frame(c):
    """Orthonormal (e_right, e_up) tangent to the unit sphere at direction c."""
    e1 = np.array([1.0, 0.0, 0.0])
    e1 = _normalize(e1 - (e1 @ c) * c)
    e2 = np.cross(c, e1)
    return e1, e2


def _mouth_coords(u):
    """Gnomonic coordinates of directions u around the mouth centre (s1 across, s2 up)."""
    e1, e2 = _tangent_frame(MOUTH_DIR)
    d = u @ MOUTH_DIR
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = np.where(d > 1e-6, (u @ e1) / d, np.inf)
        s2 = np.where(d > 1e-6, (u @ e2) / d, np.inf)
    return s1, s2


def _gauss2(x, y, cx, cy, sx, sy):
    return np.exp(-(((x - cx) / sx) ** 2) - ((y - cy) / sy) ** 2)


def head_shape(u: np.ndarray) -> np.ndarray:
    """Analytic head surface: unit parameter directions (n,3) → 3D points (n,3), metres."""
    u = _normalize(u)
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    front = smoothstep((z + 0.1) / 0.5)
    ax = np.abs(x)
    h = front * np.exp(-((x / 0.075) ** 2)) * (
        0.021 * np.exp(-(((y + 0.12) / 0.075) ** 2)) + 0.010 * np.exp(-(((y - 0.05) / 0.11) ** 2))
    )  # nose: tip + bridge
    h = h - 0.008 * front * _gauss2(ax, y, 0.30, 0.18, 0.11, 0.09)  # eye sockets
    h = h + 0.005 * front * _gauss2(ax, y, 0.30, 0.32, 0.18, 0.05)  # brow ridges
    h = h + 0.007 * front * _gauss2(ax, y, 0.45, -0.20, 0.16, 0.16)  # cheeks
    h = h + 0.007 * front * _gauss2(x, y, 0.0, -0.43, 0.24, 0.09)  # lips
    h = h + 0.008 * front * _gauss2(x, y, 0.0, -0.70, 0.16, 0.10)  # chin
    ear = np.exp(-((ax - 0.98) ** 2 + (y - 0.08) ** 2 / 2.0 + (z + 0.15) ** 2) / (2 * 0.09**2))
    h = h + 0.014 * ear  # ears (smooth lumps)
    E = np.stack([AX * x, AY * y, AZ * z], axis=1)
    n = _normalize(np.stack([x / AX, y / AY, z / AZ], axis=1))
    P = E + h[:, None] * n
    # Neck: stretch along a backward-tilted axis near the neck pole.
    v = u @ NECK_AXIS
    s = smoothstep((v - 0.40) / 0.45)
    along = P @ NECK_AXIS
    perp = P - along[:, None] * NECK_AXIS
    # flare and saddle near the opening (v → NECK_COS); the saddle lowers the sides (cos 2φ = 1)
    f = smoothstep((v - 0.60) / (NECK_COS - 0.60)) ** 2
    ex = np.array([1.0, 0.0, 0.0])
    ez = np.cross(NECK_AXIS, ex)
    px, pz = perp @ ex, perp @ ez
    c2 = (px**2 - pz**2) / np.maximum(px**2 + pz**2, 1e-30)
    shrink = 1.0 - 0.28 * s
    perp = (shrink * (1.0 + NECK_FLARE[0] * f) * px)[:, None] * ex + (shrink * (1.0 + NECK_FLARE[1] * f) * pz)[:, None] * ez
    P = perp + (along + 0.075 * s + NECK_SADDLE * f * c2)[:, None] * NECK_AXIS
    # Close the lips vertically: compress y around the mouth line (monotone since k < 1).
    ym = AY * MOUTH_DIR[1]
    k = 0.72 * np.exp(-((P[:, 0] / 0.045) ** 2)) * front
    dy = P[:, 1] - ym
    P[:, 1] = P[:, 1] - k * dy * np.exp(-((dy / 0.012) ** 2))
    return P


def _density_warp(u):
    """Möbius dilation of the sphere towards FRONT_DIR (conformal, keeps triangles well shaped)."""
    f = FRONT_DIR
    e1 = _normalize(np.cross([0.0, 1.0, 0.0], f))
    e2 = np.cross(f, e1)
    # stereographic from -f: w = tangential / (1 + u·f)
    d = 1.0 + u @ f
    w = np.stack([u @ e1, u @ e2], axis=1) / np.maximum(d, 1e-12)[:, None]
    w = w / DENSITY_DILATION
    r2 = (w**2).sum(1)
    out = (2 * w[:, :1] * e1 + 2 * w[:, 1:] * e2 + (1 - r2)[:, None] * f) / (1 + r2)[:, None]
    return out


def _ellipse_ring(n, a, b, offset=0.0):
    """n points on an ellipse (gnomonic mouth coords), equally spaced in arc length, + normal offset."""
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    pts = np.stack([a * np.cos(t), b * np.sin(t)], 1)
    seg = np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1)
    s = np.concatenate([[0], np.cumsum(seg)[:-1]])
    target = np.arange(n) * seg.sum() / n
    tt = np.interp(target, s, t)
    p = np.stack([a * np.cos(tt), b * np.sin(tt)], 1)
    nrm = _normalize(np.stack([np.cos(tt) / a, np.sin(tt) / b], 1))
    return p + offset * nrm


def _gnomonic_to_dir(s):
    e1, e2 = _tangent_frame(MOUTH_DIR)
    return _normalize(MOUTH_DIR + s[:, :1] * e1 + s[:, 1:2] * e2)


def _build_head(n_head, n_mouth, n_neck, n_lip):
    """Head parameter directions (n,3), faces and the lip rings: a sphere with a mouth slit and a neck hole.

    The mouth ring is followed by ``n_lip`` rings at parameter offsets LIP_ZONE·k/n_lip (k = 1..n_lip)
    along the slit ellipse's normals; ``lips`` (n_lip+1, n_mouth) are their vertex ids (row 0 = the
    mouth loop, row n_lip = where the roll starts), ``lip_t`` (n_mouth,) the ellipse angle of each column.
    """
    ring_m = _ellipse_ring(n_mouth, MOUTH_A, MOUTH_B)
    h_m = np.linalg.norm(ring_m[1] - ring_m[0])
    rings = [_ellipse_ring(n_mouth, MOUTH_A, MOUTH_B, LIP_ZONE * k / n_lip) for k in range(n_lip + 1)]
    u_mouth = _gnomonic_to_dir(np.concatenate(rings))
    zone = LIP_ZONE
    # neck ring: circle of directions at angle acos(NECK_COS) around NECK_AXIS
    ea = _normalize(np.cross(NECK_AXIS, [1.0, 0.0, 0.0]))
    eb = np.cross(NECK_AXIS, ea)
    t = 2 * np.pi * np.arange(n_neck) / n_neck
    sn = np.sqrt(1 - NECK_COS**2)
    u_neck = NECK_COS * NECK_AXIS + sn * (np.cos(t)[:, None] * ea + np.sin(t)[:, None] * eb)
    h_n = 2 * np.pi * sn / n_neck
    n_field = n_head - n_mouth * (n_lip + 1) - n_neck

    def field(n_total):
        u = _density_warp(fibonacci_sphere(n_total))
        s1, s2 = _mouth_coords(u)
        m = 0.65 * h_m
        keep = (s1 / (MOUTH_A + zone + m)) ** 2 + (s2 / (MOUTH_B + zone + m)) ** 2 > 1.0
        ang = np.arccos(np.clip(u @ NECK_AXIS, -1, 1))
        keep &= ang > np.arccos(NECK_COS) + 0.6 * h_n
        return u[keep]

    # choose the Fibonacci count so that exactly n_field points survive the exclusions
    n_total = n_field
    for _ in range(20):
        got = len(field(n_total))
        if got == n_field:
            break
        n_total = max(n_field, int(round(n_total * n_field / max(got, 1))) + (1 if got < n_field else -1))
    u_field = field(n_total)
    if len(u_field) > n_field:  # drop evenly spread extras (deterministic)
        drop = np.linspace(0, len(u_field) - 1, len(u_field) - n_field + 2)[1:-1].round().astype(int)
        u_field = np.delete(u_field, drop, axis=0)
    while len(u_field) < n_field:  # (rare) top up with evenly spread points from a denser set
        extra = field(n_total * 2)
        u_field = np.concatenate([u_field, extra[: n_field - len(u_field)]])
    U = np.concatenate([u_field, u_mouth, u_neck])
    # stereographic chart from the neck pole
    d = 1.0 - U @ NECK_AXIS
    W = np.stack([U @ ea, U @ eb], 1) / d[:, None]
    tri = Delaunay(W).simplices.astype(np.int64)
    cen = _normalize(U[tri].sum(1))
    s1, s2 = _mouth_coords(cen)
    inside = (s1 / MOUTH_A) ** 2 + (s2 / MOUTH_B) ** 2 < 1.0
    tri = tri[~inside]
    lips = n_field + np.arange((n_lip + 1) * n_mouth).reshape(n_lip + 1, n_mouth)
    return U, tri, lips, _ellipse_angles(n_mouth, MOUTH_A, MOUTH_B)


def _ellipse_angles(n, a, b):
    """Ellipse angles of the n arc-length-equispaced points of ``_ellipse_ring``."""
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    pts = np.stack([a * np.cos(t), b * np.sin(t)], 1)
    seg = np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1)
    s = np.concatenate([[0], np.cumsum(seg)[:-1]])
    return np.interp(np.arange(n) * seg.sum() / n, s, t)


def _roll_lips(P, U, lips, lip_t):
    """Roll the lip band inward (in place on P): each column of ``lips`` winds about an axis behind its
    roll start S (row -1) by an angle falling linearly from LIP_ROLL at the mouth loop to 0 at S.

    Point at roll angle ψ: S + r (sin ψ m + (cos ψ − 1) n), with n the surface normal at S and m the
    tangent direction from S towards the loop; r and the full angle shrink towards the mouth corners.
    """
    S = P[lips[-1]]
    eps = 1e-4
    e1, e2 = _tangent_frame(MOUTH_DIR)
    d1 = head_shape(_normalize(U[lips[-1]] + eps * e1)) - head_shape(_normalize(U[lips[-1]] - eps * e1))
    d2 = head_shape(_normalize(U[lips[-1]] + eps * e2)) - head_shape(_normalize(U[lips[-1]] - eps * e2))
    n = _normalize(np.cross(d1, d2))
    n = n * np.sign((n @ MOUTH_DIR))[:, None]            # outward (the face looks along MOUTH_DIR)
    m = P[lips[0]] - S
    m = _normalize(m - (m * n).sum(1, keepdims=True) * n)
    mid = np.sin(lip_t) ** 2                              # 1 mid-lip, 0 at the corners
    roll = LIP_ROLL[1] + (LIP_ROLL[0] - LIP_ROLL[1]) * mid
    r = LIP_RADIUS[1] + (LIP_RADIUS[0] - LIP_RADIUS[1]) * mid
    k = len(lips) - 1
    for j in range(k):
        psi = roll * (1.0 - j / k)
        P[lips[j]] = S + r[:, None] * (np.sin(psi)[:, None] * m + (np.cos(psi) - 1.0)[:, None] * n)
    return P


def _eye_mesh(n):
    """Closed eyeball: convex hull of a Fibonacci sphere (pole = pupil along +z), outward faces."""
    u = fibonacci_sphere(n)
    u = u[:, [0, 1, 2]]
    F = ConvexHull(u).simplices.astype(np.int64)
    return u, _orient_outward(u, F, np.zeros(3))


def _orient_outward(V, F, centre):
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = (nrm * (V[F].mean(1) - centre)).sum(1) < 0
    F = F.copy()
    F[flip] = F[flip][:, [0, 2, 1]]
    return F


def _signed_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@functools.lru_cache(maxsize=4)
def face_template(size: str):
    """(V, F, component, landmarks) of the synth_face template at ``size`` (deterministic)."""
    cfg = TEMPLATE_SIZES[size]
    U, Fh, lips, lip_t = _build_head(cfg["head"], cfg["mouth"], cfg["neck"], cfg["lip"])
    Vh = _roll_lips(head_shape(U), U, lips, lip_t)
    # consistent winding from the chart; make it outward (positive volume as seen from inside)
    centre = Vh.mean(0)
    if _signed_volume(Vh - centre, Fh) < 0:
        Fh = Fh[:, [0, 2, 1]]
    eye_u, eye_F = _eye_mesh(cfg["eye"])
    V_list, F_list, comp = [Vh], [Fh], [np.zeros(len(Vh), np.int64)]
    offset = len(Vh)
    eye_centres = []
    for k, d in enumerate(EYE_DIRS):
        surf = head_shape(d[None])[0]
        c = surf - np.array([0.0, 0.0, EYE_RADIUS - 0.0055])
        eye_centres.append(c)
        V_list.append(c + EYE_RADIUS * eye_u)
        F_list.append(eye_F + offset)
        comp.append(np.full(len(eye_u), k + 1, np.int64))
        offset += len(eye_u)
    V = np.ascontiguousarray(np.concatenate(V_list))
    F = np.ascontiguousarray(np.concatenate(F_list))
    comp = np.concatenate(comp)
    lm = _landmarks(np.array(eye_centres))
    for a in (V, F, comp):
        a.setflags(write=False)
    return V, F, comp, lm


def _landmarks(eye_centres):
    """Named 3D rest positions used to place expression fields (size-independent)."""
    e1, e2 = _tangent_frame(MOUTH_DIR)
    pts = {
        "mouth": MOUTH_DIR,
        "mouth_left": _normalize(MOUTH_DIR + MOUTH_A * e1),
        "mouth_right": _normalize(MOUTH_DIR - MOUTH_A * e1),
        "upper_lip": _normalize(MOUTH_DIR + 0.09 * e2),
        "lower_lip": _normalize(MOUTH_DIR - 0.09 * e2),
        "chin": _normalize([0.0, -0.70, 0.71]),
        "nose": _normalize([0.0, -0.12, 1.0]),
        "cheek_left": _normalize([0.45, -0.20, 0.87]),
        "cheek_right": _normalize([-0.45, -0.20, 0.87]),
        "brow_left": _normalize([0.30, 0.32, 0.90]),
        "brow_right": _normalize([-0.30, 0.32, 0.90]),
    }
    names = list(pts)
    P = head_shape(np.array([pts[k] for k in names]))
    lm = {k: P[i] for i, k in enumerate(names)}
    lm["eye_left"], lm["eye_right"] = eye_centres[0], eye_centres[1]
    lm["jaw_pivot"] = np.array([0.0, lm["mouth"][1] + 0.035, -0.015])
    lm["mouth_width"] = float(np.linalg.norm(lm["mouth_left"] - lm["mouth_right"]))
    return lm


# --------------------------------------------------------------------------- expressions

def _expression_defs(lm):
    """Expression type → (list of (centre, sigma, displacement), jaw angle rad, gaze pitch rad)."""
    L, R = lm["mouth_left"], lm["mouth_right"]
    up = np.array([0.0, 0.012, 0.0])
    d = {
        "mouth_open": ([(lm["lower_lip"], 0.015, [0, -0.002, 0.002])], 0.30, 0.0),
        "high_smile": ([(L, 0.015, [0.007, 0.010, -0.004]), (R, 0.015, [-0.007, 0.010, -0.004]),
                        (lm["cheek_left"], 0.02, [0.0, 0.006, 0.003]), (lm["cheek_right"], 0.02, [0.0, 0.006, 0.003])], 0.06, 0.0),
        "eyebrow": ([(lm["brow_left"], 0.022, [0.0, 0.010, 0.002]), (lm["brow_right"], 0.022, [0.0, 0.010, 0.002])], 0.0, 0.25),
        "mouth_side": ([(L, 0.02, [0.010, 0.002, 0.0]), (R, 0.02, [0.010, -0.002, 0.0]), (lm["mouth"], 0.015, [0.008, 0, 0])], 0.03, 0.0),
        "bareteeth": ([(lm["mouth"] + up, 0.014, [0.0, 0.005, 0.001]), (lm["mouth"] - up, 0.014, [0.0, -0.005, 0.001]),
                       (L, 0.015, [0.008, 0.0, -0.003]), (R, 0.015, [-0.008, 0.0, -0.003])], 0.08, 0.0),
        "cheeks_in": ([(lm["cheek_left"], 0.02, [-0.006, 0.0, -0.005]), (lm["cheek_right"], 0.02, [0.006, 0.0, -0.005]),
                       (lm["mouth"], 0.015, [0.0, 0.0, 0.006])], 0.04, 0.0),
        "lips_back": ([(L, 0.016, [0.006, 0.0, -0.008]), (R, 0.016, [-0.006, 0.0, -0.008]), (lm["mouth"], 0.014, [0.0, 0.0, -0.005])], 0.0, 0.0),
        "lips_up": ([(lm["mouth"] + up, 0.014, [0.0, 0.008, 0.003]), (lm["nose"], 0.015, [0.0, 0.003, 0.0])], 0.02, 0.0),
        "mouth_down": ([(L, 0.015, [0.0, -0.010, 0.0]), (R, 0.015, [0.0, -0.010, 0.0]), (lm["chin"], 0.02, [0.0, 0.004, 0.002])], 0.0, -0.1),
        "mouth_extreme": ([(L, 0.015, [0.006, 0.0, 0.0]), (R, 0.015, [-0.006, 0.0, 0.0]), (lm["mouth"], 0.015, [0.0, 0.0, 0.004])], 0.30, 0.1),
        "mouth_middle": ([(lm["mouth"], 0.015, [0.0, 0.0, 0.008]), (L, 0.015, [-0.006, 0, 0]), (R, 0.015, [0.006, 0, 0])], 0.15, 0.0),
        "mouth_up": ([(L, 0.015, [0.0, 0.008, 0.0]), (R, 0.015, [0.0, 0.008, 0.0]), (lm["mouth"] + up, 0.014, [0.0, 0.004, 0.0])], 0.0, 0.0),
    }
    # jaw angles × 0.64: larger openings fold the skin under the chin (no flipped face at any
    # sequence peak: tiny/small seeds 0-1, full seeds 0-7; also with the ≤ 1° jaw drift added)
    return [(d[k][0], 0.64 * d[k][1], d[k][2]) for k in EXPRESSIONS]


# Per-sequence time warp and neutral drift. sin²(πt) is symmetric under t → 1 − t and 0 at both
# ends, so a sequence would be palindromic and every sequence of an identity would share its
# neutral first / last frame. The expression / gaze phase is warped, u = t**γ (γ ∈ TIME_WARP:
# slower onset, faster release), and a small drift of gaze yaw, gaze pitch and jaw angle is
# interpolated linearly (in t) from a start to an end value: each starts anywhere in its range
# (centre ± half-width) and moves by 0.5–1 × the half-width (sign random, reflected to stay in the
# range), so first and last frames always differ. The jaw drift only opens (0–1°): a closing jaw
# would push the lips into each other; the peaks stay fold-free (see ``_expression_defs``).
TIME_WARP = (1.15, 1.4)
DRIFT_CENTRE = np.radians([0.0, 0.0, 0.5])  # gaze yaw, gaze pitch, jaw
DRIFT_HALF = np.radians([2.0, 1.5, 0.5])


def _draw_drift(rng, n_seq):
    """(n_seq, 2, 3) start / end (gaze yaw, gaze pitch, jaw) drift angles (radians)."""
    start = rng.uniform(-1.0, 1.0, (n_seq, 3))
    step = rng.uniform(0.5, 1.0, (n_seq, 3)) * rng.choice([-1.0, 1.0], (n_seq, 3))
    step = np.where(np.abs(start + step) > 1.0, -step, step)  # reflected end stays within ±1
    return DRIFT_CENTRE + np.stack([start, start + step], axis=1) * DRIFT_HALF


def _identity_field_params(rng, n_terms=10):
    omega = rng.normal(0.0, 1.0, (n_terms, 3)) * (2 * np.pi / 0.30)  # wavelengths ≈ 30 cm
    amp = rng.normal(0.0, 0.0032, (n_terms, 3))
    phase = rng.uniform(0.0, 2 * np.pi, n_terms)
    scale = rng.uniform(-0.04, 0.04, 3)  # per-axis relative scale (±4 % ≈ ±4 mm)
    return omega, amp, phase, scale


def _fourier(P, omega, amp, phase):
    return np.einsum("nk,kd->nd", np.sin(np.einsum("nd,kd->nk", P, omega) + phase), amp)


class FaceModel:
    """Deformation model of synth_face; see the module docstring."""

    def __init__(self, size, V, F, comp, lm, identities, seq_expr, seq_id, seq_len, seq_peak, seq_gaze,
                 seq_gamma=None, seq_drift=None):
        self.V, self.F, self.comp, self.lm = V, F, comp, lm
        self.face_comp = comp[F[:, 0]]
        self.identities = identities
        self.expr = _expression_defs(lm)
        self.seq_expr, self.seq_id, self.seq_len = seq_expr, seq_id, seq_len
        self.seq_peak, self.seq_gaze = seq_peak, seq_gaze
        n_seq = len(seq_len)
        self.seq_gamma = np.ones(n_seq) if seq_gamma is None else seq_gamma
        self.seq_drift = np.zeros((n_seq, 2, 3)) if seq_drift is None else seq_drift
        self.centre = np.array([0.0, 0.0, 0.0])
        self.eye_centres = np.array([lm["eye_left"], lm["eye_right"]])
        self._vertex_query = self.prepare_points(V, None, comp)
        self.frame_sequence = self.frame_index = None  # set by make_face

    # -- spatial (rest-position) quantities
    def identity_offset(self, P, k):
        omega, amp, phase, scale = self.identities[k]
        M = np.array([-1.0, 1.0, 1.0])  # mirror x: f_sym(p) = (f(p) + M f(Mp)) / 2 is left/right symmetric
        f = 0.5 * (_fourier(P, omega, amp, phase) + _fourier(P * M, omega, amp, phase) * M)
        return f + P * scale

    def jaw_weight(self, P):
        lm = self.lm
        ym = lm["mouth"][1]
        half = 0.5 * lm["mouth_width"]
        ax = np.sqrt(P[:, 0] ** 2 + 1e-8)
        width = 0.006 + 0.035 * smoothstep((ax - 0.8 * half) / 0.04)
        w = smoothstep((ym + 0.0005 - P[:, 1]) / width)
        w = w * smoothstep((P[:, 2] - lm["jaw_pivot"][2]) / 0.08)
        # fade out below/behind the chin along the down-back diagonal (a fade in y alone folds the
        # nearly horizontal skin under the chin when the jaw opens)
        w = w * (1.0 - smoothstep(((P - lm["chin"]) @ CHIN_FADE_DIR - 0.02) / 0.09))
        return w

    def prepare_points(self, P, face_ids, comp=None):
        """Rest-position fields at points P (component from face_ids or given per point)."""
        if comp is None:
            comp = self.face_comp[face_ids]
        head = comp == 0
        q = {"P": P, "comp": comp, "head": head}
        q["jaw"] = np.where(head, self.jaw_weight(P), 0.0)
        fields = []
        for centres, _, _ in self.expr:
            disp = np.zeros_like(P)
            for c, s, v in centres:
                g = np.exp(-((P - c) ** 2).sum(1) / (2 * s * s))
                disp += g[:, None] * np.asarray(v, dtype=np.float64)
            fields.append(np.where(head[:, None], disp, 0.0))
        q["expr"] = fields
        return q

    # -- per-frame deformation
    def deform_vertices(self, i):
        return self.deform(self._vertex_query, i)

    def deform(self, q, i):
        s = int(self.frame_sequence[i])
        t = self.frame_index[i] / max(self.seq_len[s] - 1, 1)
        drift_yaw, drift_pitch, drift_jaw = (1.0 - t) * self.seq_drift[s, 0] + t * self.seq_drift[s, 1]
        u = t ** self.seq_gamma[s]  # monotone warp of the expression / gaze phase (non-palindromic)
        intensity = self.seq_peak[s] * np.sin(np.pi * u) ** 2
        e, k = int(self.seq_expr[s]), int(self.seq_id[s])
        P, head = q["P"], q["head"]
        lm = self.lm
        cache = q.setdefault("identity", {})  # identity offsets are per-point constants: cache them
        if k not in cache:
            cache[k] = self.identity_offset(P, k)
        X = P + cache[k]
        X = X + intensity * q["expr"][e]
        jaw = self.expr[e][1] * intensity + drift_jaw
        if jaw:
            piv = lm["jaw_pivot"] + self.identity_offset(lm["jaw_pivot"][None], k)[0]
            R = rotation_matrix([jaw, 0.0, 0.0])  # +x rotation: chin moves down/back
            Y = (X - piv) @ R.T + piv
            X = X + q["jaw"][:, None] * (Y - X)
        # eyes: rigid gaze rotation about the rest centre, then follow the identity offset
        yaw_amp, yaw_cycles, pitch_bias = self.seq_gaze[s]
        yaw = yaw_amp * np.sin(2 * np.pi * yaw_cycles * u) * np.sin(np.pi * u) + drift_yaw
        pitch = self.expr[e][2] * intensity + pitch_bias * np.sin(np.pi * u) ** 2 + drift_pitch
        Rg = rotation_matrix([0.0, yaw, 0.0]) @ rotation_matrix([-pitch, 0.0, 0.0])
        for j in (1, 2):
            m = q["comp"] == j
            if m.any():
                c = self.eye_centres[j - 1]
                X[m] = (P[m] - c) @ Rg.T + c + self.identity_offset(c[None], k)[0]
        return X


def make_face(size: str, seed: int) -> SyntheticDataset:
    """synth_face at ``size`` from ``seed`` (template fixed per size; variation from the seed)."""
    V, F, comp, lm = face_template(size)
    cfg = SEQUENCE_SIZES[size]
    rng = np.random.default_rng([seed, 5023])
    n_id, n_ex = cfg["identities"], cfg["expressions"]
    identities = [_identity_field_params(rng) for _ in range(n_id)]
    seq_id = np.repeat(np.arange(n_id), n_ex)
    seq_expr = np.tile(np.arange(n_ex), n_id)
    n_seq = n_id * n_ex
    lo, hi = cfg["frames"]
    seq_len = rng.integers(lo, hi + 1, n_seq).astype(np.int64)
    seq_peak = rng.uniform(0.75, 1.25, n_seq)
    seq_gaze = np.stack([rng.uniform(0.0, 0.35, n_seq), rng.integers(1, 3, n_seq).astype(float),
                         rng.uniform(-0.1, 0.1, n_seq)], 1)
    # drawn after all the above, so the other per-sequence parameters keep their values
    seq_gamma = rng.uniform(*TIME_WARP, n_seq)
    seq_drift = _draw_drift(rng, n_seq)
    frame_sequence, frame_index = sequence_layout(seq_len)
    model = FaceModel(size, V, F, comp, lm, identities, seq_expr, seq_id, seq_len, seq_peak, seq_gaze,
                      seq_gamma, seq_drift)
    model.frame_sequence, model.frame_index = frame_sequence, frame_index
    names = [f"id{int(k):02d}/{EXPRESSIONS[int(e)]}" for k, e in zip(seq_id, seq_expr)]
    params = {
        "name": "synth_face", "size": size, "seed": int(seed), "generator_version": GENERATOR_VERSION,
        "parts": None, "identities": n_id, "expressions": EXPRESSIONS[:n_ex], "sequences": n_seq,
        "frames": int(seq_len.sum()), "frames_per_sequence": [int(lo), int(hi)],
        "template_vertices": int(len(V)), "template_faces": int(len(F)),
        "component_vertices": [int((comp == j).sum()) for j in range(3)],
        "template_sha256": sha256_arrays(V, F),  # detects a template that regenerates differently
    }
    return SyntheticDataset(
        name="synth_face", template_V=V, F=F, labels=None,
        part_names=["head", "left_eye", "right_eye"], sequence_names=names,
        frame_sequence=frame_sequence, frame_index=frame_index, params=params, model=model,
    )
