"""The error metric (SPEC §6): known displacements, de-normalisation, dense points, seed CIs."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bench_helpers import tiny_data
from benchmarks import metrics as M


def test_known_displacement_gives_known_mm_error():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((5, 40, 3))
    d = rng.standard_normal((5, 40, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    shift_m = np.array([0.001, 0.0025, 0.0, 0.01, 0.0005])  # 1 mm, 2.5 mm, 0, 10 mm, 0.5 mm
    per = M.l2_mm_per_mesh(X + d * shift_m[:, None, None], X)
    np.testing.assert_allclose(per, shift_m * 1000, rtol=1e-12, atol=1e-12)
    s = M.summarize_l2(per)
    assert s["l2_mm_mean"] == pytest.approx(np.mean(shift_m) * 1000)
    assert s["l2_mm_median"] == pytest.approx(1.0)
    assert s["l2_mm_std"] == pytest.approx(np.std(shift_m * 1000))
    assert s["l2_mm_per_mesh"] == pytest.approx(list(shift_m * 1000))


def test_mean_is_over_vertices_not_coordinates():
    X = np.zeros((1, 2, 3))
    P = X.copy()
    P[0, 0] = [0.003, 0.004, 0.0]   # 5 mm at vertex 0, exact at vertex 1
    assert M.l2_mm_per_mesh(P, X)[0] == pytest.approx(2.5)
    assert M.l2_mm_per_mesh(torch.as_tensor(P), torch.as_tensor(X))[0] == pytest.approx(2.5)


def test_denormalisation_round_trip_and_error_in_metres():
    rng = np.random.default_rng(1)
    mean = rng.standard_normal((30, 3)) * 0.1
    std = rng.uniform(0.001, 0.01, (30, 3))
    X = mean + std * rng.standard_normal((4, 30, 3))
    Z = M.normalize(X, mean, std)
    np.testing.assert_allclose(M.denormalize(Z, mean, std), X, atol=1e-15)
    # an error of 1 unit in normalised x is std_x metres
    Zp = Z.copy()
    Zp[..., 0] += 1.0
    per = M.l2_mm_per_mesh(M.denormalize(Zp, mean, std), X)
    np.testing.assert_allclose(per, std[:, 0].mean() * 1000, rtol=1e-10)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError):
        M.l2_mm_per_mesh(np.zeros((1, 3, 3)), np.zeros((1, 4, 3)))


def test_subdivision_points_are_unique_and_complete():
    # a square of 2 triangles: 4 vertices + 5 edges = 9 points after 1 level; 15 + 10 = 25 after 2
    F = np.array([[0, 1, 2], [0, 2, 3]])
    fid, bary = M.subdivision_barycentrics(F, 1)
    assert len(fid) == 9
    np.testing.assert_allclose(bary.sum(1), 1)
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    P = M.barycentric_upsample(V, F, fid, bary)
    assert len(np.unique(P.round(12), axis=0)) == 9
    np.testing.assert_allclose(P[:4], V)          # original vertices first, in id order
    assert len(M.subdivision_barycentrics(F, 2)[0]) == 25


def test_part_faces_drop_faces_across_parts():
    F = np.array([[0, 1, 2], [1, 2, 3]])
    assert list(M.part_faces(F, np.array([0, 0, 0, 1]))) == [0]


def test_dense_ground_truth_of_exact_vertices_is_zero_for_linear_deformations():
    """Barycentric upsampling of exact vertices is exact when the deformation is affine."""
    data = tiny_data()
    q = M.dense_query(data.template_V, data.F, data.part, data.sphere, 1)
    X = data.splits["test"].astype(np.float64)
    gt = data.dense_gt("test", q["face_ids"], q["bary"])
    up = M.barycentric_upsample(X, data.F, q["face_ids"], q["bary"])
    # float32 storage of X: sub-micrometre agreement
    assert M.l2_mm_per_mesh(up, gt).max() < 1e-3
    np.testing.assert_allclose(np.linalg.norm(q["sphere"], axis=1), 1)
    assert q["theta_phi"].min() >= 0 and q["theta_phi"].max() <= 1
    # a known offset at every dense point
    assert M.l2_mm_per_mesh(gt + np.array([0.0, 0.002, 0.0]), gt) == pytest.approx(np.full(len(gt), 2.0))


def test_sphere_points_at_vertices_are_the_vertex_sphere_points():
    data = tiny_data()
    q = M.dense_query(data.template_V, data.F, data.part, data.sphere, 1)
    nv = data.n_vertices
    np.testing.assert_allclose(q["sphere"][:nv], data.sphere, atol=1e-12)
    np.testing.assert_array_equal(q["part"][:nv], data.part)


def test_ci95_uses_the_t_distribution():
    m, h = M.mean_ci95([1.0, 2.0, 3.0])
    assert m == 2.0
    assert h == pytest.approx(4.302652729911275 * 1.0 / np.sqrt(3))
    assert M.mean_ci95([5.0]) == (5.0, None)   # one seed: n/a, never a number
    agg = M.aggregate_seeds([
        {"l2_mm_mean": 1.0, "train_s": 2.0, "method": "x", "decoder_params": 7, "l2_mm_by_points": {"500": 1.0},
         "l2_mm_per_mesh": [1.0, 3.0]},
        {"l2_mm_mean": 3.0, "train_s": 4.0, "method": "x", "decoder_params": 7, "l2_mm_by_points": {"500": 3.0},
         "l2_mm_per_mesh": [3.0, 5.0]},
    ])
    assert agg["l2_mm_mean"] == 2.0 and agg["l2_mm_mean_ci95"] > 0
    assert "train_ci95_s" in agg and "train_s_ci95" not in agg
    assert agg["method"] == "x" and agg["decoder_params"] == 7
    assert agg["l2_mm_by_points"]["500"] == 2.0 and agg["l2_mm_by_points_ci95"]["500"] > 0
    assert agg["l2_mm_per_mesh"] == [2.0, 4.0]
    one = M.aggregate_seeds([{"l2_mm_mean": 1.0, "l2_mm_by_points": {"500": 1.0}, "converged": True}])
    assert one["l2_mm_mean_ci95"] is None and one["l2_mm_by_points_ci95"]["500"] is None


def test_aggregate_seeds_per_mesh_dicts_and_convergence():
    agg = M.aggregate_seeds([
        {"l2_mm_per_mesh_by_points": {"500": [1.0, 2.0]}, "converged": True, "sr_inputs": {"seed": 2, "repeats": 4}},
        {"l2_mm_per_mesh_by_points": {"500": [3.0, 4.0]}, "converged": False, "sr_inputs": {"seed": 3, "repeats": 4}},
    ])
    assert agg["l2_mm_per_mesh_by_points"] == {"500": [2.0, 3.0]}   # element-wise, not the first seed's
    assert agg["converged"] is False                                 # every seed must have converged
    assert agg["sr_inputs"] == [{"seed": 2, "repeats": 4}, {"seed": 3, "repeats": 4}]


def test_by_part_error_is_the_mean_over_each_parts_vertices():
    X = np.zeros((2, 5, 3))
    P = X.copy()
    P[:, :2, 0] = 0.001            # part 0 (vertices 0, 1): 1 mm everywhere
    P[0, 2:, 1] = 0.004            # part 7 (vertices 2..4): 4 mm on mesh 0, 0 on mesh 1 → 2 mm
    part = np.array([0, 0, 7, 7, 7])
    assert M.l2_mm_by_part(P, X, part, ["head"] + [""] * 6 + ["leg"]) == \
        pytest.approx({"head": 1.0, "leg": 2.0})
    assert M.l2_mm_by_part(P, X, part) == pytest.approx({"component0": 1.0, "component7": 2.0})
    whole = M.l2_mm_per_mesh(P, X).mean()           # vertex-weighted average of the parts
    assert whole == pytest.approx((2 * 1.0 + 3 * 2.0) / 5)


def test_vertex_stats_follow_comas_convention():
    """std and median over all per-vertex errors of all meshes (COMA computeErrors.py), pooled over
    draws; their mean is the mean of the per-mesh means."""
    from benchmarks import metrics as M

    rng = np.random.default_rng(0)
    target = rng.normal(size=(4, 10, 3))
    pred = target + rng.normal(scale=1e-3, size=target.shape)
    per_vertex = M.l2_mm_per_vertex(pred, target)
    assert per_vertex.shape == (4, 10)
    np.testing.assert_allclose(per_vertex, np.linalg.norm(pred - target, axis=-1) * 1000)
    np.testing.assert_allclose(M.l2_mm_per_mesh(pred, target).mean(), per_vertex.mean())
    s = M.vertex_stats(per_vertex)
    assert s["l2_mm_vertex_std"] == pytest.approx(np.std(per_vertex.ravel()))
    assert s["l2_mm_vertex_median"] == pytest.approx(np.median(per_vertex.ravel()))
    # a skewed error distribution: the per-vertex median differs from the median of mesh means
    assert s["l2_mm_vertex_median"] != pytest.approx(float(np.median(per_vertex.mean(1))))
    pooled = M.vertex_stats([per_vertex[:2], per_vertex[2:]])
    assert pooled == pytest.approx(s)
    assert M.vertex_stats([]) == {}
