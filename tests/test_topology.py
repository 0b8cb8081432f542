"""Part splitting and topology checks (data_pipelines.topology, SPEC §3.1)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from data_pipelines.errors import UserError
from data_pipelines.topology import boundary_loops, euler_characteristic, split_parts


def ico(sub=2, shift=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(sub)
    return np.asarray(m.vertices) + np.asarray(shift), np.asarray(m.faces, dtype=np.int64)


def two_components():
    """Two spheres with interleaved vertex ids: the component holding vertex 0 is the second one."""
    Va, Fa = ico(1)
    Vb, Fb = ico(2, (3, 0, 0))
    V = np.vstack([Va, Vb])
    F = np.vstack([Fa, Fb + len(Va)])
    perm = np.random.default_rng(0).permutation(len(V))
    perm = np.r_[perm[perm >= len(Va)][:1], np.setdiff1d(perm, perm[perm >= len(Va)][:1], assume_unique=True)]
    inv = np.argsort(perm)   # new id of old vertex
    return V[perm], inv[F]


def test_components_order_and_index_maps():
    V, F = two_components()
    parts = split_parts(V, F)
    assert [p.part_id for p in parts] == [0, 1]
    assert [p.name for p in parts] == ["component0", "component1"]
    assert parts[0].vertices.min() == 0 and len(parts[0].vertices) == 162   # the 162-vertex sphere holds vertex 0
    for p in parts:
        assert np.all(np.diff(p.vertices) > 0)
        assert np.all(np.diff(p.template_faces) > 0)
        assert np.array_equal(p.vertices[p.faces], F[p.template_faces])      # same order and winding
        assert p.euler == 2 and p.boundary_loops == 0 and p.genus == 0
    assert sorted(np.concatenate([p.template_faces for p in parts]).tolist()) == list(range(len(F)))


def test_labels_split_opens_loops():
    V, F = ico(3)
    labels = np.where(V[:, 2] > 0.1, 7, 3).astype(np.int64)
    parts = split_parts(V, F, labels=labels, names={3: "bottom", 7: "top"})
    assert [p.part_id for p in parts] == [3, 7]
    assert [p.name for p in parts] == ["bottom", "top"]
    for p in parts:
        assert np.all(labels[p.vertices] == p.part_id)
        assert p.boundary_loops == 1 and p.euler == 1
    # faces straddling the two labels belong to no part
    inside = np.concatenate([p.template_faces for p in parts])
    assert len(inside) < len(F)
    # names as a list: one per label 0..max (SMPL's 10 names given for labels already merged into 2 … 6 parts
    # named the legs after hands)
    two = np.where(V[:, 2] > 0.1, 1, 0).astype(np.int64)
    assert [p.name for p in split_parts(V, F, labels=two, names=["bottom", "top"])] == ["bottom", "top"]
    with pytest.raises(UserError, match=r"part_names has 3 names for labels 0\.\.1 \(2 parts\); give one name per part"):
        split_parts(V, F, labels=two, names=["bottom", "top", "left_hand"])


def test_boundary_loop_follows_half_edges():
    V, F = ico(3)
    keep = np.abs(V[F].mean(1)[:, 2]) < 0.7
    F2 = F[keep]
    loops = boundary_loops(F2, len(V))
    assert len(loops) == 2
    he = {(int(a), int(b)) for a, b in np.concatenate([F2[:, [0, 1]], F2[:, [1, 2]], F2[:, [2, 0]]])}
    for loop in loops:
        assert loop[0] == loop.min()
        for a, b in zip(loop, np.roll(loop, -1)):
            assert (int(a), int(b)) in he and (int(b), int(a)) not in he
    assert loops[0].min() < loops[1].min()
    assert euler_characteristic(F2) == 0


def _err(V, F, match, **kw):
    with pytest.raises(UserError, match=match) as ei:
        split_parts(V, F, where="mesh.ply", **kw)
    assert str(ei.value).startswith("mesh.ply")
    return str(ei.value)


def test_rejects_genus_one():
    t = trimesh.creation.torus(1.0, 0.3, major_sections=16, minor_sections=8)
    _err(np.asarray(t.vertices), np.asarray(t.faces, dtype=np.int64), "genus 1")


def test_rejects_bad_topology():
    V, F = ico(1)
    # non-manifold edge: a third face on edge (F[0,0], F[0,1])
    V2 = np.vstack([V, [[0, 0, 3.0]]])
    msg = _err(V2, np.vstack([F, [[F[0, 0], F[0, 1], len(V)]]]), "non-manifold edges")
    assert f"({min(F[0, :2])}, {max(F[0, :2])})" in msg
    # inconsistent orientation
    Fb = F.copy()
    Fb[5] = Fb[5, ::-1]
    assert "5" in _err(V, Fb, "inconsistent face orientation")
    # bowtie: two spheres glued at one vertex
    Vb, Fbb = ico(1, (2.0, 0, 0))
    Vb = Vb - Vb[0] + V[0]
    Vg = np.vstack([V, Vb[1:]])
    Fg = np.vstack([F, np.where(Fbb == 0, 0, Fbb + len(V) - 1)])
    assert "0" in _err(Vg, Fg, "non-manifold vertices")
    # degenerate face (repeated vertex), unreferenced vertex, NaN
    Fd = F.copy()
    Fd[3, 2] = Fd[3, 1]
    assert "3" in _err(V, Fd, "degenerate")
    assert str(len(V)) in _err(np.vstack([V, [[5, 5, 5]]]), F, "unreferenced vertices")
    Vn = V.copy()
    Vn[4, 1] = np.nan
    _err(Vn, F, "non-finite")


def test_rejects_bad_labels():
    V, F = ico(1)
    _err(V, F, "shape", labels=np.zeros(len(V) - 1, dtype=np.int64))
    _err(V, F, "integers", labels=np.zeros(len(V), dtype=np.float32))
    lab = np.zeros(len(V), dtype=np.int64)
    lab[0] = 1      # a label with a single vertex has no face
    _err(V, F, "in no face", labels=lab)


def test_split_speed_40k(capsys):
    V, F = ico(6)
    t = time.perf_counter()
    parts = split_parts(V, F)
    dt = time.perf_counter() - t
    assert len(parts) == 1 and parts[0].euler == 2
    with capsys.disabled():
        print(f"\n[topology] split_parts on {len(V)} vertices: {dt:.3f} s")


def test_errors_in_a_later_part_name_template_ids():
    """A part's topology errors name the ids of the file (template vertex and face ids), not the
    part-local rows: the second component's flipped face and non-manifold edge are found where the
    message says."""
    Va, Fa = ico(1)
    Vb, Fb = ico(1, (3, 0, 0))
    V, F = np.vstack([Va, Vb]), np.vstack([Fa, Fb + len(Va)])
    Ff = F.copy()
    bad_face = len(Fa) + 7
    Ff[bad_face] = Ff[bad_face, ::-1]
    msg = _err(V, Ff, "inconsistent face orientation")
    assert f"part 1 (component1): inconsistent face orientation" in msg and str(bad_face) in msg
    assert "at faces 7," not in msg and not msg.endswith("faces 7")
    a, b = sorted(F[len(Fa), :2])
    V2 = np.vstack([V, [[3.0, 0, 3.0]]])
    msg = _err(V2, np.vstack([F, [[a, b, len(V)]]]), "non-manifold edges")
    assert f"({a}, {b})" in msg and a >= len(Va)
