"""Tests of the procedural datasets (SPEC §2.1): determinism, sizes, structure, realism,
smoothness and the continuous ground truth. Structure is checked with igl / scipy directly."""
from __future__ import annotations

import igl
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from data_pipelines.errors import UserError
from data_pipelines.synthetic import generate


@pytest.fixture(scope="module")
def face_tiny():
    return generate("synth_face", "tiny", 0)


@pytest.fixture(scope="module")
def body_tiny():
    return generate("synth_body", "tiny", 0)


# ----------------------------------------------------------------------------- helpers

def _compact(V, F):
    used = np.unique(F)
    remap = -np.ones(len(V), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def _components(F, n):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    return connected_components(A, directed=False)


def _surface_stats(V, F):
    """(components, χ, boundary loop lengths, genus) of one mesh, plus manifold checks."""
    V, F = _compact(V, F)
    F = np.ascontiguousarray(F, dtype=np.int64)
    nc, _ = _components(F, len(V))
    assert igl.is_edge_manifold(F), "not edge-manifold"
    assert np.all(igl.is_vertex_manifold(F)), "not vertex-manifold"
    # consistent orientation: every directed edge used at most once
    D = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    assert len(np.unique(D, axis=0)) == len(D), "inconsistent face orientation"
    assert igl.doublearea(V, F).min() > 1e-10, "degenerate face"
    chi = int(igl.euler_characteristic(F))
    loops = [len(l) for l in igl.boundary_loop_all(F)]
    genus = (2 - chi - len(loops)) / 2
    return nc, chi, loops, genus


def _expected_loops(name):
    if name == "torso":
        return 5
    if name == "head" or name.endswith("hand") or name.endswith("foot"):
        return 1
    return None  # arms / legs: 1 with 6 parts, 2 with 10


# ----------------------------------------------------------------------------- determinism / API

@pytest.mark.parametrize("name", ["synth_face", "synth_body"])
def test_deterministic_and_seed_dependent(name):
    a, b, c = generate(name, "tiny", 3), generate(name, "tiny", 3), generate(name, "tiny", 4)
    ids = [0, 7, len(a) - 1]
    assert a.frames(ids).tobytes() == b.frames(ids).tobytes()
    assert a.params == b.params and a.sequence_names == b.sequence_names
    assert np.array_equal(a.frame_sequence, b.frame_sequence) and np.array_equal(a.frame_index, b.frame_index)
    # template is part of the generator (seed-independent); the variation is not
    assert np.array_equal(a.template_V, c.template_V) and np.array_equal(a.F, c.F)
    k = min(len(a), len(c)) - 1
    assert np.abs(a.frames([k]) - c.frames([k])).max() > 1e-4


def test_frames_streamable_subset_matches(face_tiny):
    allf = face_tiny.frames()
    assert allf.dtype == np.float32 and allf.shape == (len(face_tiny), len(face_tiny.template_V), 3)
    ids = [11, 3, 150]
    assert np.array_equal(face_tiny.frames(ids), allf[ids])
    with pytest.raises(UserError):
        face_tiny.frames([len(face_tiny)])


def test_bad_arguments():
    with pytest.raises(UserError):
        generate("synth_hand", "tiny", 0)
    with pytest.raises(UserError):
        generate("synth_face", "huge", 0)
    with pytest.raises(UserError):
        generate("synth_body", "tiny", 0, parts=7)
    with pytest.raises(UserError):
        generate("synth_face", "tiny", -1)


def test_sequence_bookkeeping(face_tiny, body_tiny):
    for ds, sep in ((face_tiny, "id"), (body_tiny, "subject")):
        assert len(ds.frame_sequence) == len(ds.frame_index) == ds.params["frames"]
        assert all(n.startswith(sep) and "/" in n for n in ds.sequence_names)
        assert ds.frame_sequence.max() == len(ds.sequence_names) - 1
        starts = np.flatnonzero(ds.frame_index == 0)
        assert len(starts) == len(ds.sequence_names)
        assert np.all(np.diff(ds.frame_sequence) >= 0)
    assert "id00/mouth_open" in face_tiny.sequence_names
    assert "subject01/jumping_jacks" in body_tiny.sequence_names
    import json

    json.dumps(face_tiny.params), json.dumps(body_tiny.params)  # JSON-serialisable for the manifest


# ----------------------------------------------------------------------------- sizes (SPEC §2.1)

@pytest.mark.parametrize("name", ["synth_face", "synth_body"])
def test_sizes(name):
    tiny, small = generate(name, "tiny", 0), generate(name, "small", 0)
    assert len(tiny.template_V) <= 600 and len(tiny) <= 200
    assert 1000 <= len(small.template_V) <= 1500 and 900 <= len(small) <= 1100
    full = generate(name, "full", 0)  # template + bookkeeping only; no frame is computed
    if name == "synth_face":
        assert len(full.template_V) == 5023  # COMA
        assert full.params["component_vertices"] == [3931, 546, 546]
        assert 18_000 <= len(full) <= 23_000 and len(full.sequence_names) == 144
    else:
        assert len(full.template_V) == 6890 and len(full.F) == 13776  # DFAUST / SMPL
        assert 35_000 <= len(full) <= 45_000 and len(full.sequence_names) == 130
        assert _surface_stats(full.template_V, full.F)[:3] == (1, 2, [])


# ----------------------------------------------------------------------------- structure

@pytest.mark.parametrize("size", ["tiny", "small"])
def test_face_structure(size):
    ds = generate("synth_face", size, 0)
    V, F = ds.template_V, ds.F
    nc, lab = _components(F, len(V))
    assert nc == 3 and ds.labels is None
    assert ds.part_names == ["head", "left_eye", "right_eye"]
    first = [int(np.flatnonzero(lab == k).min()) for k in range(nc)]
    order = np.argsort(first)
    stats = []
    for k in order:
        fm = lab[F[:, 0]] == k
        stats.append(_surface_stats(V, F[fm]))
    head, left, right = stats
    assert head[0] == 1 and head[1] == 0 and len(head[2]) == 2 and head[3] == 0  # mouth + neck
    for eye in (left, right):
        assert eye[:3] == (1, 2, []) and eye[3] == 0  # closed genus 0
    # left eye on +x (subject's left), right eye on -x
    assert V[lab == order[1]][:, 0].mean() > 0 > V[lab == order[2]][:, 0].mean()


def test_face_realistic_and_denser_on_face(face_tiny):
    V, F = face_tiny.template_V, face_tiny.F
    head = F[(face_tiny.model.face_comp == 0)]
    width = np.ptp(V[np.unique(head)][:, 0])
    assert 0.16 <= width <= 0.20  # metres
    assert 0.2 <= np.ptp(V[:, 1]) <= 0.35
    L = igl.edge_lengths(V, head).mean(1)
    cz = V[head].mean(1)[:, 2]
    assert L[cz > 0.04].mean() < 0.8 * L[cz < -0.04].mean()  # face denser than scalp
    eyes = V[face_tiny.model.comp > 0]
    r = np.linalg.norm(eyes - eyes.mean(0), axis=1)  # both eyes together: spread ≈ eye distance
    assert 0.005 < np.linalg.norm(V[face_tiny.model.comp == 1] - V[face_tiny.model.comp == 1].mean(0), axis=1).max() < 0.02
    assert r.max() < 0.06


@pytest.mark.parametrize("parts", [6, 10])
def test_body_structure_and_parts(parts):
    ds = generate("synth_body", "tiny", 0, parts=parts)
    V, F, lab = ds.template_V, ds.F, ds.labels
    assert _surface_stats(V, F)[:3] == (1, 2, [])  # one closed genus-0 surface
    assert len(ds.part_names) == parts and lab.shape == (len(V),)
    assert set(np.unique(lab)) == set(range(parts))
    for l, name in enumerate(ds.part_names):
        fm = (lab[F] == l).all(1)
        nc, chi, loops, genus = _surface_stats(V, F[fm])
        assert nc == 1 and genus == 0, name
        exp = _expected_loops(name)
        if exp is None:
            exp = 1 if parts == 6 else 2
        assert len(loops) == exp, (name, loops)
        # every vertex of the part lies on one of its faces (no stray labels)
        assert set(np.unique(F[fm])) == set(np.flatnonzero(lab == l)), name
        if name != "torso":  # no lone "ear" face across a cut (jagged loops fold hole patches)
            assert np.bincount(F[fm].ravel())[np.flatnonzero(lab == l)].min() >= 2, name


def test_body_realistic(body_tiny):
    V = body_tiny.template_V
    assert 1.6 <= np.ptp(V[:, 1]) <= 1.8 and abs(V[:, 1].min()) < 0.02
    # thin limbs: the wrist / ankle cross-sections are a few cm across
    for y0, xlo in ((0.1, 0.08),):
        band = V[(np.abs(V[:, 1] - 0.12) < 0.02) & (V[:, 0] > xlo)]
        assert np.ptp(band[:, 0]) < 0.1
    X = body_tiny.frames(np.arange(0, len(body_tiny), 7))
    assert np.all((X[:, :, 1].max(1) - X[:, :, 1].min(1)) > 1.2)
    assert np.all(X[:, :, 1].min(1) > -0.03)  # grounded: feet on the floor, never below


# ----------------------------------------------------------------------------- variation / smoothness

@pytest.mark.parametrize("name", ["synth_face", "synth_body"])
def test_sequences_smooth(name):
    ds = generate(name, "tiny", 1)
    for s in range(0, len(ds.sequence_names), 3):
        X = ds.frames(np.flatnonzero(ds.frame_sequence == s)).astype(np.float64)
        step = np.linalg.norm(np.diff(X, axis=0), axis=2).max()
        rng = np.linalg.norm(X - X[:1], axis=2).max()
        assert rng > 1e-3, ds.sequence_names[s]
        assert step < 0.4 * rng, (ds.sequence_names[s], step, rng)


# Closest pair of frames (max-abs vertex difference), measured at tiny seed 0 (generator 3): face
# 0.069 mm (seeds 0-5: ≥ 0.052 mm; a near-neutral frame of one sequence vs the end of another of
# the same identity: the drift acts on the jaw and on 12.5 mm eyeballs, 1° ≈ 0.22 mm there), body
# 2.2 mm (seeds 0-3: ≥ 2.2 mm; frames 0 / 1 of a sequence, where only the stance drift moves;
# different sequences ≥ 19 mm apart). Thresholds ≈ 1/3 and 1/2 of that: far above float32 rounding
# (~0.1 µm) and generator v2's bit-identical duplicates (palindromes, shared rest / neutral frames).
@pytest.mark.parametrize("name, min_diff", [("synth_face", 2e-5), ("synth_body", 1e-3)])
def test_no_duplicate_or_near_identical_frames(name, min_diff, face_tiny, body_tiny):
    ds = face_tiny if name == "synth_face" else body_tiny
    X = ds.frames()
    assert len({x.tobytes() for x in X}) == len(X)  # every frame distinct (float32 bytes)
    Y = X.reshape(len(X), -1).astype(np.float64)
    closest = min(np.abs(Y[i + 1:] - Y[i]).max(1).min() for i in range(len(Y) - 1))
    assert closest > min_diff, (name, closest)


@pytest.mark.parametrize("size", ["tiny", "small"])
def test_face_frames_fold_free(size):
    """At every sequence peak no face of the head turns over (jaw / fields are gentle enough)."""
    ds = generate("synth_face", size, 0)
    V, F = ds.template_V, ds.F
    n0 = igl.per_face_normals(V, F, np.array([0.0, 0.0, 1.0]))
    peaks = [int(np.flatnonzero(ds.frame_sequence == s)[(ds.frame_sequence == s).sum() // 2]) for s in range(len(ds.sequence_names))]
    X = ds.frames(peaks).astype(np.float64)
    for k, x in enumerate(X):
        n = igl.per_face_normals(x, F, np.array([0.0, 0.0, 1.0]))
        assert (n * n0).sum(1).min() > 0.0, ds.sequence_names[k]


# LBS folds: a face is folded when its posed normal points against its rest normal carried by its
# dominant bone's map (A⁻ᵀ n; the raw rest normal would also count rigid turns > 90°, e.g. a forearm
# swung up by shoulder + elbow). Generator 3 with 5 cm-wide weights folded 7 / 17 face-frames at tiny
# seeds 0 / 1 (armpits, groin; 34 / 77 at small); with the wide, side-gated weights and the soft
# shoulder limit the smallest dot is 0.19 / 0.18 (tiny seeds 0-19: ≥ 0.07; small seeds 0-3: ≥ 0.27).
@pytest.mark.parametrize("seed", [0, 1])
def test_body_frames_fold_free(seed, body_tiny):
    from data_pipelines.synthetic.body import skin_weights

    ds = body_tiny if seed == 0 else generate("synth_body", "tiny", seed)
    V, F = ds.template_V, ds.F
    unit = lambda n: n / np.linalg.norm(n, axis=-1, keepdims=True)
    n0 = unit(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]))
    dom = skin_weights(V)[F].mean(1).argmax(1)
    X = ds.frames().astype(np.float64)
    worst = []
    for i, x in enumerate(X):
        A, _ = ds.model.bone_transforms(i)
        ref = unit(np.einsum("fji,fj->fi", np.linalg.inv(A)[dom], n0))
        n = unit(np.cross(x[F[:, 1]] - x[F[:, 0]], x[F[:, 2]] - x[F[:, 0]]))
        worst.append((n * ref).sum(1).min())
    i = int(np.argmin(worst))
    assert worst[i] > 0.1, (ds.sequence_names[ds.frame_sequence[i]], int(ds.frame_index[i]), worst[i])


def test_face_identity_and_expression_magnitudes(face_tiny):
    ds = face_tiny
    V = ds.template_V
    head = ds.model.comp == 0
    starts = [int(np.flatnonzero(ds.frame_sequence == s)[0]) for s in range(len(ds.sequence_names))]
    X0 = ds.frames(starts)  # intensity 0 at the start of a sequence: identity only
    rms = np.sqrt(((X0[:, head] - V[head]) ** 2).sum(2).mean(1))
    assert np.all((rms > 0.003) & (rms < 0.015))  # ≈ 5–10 mm identity offsets
    seq = ds.sequence_names.index("id00/mouth_open")
    ids = np.flatnonzero(ds.frame_sequence == seq)
    mid = ds.frames([ids[len(ids) // 2]])[0]
    lower = head & (V[:, 1] < ds.model.lm["mouth"][1] - 0.02) & (V[:, 2] > 0.05)
    assert (X0[seq][lower, 1] - mid[lower, 1]).mean() > 0.004  # jaw drops


# ----------------------------------------------------------------------------- continuous ground truth

@pytest.mark.parametrize("name", ["synth_face", "synth_body"])
def test_evaluate_consistent_continuous_nonlinear(name, face_tiny, body_tiny):
    ds = face_tiny if name == "synth_face" else body_tiny
    V, F = ds.template_V, ds.F
    frames = np.array([0, len(ds) // 2 + 3, len(ds) - 5])
    X = ds.frames(frames)
    # 1) one-hot bary at every corner of every face == frames at that vertex
    fid = np.repeat(np.arange(len(F)), 3)
    bary = np.tile(np.eye(3), (len(F), 1))
    G = ds.evaluate(frames, fid, bary)
    assert G.dtype == np.float64 and G.shape == (3, 3 * len(F), 3)
    assert np.abs(G - X[:, F.reshape(-1)]).max() < 2e-6
    # 2) continuity across faces: an edge midpoint evaluated from both adjacent faces agrees
    E = igl.triangle_triangle_adjacency(F)[0]
    f1 = np.flatnonzero(E[:, 0] >= 0)[:50]  # faces whose edge (F[:,0], F[:,1]) is interior
    f2 = E[f1, 0]
    a, b = F[f1, 0], F[f1, 1]
    b1 = np.zeros((50, 3))
    b1[:, 0] = b1[:, 1] = 0.5
    b2 = (F[f2] == a[:, None]) * 0.5 + (F[f2] == b[:, None]) * 0.5
    assert np.allclose(b2.sum(1), 1.0)
    assert np.abs(ds.evaluate(frames, f1, b1) - ds.evaluate(frames, f2, b2)).max() < 1e-9
    # small bary perturbation → small change (no jumps inside a face)
    c = np.full((len(F), 3), 1 / 3)
    d = c + np.array([1e-5, -1e-5, 0.0])
    diff = np.abs(ds.evaluate(frames, np.arange(len(F)), c) - ds.evaluate(frames, np.arange(len(F)), d)).max()
    assert diff < 1e-5
    # 3) non-linear: the deformed centroid is not the mean of the deformed corners
    G = ds.evaluate(frames, np.arange(len(F)), c)
    lin = X[:, F].astype(np.float64).mean(2)
    assert np.abs(G - lin).max() > 2e-5
