"""Index-stable hole filling (data_pipelines.holes, SPEC §3.2)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from data_pipelines.holes import FOLD_COS, _fold_score, fill_holes
from data_pipelines.spherical import capsule_mesh, map_quality, spherical_map
from data_pipelines.topology import boundary_loops, check_part_topology, euler_characteristic


def cut(V, F, drop):
    """Remove faces ``drop`` and unreferenced vertices, keeping the others' relative order."""
    F2 = F[~drop]
    used = np.unique(F2)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F2]


def sphere(sub=4):
    m = trimesh.creation.icosphere(sub)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def cases():
    V, F = sphere()
    C = V[F].mean(1)
    yield "cap (neck-like opening)", cut(V, F, C[:, 2] > 0.3)
    yield "two holes", cut(V, F, (C[:, 2] > 0.8) | (C[:, 0] > 0.85))
    yield "mouth slit", cut(V, F, (np.abs(C[:, 2]) < 0.06) & (C[:, 0] > 0.3) & (np.abs(C[:, 1]) < 0.7))
    # limb cuts: a capsule cut at two rings (shoulder/hip-like openings on a tube)
    Vc, Fc = capsule_mesh(1.5, 24)
    Cc = Vc[Fc].mean(1)
    yield "tube cut twice", cut(Vc, Fc, (np.abs(Cc[:, 2] - 2.0) < 0.15) | (np.abs(Cc[:, 2] + 2.0) < 0.15))[0:2]


@pytest.mark.parametrize("name,mesh", list(cases()), ids=[c[0] for c in cases()])
def test_fill_is_index_stable_closed_and_unfolded(name, mesh, capsys):
    V, F = mesh
    if name == "tube cut twice":   # the cut leaves three pieces: fill the middle tube (two loops)
        from data_pipelines.topology import split_parts
        p = [q for q in split_parts(V, F) if q.boundary_loops == 2][0]
        V, F = V[p.vertices], p.faces
    V = np.ascontiguousarray(V)
    F = np.ascontiguousarray(F)
    V0, F0 = V.copy(), F.copy()
    nloops = len(boundary_loops(F, len(V)))
    assert nloops >= 1
    Vc, Fc, info = fill_holes(V, F, return_info=True)
    assert Vc[: len(V)].tobytes() == V0.tobytes() and Fc[: len(F)].tobytes() == F0.tobytes()
    assert np.array_equal(V, V0) and np.array_equal(F, F0)           # inputs untouched
    assert Fc.dtype == np.int64 and Vc.dtype == np.float64
    assert Fc[len(F):].max() < len(Vc) and np.isfinite(Vc).all()
    chi, loops = check_part_topology(Fc, len(Vc), name)             # manifold + oriented
    assert chi == 2 and loops == [] and euler_characteristic(Fc, len(Vc)) == 2
    assert len(info["loops"]) == nloops
    assert _fold_score(Vc, Fc, len(F)) >= FOLD_COS
    m = spherical_map(Vc, Fc, mass_faces=len(F))
    q = map_quality(Vc, Fc, m.sphere)
    assert q["flips"] == 0
    with capsys.disabled():
        print(f"\n[holes] {name}: {info['loops']}, map {m.method} {m.seconds:.3f} s, flips {q['flips']}")


def test_small_loops():
    V, F = sphere(2)
    # remove one face (3-edge loop) and, far away, two adjacent faces (4-edge loop)
    far = np.argmax(V[F].mean(1) @ -V[F[0]].mean(0))
    nb = [f for f in range(len(F)) if len(set(F[f]) & set(F[far])) == 2][0]
    drop = np.zeros(len(F), bool)
    drop[[0, far, nb]] = True
    Vc, Fc = fill_holes(V, F[~drop])
    assert len(Vc) == len(V)            # no new vertices needed for tiny loops
    assert len(Fc) == len(F)
    chi, loops = check_part_topology(Fc, len(Vc), "small")
    assert chi == 2 and not loops


def test_closed_mesh_unchanged():
    V, F = sphere(1)
    Vc, Fc = fill_holes(V, F)
    assert np.array_equal(Vc, V) and np.array_equal(Fc, F)


def _grid(n: int = 15) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    return V, F


@pytest.mark.parametrize("shape", ["planar grid", "shallow cap"])
def test_flat_open_surface_gets_a_dome(shape):
    """A flat or shallow open surface: the membrane would fold 180° onto it (dp and fan fail the
    fold check), so the patch is inflated into a dome; the closed part maps with 0 flips."""
    if shape == "planar grid":
        V, F = _grid()
    else:
        m = trimesh.creation.icosphere(3)
        sub = m.submesh([np.flatnonzero(m.vertices[m.faces].mean(1)[:, 2] > 0.9)], append=True)
        V, F = np.asarray(sub.vertices), np.asarray(sub.faces, dtype=np.int64)
    Vc, Fc, info = fill_holes(V, F, return_info=True)
    assert info["loops"][0]["method"] == "dome"
    assert _fold_score(Vc, Fc, len(F)) >= FOLD_COS
    assert np.array_equal(Vc[:len(V)], V) and np.array_equal(Fc[:len(F)], F)
    assert euler_characteristic(Fc, len(Vc)) == 2 and not len(boundary_loops(Fc, len(Vc)))
    assert map_quality(Vc, Fc, spherical_map(Vc, Fc).sphere)["flips"] == 0
