"""Entry point and API of data_pipelines.parameterize (SPEC §3.1–3.3)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from data_pipelines.errors import UserError
from data_pipelines.mesh_io import write_ply
from data_pipelines.parameterize import load_labels, load_sphere, parameterize, run, save_parameterization
from data_pipelines.spherical import _corner_angles, capsule_mesh, face_dets

REPO = Path(__file__).resolve().parents[1]


def two_parts():
    """A blob (closed) and, after it, a capsule cut open at one end (one boundary loop)."""
    m = trimesh.creation.icosphere(2)
    Va, Fa = np.asarray(m.vertices) * [1.0, 0.9, 1.2], np.asarray(m.faces, dtype=np.int64)
    Vb, Fb = capsule_mesh(1.0, 16)
    keep = Vb[Fb].mean(1)[:, 2] < 2.5
    Fb = Fb[keep]
    used = np.unique(Fb)
    remap = np.full(len(Vb), -1)
    remap[used] = np.arange(len(used))
    Vb, Fb = Vb[used] + [4.0, 0, 0], remap[Fb]
    return np.vstack([Va, Vb]), np.vstack([Fa, Fb + len(Va)])


def body():
    """A closed tube labelled into 3 parts along its axis (limb/hip-like cuts open 1, 2, 1 loops)."""
    V, F = capsule_mesh(1.5, 20)
    lab = np.digitize(V[:, 2], [-1.5, 1.5]).astype(np.int64) * 10
    return V, F, lab


def recompute(V, F, sphere_arrays, quality):
    """What an external check does: flips and angle errors from sphere.npz + the input mesh."""
    S = sphere_arrays["sphere"]
    for q in quality:
        sel = np.all(sphere_arrays["part"][F] == q["part"], axis=1)
        Fp = F[sel]
        assert len(Fp) == q["faces"]
        a, b, c = S[Fp[:, 0]], S[Fp[:, 1]], S[Fp[:, 2]]
        assert int((np.einsum("ij,ij->i", a, np.cross(b, c)) <= 0).sum()) == q["flips_template"] == 0
        err = np.degrees(np.abs(_corner_angles(S, Fp) - _corner_angles(V, Fp)))
        assert err.mean() == pytest.approx(q["angle_error_mean"], rel=1e-9)
        assert np.median(err) == pytest.approx(q["angle_error_median"], rel=1e-9)


def test_cli_happy_path_and_bad_input(tmp_path):
    V, F = two_parts()
    mesh = tmp_path / "t.ply"
    write_ply(mesh, V, F)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "data_pipelines.parameterize", f"mesh={mesh}", f"out={out}"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["quality.json", "sphere.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "t.ply"]       # no outputs/, .hydra, logs
    d = load_sphere(out)
    quality = json.loads((out / "quality.json").read_text())
    assert [q["part"] for q in quality] == [0, 1]
    assert quality[1]["fill_vertices"] > 0 and quality[0]["fill_vertices"] == 0
    for q in quality:
        for k in ("part", "name", "vertices", "faces", "fill_vertices", "fill_faces", "euler", "flips",
                  "angle_error_mean", "angle_error_median", "angle_error_p99", "log_area_std", "method", "seconds"):
            assert k in q
        assert q["euler"] == 2 and q["flips"] == 0
    recompute(V, F, d, quality)
    # bad input: missing mesh → one error line, exit 2, no output directory
    bad = tmp_path / "bad"
    r = subprocess.run([sys.executable, "-m", "data_pipelines.parameterize", "mesh=nope.obj", f"out={bad}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "nope.obj" in lines[0]
    assert not bad.exists()


def test_api_labels_body(tmp_path):
    V, F, lab = body()
    p = parameterize(V, F, lab, {0: "leg", 10: "torso", 20: "head"})
    assert [q["part"] for q in p.quality] == [0, 10, 20]
    assert [q["name"] for q in p.quality] == ["leg", "torso", "head"]
    assert [q["boundary_loops"] for q in p.quality] == [1, 2, 1]
    assert np.array_equal(p.part, lab)
    assert all(q["flips"] == 0 and q["euler"] == 2 for q in p.quality)
    assert np.allclose(np.linalg.norm(p.sphere, axis=1), 1)
    for c in p.parts:   # closed parts: template rows first, fill last, and flip-free
        assert np.array_equal(c.V[: len(c.vertices)], V[c.vertices])
        assert np.array_equal(c.vertices[c.F[: c.n_template_faces]], F[c.template_faces])
        assert (face_dets(c.sphere, c.F) > 0).all()
    save_parameterization(p, tmp_path / "o")
    d = load_sphere(tmp_path / "o")
    assert np.array_equal(d["part"], lab) and np.array_equal(d["sphere"], p.sphere)
    assert np.array_equal(d["p1_sphere"], p.parts[1].sphere)
    recompute(V, F, d, json.loads((tmp_path / "o" / "quality.json").read_text()))
    with pytest.raises(UserError, match="not empty"):
        save_parameterization(p, tmp_path / "o")


def test_bad_inputs(tmp_path):
    V, F, lab = body()
    write_ply(tmp_path / "b.ply", V, F)
    cfg = {"mesh": str(tmp_path / "b.ply"), "out": str(tmp_path / "o")}
    for arr, msg in [(lab[:-1], "entries but the mesh has"), (lab.astype(np.float64), "must be integers"),
                     (lab.reshape(-1, 1), "shape")]:
        np.save(tmp_path / "l.npy", arr)
        with pytest.raises(UserError, match=msg) as ei:
            run(dict(cfg, labels=str(tmp_path / "l.npy")))
        assert "l.npy" in str(ei.value)
    with pytest.raises(UserError, match="not found"):
        load_labels(tmp_path / "missing.npy", len(V))
    t = trimesh.creation.torus(1.0, 0.3, major_sections=12, minor_sections=6)
    write_ply(tmp_path / "torus.ply", np.asarray(t.vertices), np.asarray(t.faces))
    with pytest.raises(UserError, match="torus.ply.*genus 1"):
        run(dict(cfg, mesh=str(tmp_path / "torus.ply")))
    Vn = V.copy()
    Vn[3] = np.inf
    write_ply(tmp_path / "nan.ply", Vn, F)
    with pytest.raises(UserError, match="nan.ply.*non-finite"):
        run(dict(cfg, mesh=str(tmp_path / "nan.ply")))
    Fd = F.copy()
    Fd[7, 2] = Fd[7, 0]
    with pytest.raises(UserError, match="degenerate"):
        parameterize(V, Fd)
    with pytest.raises(UserError, match="mesh: required"):
        run({"out": str(tmp_path / "o")})
    assert not (tmp_path / "o").exists()
    with pytest.raises(UserError, match="sphere map not found"):
        load_sphere(tmp_path / "o")


def test_map_method_override_through_hydra(tmp_path):
    """`map_method=cmcf` is a plain override of conf/parameterize.yaml (not the method group)."""
    from hydra import compose, initialize_config_dir

    V, F = two_parts()
    write_ply(tmp_path / "t.ply", V, F)
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        cfg = compose("parameterize", overrides=[f"mesh={tmp_path / 't.ply'}", f"out={tmp_path / 'out'}",
                                                 "map_method=cmcf"])
        bad = compose("parameterize", overrides=[f"mesh={tmp_path / 't.ply'}", f"out={tmp_path / 'bad'}",
                                                 "map_method=tutte"])
    run(cfg)
    quality = json.loads((tmp_path / "out" / "quality.json").read_text())
    assert all(q["method"].startswith("cmcf") for q in quality), [q["method"] for q in quality]
    with pytest.raises(UserError, match="map_method: must be one of auto, choi, cmcf, balanced, got 'tutte'"):
        run(bad)
    assert not (tmp_path / "bad").exists()


def test_crowded_map_is_reported(tmp_path, capsys):
    """A long thin closed tube maps with 0 flips but crowds its middle on the sphere: quality.json
    says how much (min_sphere_edge, crowded_edges) and the entry point warns when edges collapse."""
    V, F = capsule_mesh(6.0, 12)      # length/circumference 6, twice the quality bar's longest tube
    p = parameterize(V, F)
    q = p.quality[0]
    assert q["flips"] == 0 and q["crowded_edges"] > 0      # measured: 768 edges, min 3.7e-9
    S = p.sphere
    edges = {tuple(sorted(e)) for f in F.tolist() for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    e = np.array([np.linalg.norm(S[a] - S[b]) for a, b in edges])          # each edge once
    assert q["min_sphere_edge"] == pytest.approx(e.min(), rel=1e-12)
    assert q["crowded_edges"] == int((e < 1e-6).sum())
    write_ply(tmp_path / "tube.ply", V, F)
    run({"mesh": str(tmp_path / "tube.ply"), "out": str(tmp_path / "out")})
    err = capsys.readouterr().err
    assert f"warning: part 0 component0: {q['crowded_edges']} template edges shorter than 1e-06 on the sphere" in err, err
    V, F = capsule_mesh(3.0, 12)      # the quality bar's longest tube: min edge 5.6e-5, no warning
    assert parameterize(V, F).quality[0]["crowded_edges"] == 0


def test_rigid_motions_leave_the_report_unchanged_on_a_symmetric_open_tube():
    """Many congruent triangles (a regular capsule, cut open: hole filling included) make every
    argmin a tie; ties are broken by index, not round-off, so rotations, translations and scales
    give the same report."""
    from scipy.spatial.transform import Rotation

    V, F = capsule_mesh(2.0, 16)
    keep = V[F].mean(1)[:, 2] < V[:, 2].max() - 1.0          # open at the top: one boundary loop
    F = F[keep]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    V, F = V[used], remap[F]
    keys = ["flips", "fill_vertices", "big_face", "angle_error_mean", "angle_error_median",
            "angle_error_p99", "log_area_std"]
    base = parameterize(V, F).quality[0]
    rng = np.random.default_rng(3)
    for _ in range(3):
        W = 10 ** rng.uniform(-3, 3) * V @ Rotation.random(random_state=rng).as_matrix().T + rng.normal(size=3) * 10
        q = parameterize(W, F).quality[0]
        for k in keys:
            assert q[k] == pytest.approx(base[k], rel=1e-6, abs=1e-9), k
