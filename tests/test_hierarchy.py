"""Mesh hierarchy (SPEC §3.4): level sizes, D/U properties, neighbourhoods, cache, entry point."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import ConvexHull

from data_pipelines import hierarchy as H
from data_pipelines.errors import UserError
from data_pipelines.mesh_io import write_ply
from benchmarks.perf import fibonacci_sphere as fib_sphere  # shared with the perf suite

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- test meshes


def hull_mesh(P: np.ndarray) -> np.ndarray:
    F = ConvexHull(P).simplices.astype(np.int64)
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), a) < 0
    F[flip] = F[flip][:, ::-1]
    return F


def closed_sphere(n: int) -> tuple[np.ndarray, np.ndarray]:
    P = fib_sphere(n)
    return P, hull_mesh(P)


def open_head(n_keep: int, n_total: int) -> tuple[np.ndarray, np.ndarray]:
    """Sphere-like surface with exactly ``n_keep`` vertices and two holes (neck and mouth slit)."""
    def score(P):
        return np.maximum(-P[:, 2] - 0.8, np.minimum(P[:, 0] - 0.9, 0.12 - np.abs(P[:, 2])))

    P = fib_sphere(n_total)
    s = score(P)
    order = np.argsort(-s, kind="stable")
    thr = s[order[n_total - n_keep - 1]]
    P = P[np.sort(order[n_total - n_keep:])]
    F = hull_mesh(P)
    cen = P[F].mean(1)
    cen /= np.linalg.norm(cen, axis=1, keepdims=True)
    return P, F[score(cen) <= thr]


def coma_like(n_head=3931, n_total=4300, n_eye=546):
    """3 components like COMA's template: open head (2 boundary loops) + two closed eyeballs."""
    V0, F0 = open_head(n_head, n_total)
    V0 = V0 * np.array([0.08, 0.1, 0.12])
    V0 = V0 + 0.005 * np.sin(60 * V0[:, [1, 2, 0]])
    P, F1 = closed_sphere(n_eye)
    V1 = P * 0.012 + [0.07, 0.03, 0.02]
    V2 = P * 0.012 + [0.07, -0.03, 0.02]
    V = np.concatenate([V0, V1, V2])
    F = np.concatenate([F0, F1 + n_head, F1 + n_head + n_eye])
    return V, F


def n_components(F, n):
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return sp.csgraph.connected_components(g, directed=False)[0]


def edge_face_counts(F):
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0, return_counts=True)


@pytest.fixture(scope="module")
def coma():
    V, F = coma_like()
    assert len(V) == 5023 and n_components(F, len(V)) == 3
    t0 = time.perf_counter()
    h = H.build_hierarchy(V, F)
    print(f"\nhierarchy 5023 vertices (3 components): {time.perf_counter() - t0:.2f} s")
    return V, F, h


# --------------------------------------------------------------------------- sizes
def test_coma_level_sizes(coma):
    V, F, h = coma
    assert h.vertices == [5023, 1256, 314, 79, 20]
    assert [len(v) for v in h.level_V] == h.vertices
    assert h.notes == []  # no component had to be dropped


def test_dfaust_sized_closed_template():
    P, F = closed_sphere(6890)
    V = P * [0.3, 0.2, 0.9] + 0.02 * np.sin(9 * P[:, [1, 2, 0]])
    t0 = time.perf_counter()
    h = H.build_hierarchy(V, F)
    print(f"\nhierarchy 6890 vertices: {time.perf_counter() - t0:.2f} s")
    assert h.vertices == [6890, 1723, 431, 108, 27]


def test_level_sizes_small_templates():
    assert H.level_sizes(5023) == [5023, 1256, 314, 79, 20]
    assert H.level_sizes(6890) == [6890, 1723, 431, 108, 27]
    assert H.level_sizes(600) == [600, 150, 38]          # 10 < 16: stop
    assert H.level_sizes(64) == [64, 16]
    assert H.level_sizes(61) == [61, 16]
    assert H.level_sizes(60) == [60]                         # 15 < 16


def test_coarse_levels_stay_manifold_and_keep_components(coma):
    V, F, h = coma
    for l, (Vl, Fl) in enumerate(zip(h.level_V, h.faces)):
        _, counts = edge_face_counts(Fl)
        assert counts.max() <= 2, l
        assert len(np.unique(Fl)) == len(Vl), l            # every vertex still on a face
        assert n_components(Fl, len(Vl)) == 3, l           # eyeballs shrink, never vanish
        # Euler characteristic preserved: two spheres (2 each) + sphere with two holes (0)
        n_edges = len(edge_face_counts(Fl)[0])
        assert len(Vl) - n_edges + len(Fl) == 4, l


# --------------------------------------------------------------------------- D / U
def test_down_is_selection_and_levels_nest(coma):
    V, F, h = coma
    for l, D in enumerate(h.down):
        assert D.shape == (h.vertices[l + 1], h.vertices[l])
        assert np.all(np.diff(D.indptr) == 1) and np.all(D.data == 1.0)
        kept = D.indices
        assert len(np.unique(kept)) == len(kept)
        np.testing.assert_array_equal(D @ h.level_V[l], h.level_V[l + 1])       # positions kept
        np.testing.assert_array_equal(h.template_ids[l][kept], h.template_ids[l + 1])
        np.testing.assert_array_equal(V[h.template_ids[l + 1]], h.level_V[l + 1])


def test_up_is_convex_and_reproduces_kept(coma):
    V, F, h = coma
    diag = np.linalg.norm(V.max(0) - V.min(0))
    for l, (D, U) in enumerate(zip(h.down, h.up)):
        assert U.shape == (h.vertices[l], h.vertices[l + 1])
        assert U.data.min() >= 0.0 and U.data.max() <= 1.0
        np.testing.assert_allclose(np.asarray(U.sum(1)).ravel(), 1.0, atol=1e-12)
        assert np.diff(U.indptr).max() <= 3
        kept = D.indices
        np.testing.assert_array_equal((U @ D)[kept].toarray(), sp.eye(h.vertices[l]).tocsr()[kept].toarray())
        np.testing.assert_array_equal((U @ h.level_V[l + 1])[kept], h.level_V[l][kept])
        err = np.linalg.norm(U @ h.level_V[l + 1] - h.level_V[l], axis=1)
        assert err.mean() < [0.005, 0.015, 0.04, 0.12][l] * diag, (l, err.mean() / diag)
        # every row's weights are on one coarse face
        rows = np.flatnonzero(np.diff(U.indptr) == 3)
        cols = np.sort(U.indices.reshape(-1, 3) if np.all(np.diff(U.indptr) == 3) else
                       np.stack([U.indices[U.indptr[r]:U.indptr[r] + 3] for r in rows[:50]]), axis=1)
        faces = {tuple(f) for f in np.sort(h.faces[l + 1], axis=1).tolist()}
        assert all(tuple(c) in faces for c in cols[:50].tolist())
        # weights come from the vertex's own component (the eyeballs touch the head surface here)
        lab = sp.csgraph.connected_components(
            sp.coo_matrix((np.ones(3 * len(h.faces[l])), (h.faces[l].ravel(), np.roll(h.faces[l], 1, 1).ravel())),
                          shape=(h.vertices[l],) * 2), directed=False)[1]
        Uc = U.tocoo()
        assert (lab[Uc.row] == lab[kept][Uc.col]).all()


# --------------------------------------------------------------------------- neighbourhoods
def test_neighbourhoods(coma):
    V, F, h = coma
    for l, (Fl, nb) in enumerate(zip(h.faces, h.neighbours)):
        n = h.vertices[l]
        assert nb.shape == (n, 9) and nb.dtype == np.int64
        np.testing.assert_array_equal(nb[:, 0], np.arange(n))
        assert nb.min() >= 0 and nb.max() <= n
        e = Fl[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        A = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
        A.sum_duplicates()
        deg = np.diff(A.indptr)
        valid = nb[:, 1:] < n
        np.testing.assert_array_equal(valid.sum(1), np.minimum(deg, 8))
        assert np.all(valid[:, :-1] | ~valid[:, 1:])         # padding only at the end
        rows = np.repeat(np.arange(n), 8)[valid.ravel()]
        assert np.all(A[rows, nb[:, 1:][valid]] > 0)         # true 1-ring neighbours
        both = valid[:, 1:]
        assert np.all(np.diff(nb[:, 1:], axis=1)[both] > 0)  # ascending ids, no repeats
        for v in np.flatnonzero(deg <= 8)[:20]:
            assert set(nb[v, 1:][valid[v]]) == set(A.indices[A.indptr[v]:A.indptr[v + 1]])


# --------------------------------------------------------------------------- save / cache
def small_template():
    return coma_like(n_head=420, n_total=470, n_eye=90)


def test_save_load_roundtrip(tmp_path):
    V, F = small_template()
    h = H.build_hierarchy(V, F)
    assert h.vertices == [600, 150, 38]
    H.save_hierarchy(h, tmp_path / "h")
    g = H.load_hierarchy(tmp_path / "h")
    assert g.vertices == h.vertices and g.checksum == h.checksum
    for a, b in zip(h.faces + h.level_V + h.neighbours + h.template_ids, g.faces + g.level_V + g.neighbours + g.template_ids):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(h.down + h.up, g.down + g.up):
        assert (a != b).nnz == 0
    assert H.hierarchy_sha256(g) == H.hierarchy_sha256(h)      # a run's record: built or loaded alike
    g.up[0].data[0] += 0.1
    assert H.hierarchy_sha256(g) != H.hierarchy_sha256(h)
    meta = json.loads((tmp_path / "h" / "levels.json").read_text())
    assert meta["vertices"] == [600, 150, 38] and meta["faces"] == [len(f) for f in h.faces]
    with pytest.raises(UserError, match="levels.json"):
        H.load_hierarchy(tmp_path / "missing")


def test_cache_hit_and_miss(tmp_path, monkeypatch):
    V, F = small_template()
    cache = tmp_path / "cache"
    h1 = H.cached_hierarchy(V, F, cache)
    stamp = (cache / "levels.json").stat().st_mtime_ns

    def boom(*a, **k):
        raise AssertionError("rebuilt although the checksum matches")

    monkeypatch.setattr(H, "build_hierarchy", boom)
    h2 = H.cached_hierarchy(V, F, cache)                     # hit
    assert h2.checksum == h1.checksum and h2.vertices == h1.vertices
    assert (cache / "levels.json").stat().st_mtime_ns == stamp
    monkeypatch.undo()
    V2 = V.copy()
    V2[0, 0] += 1e-3
    h3 = H.cached_hierarchy(V2, F, cache)                    # miss: template changed
    assert h3.checksum != h1.checksum
    assert json.loads((cache / "levels.json").read_text())["checksum"] == h3.checksum
    h4 = H.cached_hierarchy(V2, F, cache, factors=(2, 2))   # miss: parameters changed
    assert h4.vertices == [600, 300, 150]


# --------------------------------------------------------------------------- validation
def test_bad_inputs_raise_user_error():
    V, F = closed_sphere(100)
    with pytest.raises(UserError, match="not used by any face"):
        H.build_hierarchy(np.concatenate([V, [[5.0, 5.0, 5.0]]]), F)
    with pytest.raises(UserError, match="not manifold"):
        H.build_hierarchy(np.concatenate([V, [[5.0, 5.0, 5.0]]]), np.concatenate([F, [[F[0, 0], F[0, 1], 100]]]))
    with pytest.raises(UserError, match="outside"):
        H.build_hierarchy(V, F + 1)
    with pytest.raises(UserError, match="vertex"):
        H.build_hierarchy(np.full((4, 3), np.nan), F[:2] % 4)
    Vz = V.copy()
    a, b, c = F[7]
    Vz[c] = 0.5 * (Vz[a] + Vz[b])                       # face 7 has zero area
    with pytest.raises(UserError, match=r"degenerate \(zero-area\) faces 7"):
        H.build_hierarchy(Vz, F)
    Ff = F.copy()
    Ff[3] = Ff[3, ::-1]                                  # one face wound the other way
    with pytest.raises(UserError, match="inconsistent face orientation"):
        H.build_hierarchy(V, Ff)


def test_decimate_exact_target_on_multi_component():
    # many small closed components: total target forces some to the tetrahedron limit
    parts = [closed_sphere(30) for _ in range(4)]
    V = np.concatenate([p[0] + 3 * i for i, p in enumerate(parts)])
    F = np.concatenate([p[1] + 30 * i for i, p in enumerate(parts)])
    kept, Fc = H.decimate(V, F, 16)
    assert len(kept) == 16 and len(np.unique(Fc)) == 16
    assert n_components(Fc, 16) == 4                         # four tetrahedra


# --------------------------------------------------------------------------- entry point
def _run_entry(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "data_pipelines.hierarchy", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_entry_point_writes_levels(tmp_path):
    V, F = small_template()
    write_ply(tmp_path / "template.ply", V, F)
    r = _run_entry(["mesh=template.ply", "out=hier"], tmp_path)
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "hier" / "levels.json").read_text())
    assert meta["vertices"] == [600, 150, 38]
    assert meta["checksum"] == H.template_checksum(V, F)
    h = H.load_hierarchy(tmp_path / "hier")
    assert h.down[0].shape == (150, 600) and h.up[1].shape == (150, 38)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["hier", "template.ply"], left           # no outputs/, .hydra, logs


def test_entry_point_bad_input(tmp_path):
    r = _run_entry(["mesh=missing.ply", "out=hier"], tmp_path)
    assert r.returncode == 2
    assert "error:" in r.stderr and "missing.ply" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "hier").exists()
