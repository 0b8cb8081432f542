"""Candidate selection (mirror-image parts map equally well) and the area-balanced map
(``map_method=balanced``, data_pipelines/balanced.py): issue 9 items 3 and 4."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from data_pipelines.balanced import area_figures, balanced_map
from data_pipelines.mesh_io import write_ply
from data_pipelines.parameterize import load_sphere, parameterize, run
from data_pipelines.spherical import capsule_mesh, face_dets, map_quality, spherical_map
from data_pipelines.synthetic import generate


def _check_flip_free(S, F):
    assert np.isfinite(S).all() and np.allclose(np.linalg.norm(S, axis=1), 1.0, atol=1e-12)
    assert (face_dets(S, F) > 0).all()


def test_balanced_uncrowds_a_long_tube_without_flips():
    """Capsule L/c 2: the conformal map crowds the middle (min edge ~1e-4, log-area std ~3); the
    balanced map reaches the goal with 0 flips, is deterministic, and costs angle error."""
    V, F = capsule_mesh(2.0, 16)
    conf = spherical_map(V, F)
    std0, edge0 = area_figures(V, F, conf.sphere)
    assert std0 > 1.5 and edge0 < 1e-3                 # the conformal map misses the goal
    m = spherical_map(V, F, method="balanced")
    _check_flip_free(m.sphere, F)
    b = m.info["balanced"]
    assert b["goal_reached"] and b["sweeps"] > 0 and m.method == conf.method + "+balanced"
    std, edge = area_figures(V, F, m.sphere)
    assert std <= 1.0 and edge >= 1e-3
    assert (b["log_area_std"], b["min_sphere_edge"]) == (std, edge)
    q0, q = map_quality(V, F, conf.sphere), map_quality(V, F, m.sphere)
    assert q["angle_error_mean"] > q0["angle_error_mean"]            # the trade
    again = spherical_map(V, F, method="balanced")
    assert np.array_equal(again.sphere, m.sphere)


def test_balanced_keeps_a_map_that_already_meets_the_goal():
    """Conformal first: an icosphere's conformal map has uniform areas, so nothing moves."""
    m = trimesh.creation.icosphere(2)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    conf = spherical_map(V, F)
    bal = spherical_map(V, F, method="balanced")
    assert bal.info["balanced"]["sweeps"] == 0 and np.array_equal(bal.sphere, conf.sphere)


def test_balanced_map_refuses_a_folded_start():
    V, F = capsule_mesh(0.5, 8)
    S = spherical_map(V, F).sphere.copy()
    S[F[0, 0]] *= -1
    with pytest.raises(ValueError, match="flip-free"):
        balanced_map(V, F, S)


def test_goal_not_reached_warns_naming_the_part_and_writes_everything(tmp_path, capsys):
    V, F = capsule_mesh(2.0, 16)
    write_ply(tmp_path / "tube.ply", V, F)
    out = tmp_path / "out"
    run({"mesh": str(tmp_path / "tube.ply"), "out": str(out), "map_method": "balanced",
         "balanced": {"max_sweeps": 2}})
    err = capsys.readouterr().err
    assert "tube.ply: part 0 (component0): balanced map did not reach its goal within balanced.max_sweeps=2" in err, err
    q = json.loads((out / "quality.json").read_text())[0]
    assert q["balanced"]["goal_reached"] is False and q["balanced"]["sweeps"] == 2 and q["flips"] == 0
    assert str(load_sphere(out)["map_method"]) == "balanced"


def test_balanced_settings_are_checked(tmp_path):
    from data_pipelines.errors import UserError

    V, F = capsule_mesh(0.5, 8)
    write_ply(tmp_path / "t.ply", V, F)
    with pytest.raises(UserError, match=r"balanced\.sweeps: unknown key"):
        run({"mesh": str(tmp_path / "t.ply"), "out": str(tmp_path / "o"), "map_method": "balanced",
             "balanced": {"sweeps": 3}})
    with pytest.raises(UserError, match=r"balanced\.alpha: must be positive, got -1"):
        run({"mesh": str(tmp_path / "t.ply"), "out": str(tmp_path / "o"), "map_method": "balanced",
             "balanced": {"alpha": -1}})
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def body_small():
    ds = generate("synth_body", "small", 0)
    return ds, parameterize(ds.template_V, ds.F, ds.labels, ds.part_names)


def test_mirror_image_limbs_map_equally_well(body_small):
    """synth_body's left and right arms and legs (mirror images up to their triangulation) get
    conformal maps within 0.3° mean angle error; quality.json lists every candidate, and the one
    kept is the flip-free candidate with the lowest template-face angle error (before: the first
    valid big triangle, legs 18.27° vs 17.50°)."""
    _, p = body_small
    q = {r["name"]: r for r in p.quality}
    for side in ("arm", "leg"):
        left, right = q[f"left_{side}"]["angle_error_mean"], q[f"right_{side}"]["angle_error_mean"]
        assert abs(left - right) <= 0.3, (side, left, right)
    for r in p.quality:
        cands = r["candidates"]
        assert len(cands) >= 6 and sum(c["chosen"] for c in cands) == 1
        for c in cands:
            assert {"method", "flips", "angle_error_mean", "log_area_std", "min_sphere_edge", "seconds"} <= set(c)
        ok = [c["angle_error_mean"] for c in cands if c["flips"] == 0]
        chosen = next(c for c in cands if c["chosen"])
        assert chosen["flips"] == 0 and chosen["angle_error_mean"] == min(ok)
        assert chosen["angle_error_mean"] == pytest.approx(r["angle_error_mean"], rel=1e-9)


def test_balanced_goal_on_every_synth_body_part(body_small):
    """Issue 9 item 4 at size small: min sphere edge ≥ 1e-3, log-area std ≤ 1.0, 0 flips."""
    ds, conformal = body_small
    p = parameterize(ds.template_V, ds.F, ds.labels, ds.part_names, method="balanced")
    for q, q0, c in zip(p.quality, conformal.quality, p.parts):
        assert q["flips"] == 0 and q["min_sphere_edge"] >= 1e-3 and q["log_area_std"] <= 1.0, q["name"]
        assert q["balanced"]["goal_reached"] and q["map_method"] == "balanced"
        assert q["conformal_method"] == q0["method"]
        _check_flip_free(c.sphere, c.F)
    arms = [q for q in conformal.quality if q["name"].endswith("arm")]
    assert all(q["min_sphere_edge"] < 1e-4 for q in arms)       # what the conformal map does there


def test_balanced_maps_a_whole_body_whose_conformal_map_crowds_to_1e_11(body_small):
    """The whole synth_body template as one part (no labels): its conformal map squeezes the limbs to
    sphere edges ~1e-11 and dets ~1e-21, where the plain triple product p·(x_j × x_l) errs by ~1e-16
    and calls ~100 faces flipped that ``face_dets`` calls valid. The balanced map used to refuse that
    start (ValueError) and, with its barrier on the plain product, to let faces flip; with one det
    form throughout it reaches the goal with 0 flips."""
    ds, _ = body_small
    conf = spherical_map(ds.template_V, ds.F)
    S = conf.sphere
    plain = np.einsum("ij,ij->i", S[ds.F[:, 0]], np.cross(S[ds.F[:, 1]], S[ds.F[:, 2]]))
    assert (face_dets(S, ds.F) > 0).all() and (plain <= 0).any()     # the case this guards
    m = spherical_map(ds.template_V, ds.F, method="balanced")
    b = m.info["balanced"]
    assert b["start_min_sphere_edge"] < 1e-8 and b["goal_reached"]
    assert b["min_sphere_edge"] >= 1e-3 and b["log_area_std"] <= 1.0
    _check_flip_free(m.sphere, ds.F)
