"""The tiny procedural templates parameterise in strict mode with 0 flipped faces (SPEC §2.1, §3.3).

Flips are counted exactly as ``parameterize`` validates them: det(s_i, s_j, s_k) ≤ 0 in face order
over every face of every closed part (template faces and hole-fill faces)."""
from __future__ import annotations

import numpy as np
import pytest

from data_pipelines.parameterize import parameterize
from data_pipelines.spherical import face_dets
from data_pipelines.synthetic import generate


@pytest.mark.parametrize("name,parts", [("synth_face", None), ("synth_body", 6), ("synth_body", 10)])
def test_tiny_template_maps_without_flips(name, parts):
    ds = generate(name, "tiny", 0) if parts is None else generate(name, "tiny", 0, parts=parts)
    p = parameterize(ds.template_V, ds.F, ds.labels, ds.part_names)  # strict: raises on any flip
    assert [q["name"] for q in p.quality] == ds.part_names
    for q, c in zip(p.quality, p.parts):
        det = face_dets(c.sphere, c.F)
        assert np.isfinite(c.sphere).all() and int((det <= 0).sum()) == 0 == q["flips"], q["name"]
        assert q["centroid_norm"] < 1e-8, q["name"]
    assert np.isfinite(p.sphere).all() and (p.part >= 0).all()


def test_body_cut_repair_stays_near_its_plane():
    """A valence-4 zigzag vertex on a cut (an ear in either part) is repaired by pulling only the
    child neighbour nearest the cut plane, not by a cascade down the limb (full/10 right ankle:
    a cascade down the heel gave a loop hole filling could not close without a fold)."""
    from data_pipelines.synthetic.body import PARTS10, clean_labels

    M, R = 10, 9  # tube: M around, R rings; ring spacing 1 in depth units
    vid = lambda i, j: (i % M) + M * j
    F = np.array([f for j in range(R - 1) for i in range(M)
                  for f in ([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)], [vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)])])

    def flip(F, u, v):  # edge (u, v) → the other diagonal of its two faces, orientation kept
        a, b = [k for k, f in enumerate(F) if u in f and v in f]
        c, d = (int(next(x for x in F[k] if x not in (u, v))) for k in (a, b))
        fa = F[a].tolist()
        uv = fa[(fa.index(u) + 1) % 3] == v
        F[a], F[b] = ([c, u, d], [d, v, c]) if uv else ([c, v, d], [d, u, c])

    i0, j0 = 3, 4
    flip(F, vid(i0, j0), vid(i0 + 1, j0 + 1))
    flip(F, vid(i0 - 1, j0 - 1), vid(i0, j0))  # vertex (i0, j0) now has valence 4
    n = M * R
    ring, around = np.arange(n) // M, np.arange(n) % M
    depth = ring - 3.5 + 0.3 * np.cos(2 * np.pi * (around - i0) / M)  # slanted cut plane
    depth[vid(i0 - 1, j0)], depth[vid(i0, j0)] = -0.05, 0.1           # zigzag: leg, foot, foot, leg
    leg, foot = PARTS10.index("right_leg"), PARTS10.index("right_foot")
    lab = np.where(depth > 0, foot, leg)
    assert len(set(F[(F == vid(i0, j0)).any(1)].ravel())) == 5
    new = clean_labels(F, lab, n, PARTS10, depth=depth)
    moved = np.flatnonzero(new != lab)
    assert len(moved) and (new[moved] == leg).all() and depth[moved].max() < 1.0  # within a ring
    old = clean_labels(F, lab, n, PARTS10)  # without depth: every child neighbour, down the tube
    assert depth[np.flatnonzero(old != lab)].max() > 1.0
