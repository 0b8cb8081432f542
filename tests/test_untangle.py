"""Untangling a folded sphere map (data_pipelines.untangle) and its use by spherical_map."""
from __future__ import annotations

import igl
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.spatial import Delaunay

from data_pipelines.hole_cases import irregular
from data_pipelines.holes import fill_holes
from data_pipelines.spherical import face_dets, map_quality, spherical_map
from data_pipelines.synthetic import generate
from data_pipelines.topology import split_parts
from data_pipelines.spherical import mean_value_weights
from data_pipelines.untangle import untangle


def _icosphere(sub=3):
    m = trimesh.creation.icosphere(sub)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def _folded(sub=3, vertex=0, push=2.5):
    """A unit icosphere map with one vertex pushed across its 1-ring: a few faces det < 0."""
    V, F = _icosphere(sub)
    S = V.copy()
    nb = np.unique(F[(F == vertex).any(1)])
    nb = nb[nb != vertex]
    S[vertex] = S[vertex] + push * (S[nb[0]] - S[vertex])
    S /= np.linalg.norm(S, axis=1, keepdims=True)
    return V, F, S


def test_mean_value_weights_are_positive_and_reproduce_planar_positions():
    rng = np.random.default_rng(0)
    P = np.c_[rng.random((200, 2)), np.zeros(200)]
    F = Delaunay(P[:, :2]).simplices.astype(np.int64)
    W = mean_value_weights(P, F)
    assert (W.data > 0).all()
    interior = np.setdiff1d(np.arange(len(P)), igl.boundary_loop(F))
    deg = np.asarray(W.sum(1)).ravel()
    # linear precision (Floater 2003): every interior vertex is the weighted mean of its neighbours
    np.testing.assert_allclose((W @ P)[interior] / deg[interior, None], P[interior], atol=1e-12)


def test_intrinsic_delaunay_laplacian_has_no_negative_weight_where_the_cotangent_one_has(irregular_head):
    from data_pipelines.spherical import intrinsic_delaunay_laplacian

    _, _, Vc, Fc = irregular_head
    off = lambda L: (L - sp.diags(L.diagonal())).tocoo().data                       # noqa: E731
    assert (off(igl.cotmatrix(Vc, Fc)) < -1e-12).sum() > 100
    L = intrinsic_delaunay_laplacian(Vc, Fc)
    assert (off(L) >= -1e-12).all()
    np.testing.assert_allclose(np.asarray(L.sum(1)).ravel(), 0.0, atol=1e-9)       # rows sum to 0


def test_a_valid_map_is_returned_unchanged():
    V, F = _icosphere()
    S = untangle(V, F, V)
    np.testing.assert_array_equal(S, V)
    assert S is not V


def test_folded_faces_unfold_and_only_a_small_disk_moves():
    V, F, S = _folded()
    assert (face_dets(S, F) <= 0).sum() >= 2
    T = untangle(V, F, S)
    assert T is not None and (face_dets(T, F) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), 1.0, atol=1e-12)
    moved = np.flatnonzero(np.linalg.norm(T - S, axis=1) > 0)
    A = igl.adjacency_matrix(F).tocsr()
    near = np.zeros(len(V), bool)
    near[np.unique(F[face_dets(S, F) <= 0])] = True
    for _ in range(3):
        near |= (A @ near.astype(float)) > 0
    assert 0 < len(moved) and near[moved].all(), "vertices more than 3 rings from a flipped face moved"
    # the re-embedded disk of a regular mesh is nearly the identity map's: angle error stays small
    assert map_quality(V, F, T)["angle_error_mean"] < 0.5


def test_none_when_no_small_enough_disk_unfolds_it():
    V, F, S = _folded()
    assert untangle(V, F, S, max_fraction=1e-3) is None


@pytest.fixture(scope="module")
def irregular_head():
    ds = generate("synth_face", "small", 0)
    p = split_parts(ds.template_V, ds.F)[0]
    V, F = irregular(ds.template_V[p.vertices], p.faces)
    Vc, Fc = fill_holes(V, F, where="irregular head")
    return V, F, Vc, Fc


def test_irregular_head_is_hard(irregular_head):
    """The case stands for what it says: many obtuse corners, and every plain candidate folds."""
    V, F, Vc, Fc = irregular_head
    assert (igl.internal_angles(V, F) > np.pi / 2).sum() > 1000
    m = spherical_map(Vc, Fc, mass_faces=len(F))
    plain = [a for a in m.info["attempts"] if a["method"] in ("choi", "choi-idt", "cmcf") and "flips" in a]
    assert plain and all(a["flips"] > 0 for a in plain)
    assert {a["method"] for a in plain} == {"choi", "choi-idt", "cmcf"}


def test_spherical_map_untangles_when_every_candidate_folds(irregular_head):
    V, F, Vc, Fc = irregular_head
    m = spherical_map(Vc, Fc, mass_faces=len(F))
    assert "+untangle" in m.method and m.method.endswith("+centre")
    assert (face_dets(m.sphere, Fc) > 0).all()
    q = map_quality(Vc, Fc[:len(F)], m.sphere)
    assert q["centroid_norm"] < 1e-8
    # no worse than the best folded candidate it could have been instead (+0.05°)
    best_folded = min(a["angle_error_mean"] for a in m.info["attempts"] if a["method"] in ("choi", "choi-idt", "cmcf")
                      and "angle_error_mean" in a)
    assert q["angle_error_mean"] <= best_folded + 0.05
    chosen = [a for a in m.info["attempts"] if a.get("chosen")]
    assert len(chosen) == 1 and chosen[0]["method"] == "untangle" and chosen[0]["flips"] == 0


def test_a_requested_cmcf_map_is_untangled_too(irregular_head):
    V, F, Vc, Fc = irregular_head
    m = spherical_map(Vc, Fc, mass_faces=len(F), method="cmcf")
    assert m.method == "cmcf+untangle+centre" and (face_dets(m.sphere, Fc) > 0).all()


def test_parameterize_records_what_was_untangled(irregular_head):
    from data_pipelines.parameterize import parameterize

    V, F, _, _ = irregular_head
    q = parameterize(V, F, where="irregular head").quality[0]
    assert "+untangle" in q["method"] and q["flips"] == 0
    chosen = [c for c in q["candidates"] if c.get("chosen")]
    assert len(chosen) == 1 and chosen[0]["method"] == "untangle"
    source = q["candidates"][chosen[0]["of_attempt"]]
    assert source["flips"] > 0 and source["method"] in ("choi", "choi-idt", "cmcf")


def test_tutte_embedding_is_the_last_resort_and_flip_free():
    from data_pipelines.hole_cases import cases
    from data_pipelines.parameterize import parameterize

    (name, V, F), = [c for c in cases(("small",)) if c[0] == "irregular synth_body small left arm"]
    q = parameterize(V, F, where=name).quality[0]
    assert q["method"].startswith("tutte") and q["flips"] == 0
    cands = q["candidates"]
    conformal = [c for c in cands if c["method"] in ("choi", "choi-idt", "cmcf")]
    assert conformal and all(c["flips"] > 0 for c in conformal)
    # no untangled conformal candidate came out flip-free either (else it would have been kept)
    assert not any(c["method"] == "untangle" and cands[c["of_attempt"]]["method"] in ("choi", "choi-idt", "cmcf")
                   and "flips" in c for c in cands)


def test_the_entry_point_warns_naming_a_part_that_got_the_tutte_embedding(tmp_path, capsys):
    import json

    from data_pipelines.hole_cases import cases
    from data_pipelines.mesh_io import write_ply
    from data_pipelines.parameterize import load_sphere, run

    (_, V, F), = [c for c in cases(("small",)) if c[0] == "irregular synth_body small left arm"]
    write_ply(tmp_path / "arm.ply", V, F)
    run({"mesh": str(tmp_path / "arm.ply"), "out": str(tmp_path / "out")})
    err = capsys.readouterr().err
    assert "arm.ply: part 0 (component0): every conformal map of it folds faces" in err, err
    q = json.loads((tmp_path / "out" / "quality.json").read_text())[0]
    assert q["flips"] == 0 and q["method"].startswith("tutte")
    assert (face_dets(load_sphere(tmp_path / "out")["sphere"], F) > 0).all()


def test_tutte_map_of_a_regular_sphere_is_flip_free():
    from data_pipelines.spherical import big_triangle_candidates, tutte_map

    V, F = _icosphere(3)
    S = tutte_map(V, F, big_triangle_candidates(V, F)[0])
    np.testing.assert_allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    assert (face_dets(S, F) > 0).all()


def test_irregular_sweep_maps_every_part_flip_free(capsys):
    from data_pipelines.hole_cases import irregular_sweep

    recs = irregular_sweep("synth_face", "tiny", 1)
    assert len(recs) == 2 and all("error" not in r for r in recs), recs
    assert all(r["flips"] == [0, 0, 0] for r in recs)
    assert any("+untangle" in m for r in recs for m in r["methods"])       # the sweep is hard enough to need it



def test_irregular_sweep_with_the_balanced_map_reports_its_figures(capsys):
    from data_pipelines.hole_cases import irregular_sweep

    recs = irregular_sweep("synth_face", "tiny", 1, map_method="balanced")
    assert len(recs) == 2 and all("error" not in r for r in recs), recs
    for r in recs:
        assert r["flips"] == [0, 0, 0] and all(m.endswith("+balanced") for m in r["methods"])
        assert len(r["goal_reached"]) == len(r["log_area_std"]) == len(r["min_sphere_edge"]) == 3
        assert all(s <= 1.0 and e >= 1e-3 for s, e, g in zip(r["log_area_std"], r["min_sphere_edge"], r["goal_reached"]) if g)


def test_the_balanced_map_uncrowds_a_tutte_embedding_flip_free():
    """The last-resort Tutte map of a coarse irregular limb is crowded (log-area std 9.1, min sphere
    edge 1e-7); the area-balanced map starts from any flip-free map: from this one it meets the edge
    goal and settles at log-area std 1.145 (the equilibrium of its energy at alpha 0.5, just short of
    the 1.0 goal: reported as not reached, which the entry point warns about; the test holds the
    figures, and the report to them, not the shortfall)."""
    from data_pipelines.hole_cases import cases
    from data_pipelines.parameterize import parameterize

    (name, V, F), = [c for c in cases(("small",)) if c[0] == "irregular synth_body small left arm"]
    p = parameterize(V, F, where=name, method="balanced")
    q = p.quality[0]
    assert q["method"].startswith("tutte") and q["method"].endswith("+balanced") and q["flips"] == 0
    b = q["balanced"]
    assert b["start_log_area_std"] > 9 and b["start_min_sphere_edge"] < 1e-6, b
    assert b["log_area_std"] < 1.2 and b["min_sphere_edge"] >= 1e-3, b
    assert b["goal_reached"] == (b["log_area_std"] <= 1.0), b
    assert q["min_sphere_edge"] >= 1e-3
    assert (face_dets(p.parts[0].sphere, p.parts[0].F) > 0).all()
