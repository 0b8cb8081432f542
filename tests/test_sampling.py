"""SR sampling and point location on the sphere (SPEC §3.5)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from data_pipelines.errors import UserError
from data_pipelines.sampling import (
    HullError, Locator, SRSample, SuperResolutionSampler, hull_triangulation, locate, scaled_points,
)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_sphere(n, seed=0):
    return unit(np.random.default_rng(seed).normal(size=(n, 3)))


def icosphere(subdivisions):
    import trimesh

    return np.asarray(trimesh.creation.icosphere(subdivisions).vertices, dtype=np.float64)


@pytest.fixture(scope="module")
def tri1000():
    P = random_sphere(1000, 1)
    return P, hull_triangulation(P)


# --------------------------------------------------------------------------- hull
def check_triangulation(P, F):
    n = len(P)
    assert F.shape == (2 * n - 4, 3) and F.dtype == np.int64
    assert len(np.unique(F)) == n
    det = np.einsum("ij,ij->i", P[F[:, 0]], np.cross(P[F[:, 1]], P[F[:, 2]]))
    assert (det > 0).all()
    # closed, consistently oriented: every directed edge exactly once, its reverse exactly once
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    code = e[:, 0] * n + e[:, 1]
    assert len(np.unique(code)) == len(code)
    assert np.isin(e[:, 1] * n + e[:, 0], code).all()


@pytest.mark.parametrize("n", [5, 50, 1000])
def test_hull_random(n):
    P = random_sphere(n, n)
    check_triangulation(P, hull_triangulation(P))
    tet = unit(np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float))
    check_triangulation(tet, hull_triangulation(tet))


@pytest.mark.parametrize("sub", [1, 2, 3])
def test_hull_cocircular(sub):
    P = icosphere(sub)                       # many co-circular 4-tuples
    check_triangulation(P, hull_triangulation(P))
    octa = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    check_triangulation(octa, hull_triangulation(octa))
    cube = unit(np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float))
    check_triangulation(cube, hull_triangulation(cube))


def test_hull_failures():
    with pytest.raises(HullError, match="at least 4"):
        hull_triangulation(random_sphere(3))
    P = random_sphere(20)
    with pytest.raises(HullError, match="coincide|not hull vertices"):
        hull_triangulation(np.concatenate([P, P[:1]]))
    hemi = random_sphere(30)
    hemi[:, 2] = np.abs(hemi[:, 2]) + 0.1
    with pytest.raises(HullError, match="hemisphere"):
        hull_triangulation(unit(hemi))


# --------------------------------------------------------------------------- locate
def test_round_trip(tri1000):
    P, F = tri1000
    rng = np.random.default_rng(2)
    f = rng.integers(0, len(F), 20000)
    lam = rng.dirichlet(np.ones(3), len(f))
    q = unit((P[F[f]] * lam[..., None]).sum(1))
    fid, got = locate(P, F, q)
    inner = lam.min(1) > 1e-6                                   # unambiguous (not on an edge)
    np.testing.assert_array_equal(fid[inner], f[inner])
    np.testing.assert_allclose(got[inner], lam[inner], atol=1e-10, rtol=0)
    # everywhere (edges included): the located weights reproduce the direction
    np.testing.assert_allclose(unit((P[F[fid]] * got[..., None]).sum(1)), q, atol=1e-12)


def test_every_query_located(tri1000):
    P, F = tri1000
    q = np.concatenate([random_sphere(20000, 3), P, -P, unit(P[F].sum(1)), unit(P[F[:, :2]].sum(1))])
    fid, lam = locate(P, F, q)
    assert fid.min() >= 0 and fid.max() < len(F)
    assert lam.min() >= -1e-12
    np.testing.assert_allclose(lam.sum(1), 1.0, atol=1e-12)
    # the found face really contains q: all signed volumes against its edge planes ≥ 0
    a, b, c = (P[F[fid, k]] for k in range(3))
    qn = unit(q)
    vols = np.stack([np.einsum("ij,ij->i", qn, np.cross(b, c)), np.einsum("ij,ij->i", qn, np.cross(c, a)),
                     np.einsum("ij,ij->i", qn, np.cross(a, b))], 1)
    assert vols.min() > -1e-12
    np.testing.assert_allclose(unit((P[F[fid]] * lam[..., None]).sum(1)), qn, atol=1e-12)


def test_fast_path_equals_brute_force(tri1000):
    P, F = tri1000
    q = random_sphere(10000, 4)
    L = Locator(P, F)
    f1, l1 = L.locate(q)
    f2, l2 = L.brute_force(q)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_allclose(l1, l2, atol=1e-12)


def test_locate_small_and_skinny():
    # few points: k candidates > number of faces; crowded/skinny faces near a cluster
    P = random_sphere(6, 5)
    F = hull_triangulation(P)
    fid, lam = locate(P, F, random_sphere(500, 6))
    assert lam.min() >= 0 and np.allclose(lam.sum(1), 1)
    rng = np.random.default_rng(7)
    cluster = unit(np.array([1.0, 0, 0]) + 1e-3 * rng.normal(size=(200, 3)))
    P = np.concatenate([cluster, random_sphere(50, 8)])
    F = hull_triangulation(P)
    q = np.concatenate([unit(np.array([1.0, 0, 0]) + 2e-3 * rng.normal(size=(3000, 3))), random_sphere(3000, 9)])
    L = Locator(P, F)
    f1, l1 = L.locate(q)
    f2, _ = L.brute_force(q)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_allclose(unit((P[F[f1]] * l1[..., None]).sum(1)), unit(q), atol=1e-10)


def test_locate_speed(tri1000):
    """Goal: 10^5 queries on a 1,000-point triangulation in < 0.2 s (printed, not asserted)."""
    P, F = tri1000
    q = random_sphere(100000, 10)
    locate(P, F, q[:1000])  # warm-up
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        locate(P, F, q)
        best = min(best, time.perf_counter() - t0)
    print(f"\nlocate: 1e5 queries on 1000 points ({len(F)} faces): {best:.3f} s (incl. KD-tree build)")


# --------------------------------------------------------------------------- sampler
def parted_sphere(sizes=(3931, 546, 546), seed=11):
    part = np.repeat(np.arange(len(sizes)), sizes)
    return part, random_sphere(len(part), seed)


def test_scaled_points():
    assert scaled_points(1000, 5023, "face") == 1000
    assert scaled_points(1000, 6890, "body") == 1000
    assert scaled_points(500, 600, "face") == 60
    assert scaled_points(1500, 1200, "body") == 261
    assert scaled_points(1000, 600, 6000) == 100
    with pytest.raises(UserError):
        scaled_points(1000, 600, "hand")


def test_counts_fixed_per_part():
    part, sph = parted_sphere()
    S = SuperResolutionSampler(part, sph)
    np.testing.assert_array_equal(S.counts(1000), [783, 109, 109])
    np.testing.assert_array_equal(S.counts(20), [16, 4, 4])        # at least 4 per part
    np.testing.assert_array_equal(S.counts(10 ** 6), [3931, 546, 546])


@pytest.mark.parametrize("subset", ["per_batch", "per_mesh"])
def test_sample_structure(subset):
    part, sph = parted_sphere()
    S = SuperResolutionSampler(part, sph)
    B = 3
    s = S.sample(1000, B, np.random.default_rng(0), subset=subset)
    counts = S.counts(1000)
    assert isinstance(s, SRSample)
    np.testing.assert_array_equal(s.part_offsets, np.r_[0, np.cumsum(counts)])
    assert s.sample_ids.shape == (B, counts.sum()) and s.tri.shape == (B, len(part), 3) == s.bary.shape
    np.testing.assert_array_equal(s.query_ids, np.arange(len(part)))
    assert s.bary.min() >= -1e-12
    np.testing.assert_allclose(s.bary.sum(-1), 1.0, atol=1e-12)
    for b in range(B):
        sid = s.sample_ids[b]
        for p in range(3):
            seg = sid[s.part_offsets[p]:s.part_offsets[p + 1]]
            assert (part[seg] == p).all() and (np.diff(seg) > 0).all()   # own part, ascending
        assert (part[sid[s.tri[b]]] == part[:, None]).all()              # triangles never cross parts
        rec = unit((sph[sid[s.tri[b]]] * s.bary[b][..., None]).sum(1))
        np.testing.assert_allclose(rec, sph, atol=1e-10)                 # exact central weights
        # sampled vertices: one-hot weight on themselves
        w, t = s.bary[b, sid], s.tri[b, sid]
        assert (w.max(1) == 1.0).all() and (np.sort(w, 1)[:, :2] == 0.0).all()
        np.testing.assert_array_equal(sid[t[np.arange(len(sid)), w.argmax(1)]], sid)
    same = all((s.sample_ids[b] == s.sample_ids[0]).all() for b in range(B))
    assert same == (subset == "per_batch")


def test_sampler_deterministic():
    part, sph = parted_sphere((300, 60, 60))
    S = SuperResolutionSampler(part, sph)
    a = S.sample(100, 2, np.random.default_rng(5), subset="per_mesh")
    b = S.sample(100, 2, np.random.default_rng(5), subset="per_mesh")
    c = S.sample(100, 2, np.random.default_rng(6), subset="per_mesh")
    for x, y in ((a.sample_ids, b.sample_ids), (a.tri, b.tri), (a.bary, b.bary)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.sample_ids, c.sample_ids)


def test_queries_subset_and_free_directions():
    part, sph = parted_sphere((300, 60, 60))
    S = SuperResolutionSampler(part, sph)
    q = np.array([5, 310, 419, 0])
    s = S.sample(100, 2, np.random.default_rng(1), subset="per_mesh", queries=q)
    np.testing.assert_array_equal(s.query_ids, q)
    assert s.tri.shape == (2, 4, 3)
    dirs = random_sphere(2000, 12)
    qpart = np.random.default_rng(13).integers(0, 3, len(dirs))
    d = S.locate_queries(s, qpart, dirs)
    assert d.tri.shape == (2, 2000, 3) and (d.query_ids == -1).all()
    np.testing.assert_array_equal(d.sample_ids, s.sample_ids)
    for b in range(2):
        sid = s.sample_ids[b]
        assert (part[sid[d.tri[b]]] == qpart[:, None]).all()
        np.testing.assert_allclose(unit((sph[sid[d.tri[b]]] * d.bary[b][..., None]).sum(1)), dirs, atol=1e-10)
    t = s.to_torch()
    assert tuple(t.tri.shape) == (2, 4, 3) and str(t.bary.dtype) == "torch.float64"


def test_sampler_tiny_parts_and_errors():
    rng = np.random.default_rng(0)
    tet = unit(np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float))
    part = np.r_[np.zeros(40, int), np.ones(4, int)]
    sph = np.concatenate([random_sphere(40, 2), tet])
    s = SuperResolutionSampler(part, sph).sample(8, 1, rng)
    assert np.diff(s.part_offsets).tolist() == [7, 4]
    hemi = random_sphere(50, 3)
    hemi[:, 2] = np.abs(hemi[:, 2]) + 0.2
    with pytest.raises(UserError, match="part 0"):
        SuperResolutionSampler(np.zeros(50, int), unit(hemi), max_redraws=5).sample(10, 1, rng)
    with pytest.raises(UserError, match="part 1"):
        SuperResolutionSampler(np.r_[np.zeros(10, int), np.ones(3, int)], random_sphere(13))
    with pytest.raises(UserError, match="subset"):
        SuperResolutionSampler(part, sph).sample(8, 1, rng, subset="global")
