"""Spherical conformal map, centring and quality (data_pipelines.spherical, SPEC §3.3)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from data_pipelines.mesh_io import read_mesh
from data_pipelines.spherical import (capsule_mesh, choi_map, face_dets, map_quality, mobius_centre,
                                      spherical_map, theta_phi, _face_areas, _orient)


def ico(sub):
    m = trimesh.creation.icosphere(sub)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def bumpy(sub=3):
    """Asymmetric smooth blob (no ties in the big-triangle choice)."""
    V, F = ico(sub)
    r = 1 + 0.15 * np.sin(2 * V[:, 0] + 1) * np.cos(3 * V[:, 1]) + 0.1 * V[:, 2] ** 2
    return V * r[:, None] * np.array([1.0, 0.8, 1.3]), F


def check_map(V, F, S):
    assert S.dtype == np.float64 and S.shape == V.shape
    assert np.isfinite(S).all()
    assert np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    assert (face_dets(S, F) > 0).all()
    a, b, c = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
    assert (np.einsum("ij,ij->i", a, np.cross(b, c)) > 0).all()    # the naive determinant agrees


@pytest.mark.parametrize("sub", [1, 3])
@pytest.mark.parametrize("reverse", [False, True])
def test_icosphere(sub, reverse):
    V, F = ico(sub)
    if reverse:
        F = F[:, ::-1].copy()
    m = spherical_map(V, F)
    check_map(V, F, m.sphere)
    q = map_quality(V, F, m.sphere)
    assert q["flips"] == 0 and q["angle_error_mean"] < (1e-6 if sub == 1 else 0.1)
    assert q["centroid_norm"] < 1e-9
    assert abs(q["geodesic_area_fraction"] - 1.0) < 1e-9


def test_david_reference_values(shared_fixture, capsys):
    V, F = read_mesh(shared_fixture("david.ply"))
    m = spherical_map(V, F)
    check_map(V, F, m.sphere)
    q = map_quality(V, F, m.sphere)
    # Choi's own rule (most regular face) is the first candidate; every candidate is mapped and the
    # flip-free one with the lowest angle error is kept (here another big triangle: 7213)
    tried = [a for a in m.info["attempts"] if a["method"] == "choi"]
    assert tried[0]["big_face"] == 12763 and len(tried) == 6
    chosen = [a for a in m.info["attempts"] if a["chosen"]]
    assert len(chosen) == 1 and chosen[0]["big_face"] == m.info["big_face"] and m.method == "choi+centre"
    valid = [a["angle_error_mean"] for a in m.info["attempts"] if a["valid"] and a["centred"]]
    assert q["angle_error_mean"] == pytest.approx(min(valid), rel=1e-12)
    assert q["flips"] == 0 and q["angle_error_mean"] <= tried[0]["angle_error_mean"] <= 0.898 + 0.05
    assert q["centroid_norm"] < 1e-10
    raw = _orient(choi_map(V, F, 12763), F)
    q0 = map_quality(V, F, raw)
    assert q0["flips"] == 0 and abs(q0["angle_error_mean"] - 0.912) < 0.05
    with capsys.disabled():
        print(f"\n[spherical] david {len(V)} v: angle error {q0['angle_error_mean']:.4f} (Choi) / "
              f"{q['angle_error_mean']:.4f} deg (+centring), |log area| {q0['log_area_abs_mean']:.3f}/"
              f"{q['log_area_abs_mean']:.3f}, flips {q['flips']}, {m.seconds:.3f} s")


@pytest.mark.parametrize("lc", [0.5, 1.0, 2.0, 3.0])
def test_capsules_flip_free(lc, capsys):
    V, F = capsule_mesh(lc, 24)
    m = spherical_map(V, F)
    check_map(V, F, m.sphere)
    q = map_quality(V, F, m.sphere)
    assert q["flips"] == 0 and q["centroid_norm"] < 1e-8
    with capsys.disabled():
        print(f"\n[spherical] capsule L/c {lc}: {len(V)} v, {m.method}, angle {q['angle_error_mean']:.2f} deg, "
              f"min rel area {q['min_relative_area']:.1e}, {m.seconds:.3f} s")


def test_reversed_orientation_is_mirror():
    V, F = bumpy(3)
    q1 = map_quality(V, F, spherical_map(V, F).sphere)
    Fr = F[:, [0, 2, 1]].copy()
    m = spherical_map(V, Fr)
    check_map(V, Fr, m.sphere)
    q2 = map_quality(V, Fr, m.sphere)
    assert abs(q1["angle_error_mean"] - q2["angle_error_mean"]) < 1e-6


def test_rigid_motion_and_scale_invariance():
    V, F = bumpy(3)
    keys = ["flips", "angle_error_mean", "angle_error_median", "angle_error_p99", "log_area_std",
            "min_relative_area", "flipped_area_fraction"]
    base = map_quality(V, F, spherical_map(V, F, method="choi").sphere)
    rng = np.random.default_rng(1)
    for _ in range(2):
        R = Rotation.random(random_state=rng).as_matrix()
        W = 3.7 * rng.uniform(0.1, 10) * V @ R.T + rng.normal(size=3) * 5
        q = map_quality(W, F, spherical_map(W, F, method="choi").sphere)
        for k in keys:
            assert q[k] == pytest.approx(base[k], rel=1e-5, abs=1e-7), k


def test_mobius_centre_and_theta_phi():
    V, F = bumpy(2)
    S = _orient(choi_map(V, F, 0), F)
    Sc, info = mobius_centre(S, F, _face_areas(V, F))
    assert info["centroid_norm"] < 1e-10
    assert np.allclose(np.linalg.norm(Sc, axis=1), 1)
    assert (face_dets(Sc, F) > 0).all()
    tp = theta_phi(np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0]]))
    assert np.allclose(tp[:, 0], [0, 1, 0.5, 0.5, 0.5])
    assert np.allclose(tp[2:, 1], [0.5, 0.75, 1.0])
    tp = theta_phi(Sc)
    assert tp.shape == (len(V), 2) and tp.min() >= 0 and tp.max() <= 1


def test_quality_identity_and_flip_count():
    V, F = ico(2)
    q = map_quality(V, F, V / np.linalg.norm(V, axis=1, keepdims=True))
    assert q["flips"] == 0 and q["angle_error_mean"] < 1e-9 and q["log_area_std"] < 1e-9
    S = V.copy()
    S[F[0, 0]] = -S[F[0, 0]]            # drag one vertex to the antipode: its faces flip
    q = map_quality(V, F, S)
    assert q["flips"] > 0 and q["flipped_area_fraction"] > 0


def test_choi_map_survives_a_singular_beltrami_system():
    """On a limb-like part (icosphere stretched 20× along z, one end cut, filled) the north step folds
    faces, |μ| ≥ 1 there makes the south step's stiffness indefinite and its factorisation singular:
    choi_map falls back (next fixed fraction, else the north-step map) instead of raising."""
    import trimesh

    from data_pipelines import spherical as S
    from data_pipelines.holes import fill_holes

    m = trimesh.creation.icosphere(4)
    V = np.asarray(m.vertices, dtype=np.float64).copy()
    F = np.asarray(m.faces, dtype=np.int64)
    keep_v = V[:, 2] <= 0.8
    keep_f = keep_v[F].all(1)
    ids = np.cumsum(keep_v) - 1
    V, F = V[keep_v] * np.array([1.0, 1.0, 20.0]), ids[F[keep_f]]
    Vc, Fc = fill_holes(V, F)
    L = S.intrinsic_delaunay_laplacian(Vc, Fc)
    for f in S.big_triangle_candidates(Vc, Fc)[:3]:
        with np.errstate(all="ignore"):
            X = S.choi_map(Vc, Fc, f, L)
        assert X.shape == Vc.shape
