"""Super-resolution sampling and point location on the sphere (SPEC §3.5).

* ``hull_triangulation`` — the 3-D convex hull of unit-sphere points is their spherical Delaunay
  triangulation (2n − 4 faces); every face is oriented outward, det(a, b, c) > 0.
* ``locate`` — containing spherical triangle and **central (gnomonic) barycentric weights** of
  query directions: with n = a×b + b×c + c×a,
  λ_a = q·(b×c)/(q·n), λ_b = q·(c×a)/(q·n), λ_c = q·(a×b)/(q·n)
  (the planar barycentrics of the point where the ray through q meets the chordal triangle's
  plane; all ≥ 0 exactly when q lies in the spherical triangle, continuous across edges;
  ``notes/spherical_param.md`` §5.2). The reference code instead takes the orthogonal foot point
  on the nearest hull facet, which differs by O(h²) near edges.
* ``SuperResolutionSampler`` — per-part random vertex subsets with **fixed per-part counts**
  (``counts``), one hull per part, and the located triangle + weights of every query.

Differences from the reference code (``notes/reference_code.md`` §1.3), on purpose: the reference
draws ``n`` template vertices globally (``randperm(V)[:n]``), so per-part counts vary randomly from
batch to batch; here each part gets ``max(4, round(n·|part|/V))`` points (capped at the part
size) — the same counts for every mesh, which lets one batch carry a different subset per mesh
(``subset="per_mesh"``) with rectangular arrays. ``subset="per_batch"`` (one subset for the whole
batch) is the reference behaviour. A part's subset is redrawn (same generator, deterministic) when
its hull does not contain the sphere centre (all points in one hemisphere — only likely for parts
with very few points), because then no spherical triangulation by minor-arc triangles exists.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from data_pipelines.errors import UserError

#: full-size template vertex counts the nominal point counts refer to (SPEC §3.5)
REFERENCE_VERTICES = {"face": 5023, "body": 6890}
#: a candidate face is accepted when its smallest weight is ≥ −ACCEPT (then clipped to 0)
ACCEPT = 1e-10


class HullError(ValueError):
    """The points do not give a valid spherical triangulation (too few, duplicates, hemisphere)."""


def scaled_points(nominal: int, n_vertices: int, reference: str | int = "face") -> int:
    """Actual SR point count for a template: ``round(nominal · V / V_ref)`` (half up).

    ``reference`` is ``"face"`` (5,023, COMA) or ``"body"`` (6,890, DFAUST) or a vertex count.
    """
    ref = REFERENCE_VERTICES.get(reference) if isinstance(reference, str) else int(reference)
    if not ref:
        raise UserError(f"task: field 'reference' must be one of {sorted(REFERENCE_VERTICES)} or a vertex count, got {reference!r}")
    return int(np.floor(nominal * n_vertices / ref + 0.5))


# ---------------------------------------------------------------------------------------------
# hull
# ---------------------------------------------------------------------------------------------
def _det(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def hull_triangulation(points) -> np.ndarray:
    """Spherical Delaunay triangulation of unit-sphere points via their 3-D convex hull.

    Returns (2n − 4, 3) int64 faces with det(a, b, c) > 0 (outward). Co-circular inputs
    (icospheres, symmetric samples) that make Qhull merge facets or drop points are retried with
    joggled input (``QJ``). Raises ``HullError`` for fewer than 4 points, non-finite or
    coincident points, or points whose hull does not contain the centre (all in a hemisphere).
    """
    from scipy.spatial import ConvexHull, QhullError

    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise HullError(f"points must be (n, 3), got shape {P.shape}")
    n = len(P)
    if n < 4:
        raise HullError(f"need at least 4 points on the sphere for a triangulation, got {n}")
    if not np.isfinite(P).all():
        raise HullError("points contain NaN/Inf")
    P = P / np.linalg.norm(P, axis=1, keepdims=True)
    last = "?"
    for options in ("Qt", "QJ"):
        try:
            hull = ConvexHull(P, qhull_options=options)
        except QhullError as exc:
            last = f"Qhull failed ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
            continue
        F = np.ascontiguousarray(hull.simplices, dtype=np.int64)
        if len(np.unique(F)) != n:
            missing = np.setdiff1d(np.arange(n), F.ravel())
            last = f"{len(missing)} points are not hull vertices (duplicates?), first {int(missing[0])}"
            continue
        d = _det(P, F)
        F[d < 0] = F[d < 0][:, ::-1]
        d = np.abs(d)
        if len(F) != 2 * n - 4 or (d <= 1e-15 * d.max()).any():
            last = f"{len(F)} faces instead of {2 * n - 4} or zero-volume faces (degenerate input)"
            continue
        # the origin must be strictly inside the hull, otherwise det-orientation ≠ outward
        if not (hull.equations[:, 3] < -1e-12).all():
            raise HullError("the points lie in one hemisphere: their hull does not contain the centre")
        return F
    # duplicates are the usual cause; name one pair
    from scipy.spatial import cKDTree

    pairs = cKDTree(P).query_pairs(1e-12, output_type="ndarray")
    if len(pairs):
        raise HullError(f"points {int(pairs[0, 0])} and {int(pairs[0, 1])} coincide")
    raise HullError(f"no valid spherical triangulation: {last}")


# ---------------------------------------------------------------------------------------------
# point location
# ---------------------------------------------------------------------------------------------
class Locator:
    """Precomputed point-location structure for one spherical triangulation (points, faces).

    Per face the three edge-plane normals b×c, c×a, a×b and their sum n; a ``cKDTree`` on the
    normalised face centroids. ``locate`` tests the k nearest faces of every query in one
    vectorised pass (k = 4, then 16 for leftovers) and falls back to a chunked brute force over
    all faces for the few queries that are still unresolved.
    """

    def __init__(self, points, faces):
        from scipy.spatial import cKDTree

        P = np.asarray(points, dtype=np.float64)
        P = P / np.linalg.norm(P, axis=1, keepdims=True)
        F = np.asarray(faces, dtype=np.int64)
        a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
        E = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)  # (m, 3, 3)
        self.points, self.faces = P, F
        self.E = np.concatenate([E, E.sum(1, keepdims=True)], axis=1)  # (m, 4, 3): 3 numerators + n
        cen = a + b + c
        self.tree = cKDTree(cen / np.linalg.norm(cen, axis=1, keepdims=True))

    @staticmethod
    def _best(num: np.ndarray):
        """(Q, k, 4) numerators + denominator → (best candidate (Q,), its weights (Q, 3), its score (Q,)).

        The score of a candidate is its smallest weight (−inf where q·n ≤ 0: the antipodal face).
        """
        den = num[..., 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where(den > 0, num[..., :3].min(-1) / den, -np.inf)
        best = score.argmax(1)
        r = np.arange(len(num))
        nb = num[r, best]
        return best, nb[:, :3] / nb[:, 3:4], score[r, best]

    def _score(self, q: np.ndarray, cand: np.ndarray):
        Q, k = cand.shape
        num = np.matmul(self.E[cand].reshape(Q, 4 * k, 3), q[:, :, None]).reshape(Q, k, 4)
        return self._best(num)

    def brute_force(self, queries, chunk: int = 1 << 22):
        """Reference implementation: best face among all faces (max of the smallest weight)."""
        q = _unit(queries)
        m = len(self.faces)
        Et = self.E.reshape(4 * m, 3).T
        fid = np.empty(len(q), dtype=np.int64)
        lam = np.empty((len(q), 3))
        step = max(1, chunk // (4 * m))
        for s in range(0, len(q), step):
            qq = q[s:s + step]
            fid[s:s + step], lam[s:s + step], _ = self._best((qq @ Et).reshape(len(qq), m, 4))
        return fid, _clean(lam)

    def locate(self, queries, chunk: int = 1 << 15):
        q = _unit(queries)
        Q, m = len(q), len(self.faces)
        fid = np.full(Q, -1, dtype=np.int64)
        lam = np.zeros((Q, 3))
        todo = np.arange(Q)
        for k in (4, 16):
            k = min(k, m)
            if not len(todo):
                break
            still = []
            for s in range(0, len(todo), chunk):
                idx = todo[s:s + chunk]
                # threads only pay off on large queries: per-mesh SR draws (hundreds per run) spent
                # most of their time starting threads; the result does not depend on ``workers``
                _, cand = self.tree.query(q[idx], k=k, workers=-1 if len(idx) >= 50_000 else 1)
                cand = cand.reshape(len(idx), k)
                best, l, sc = self._score(q[idx], cand)
                good = sc >= -ACCEPT
                fid[idx[good]] = cand[np.flatnonzero(good), best[good]]
                lam[idx[good]] = l[good]
                still.append(idx[~good])
            todo = np.concatenate(still) if still else todo[:0]
            if k == m:
                break
        if len(todo):
            f2, l2 = self.brute_force(q[todo])
            fid[todo], lam[todo] = f2, l2
        return fid, _clean(lam)


def _unit(queries) -> np.ndarray:
    q = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if not (np.isfinite(norm).all() and (norm > 0).all()):
        raise ValueError("query directions must be finite and non-zero")
    return q / norm


def _clean(lam: np.ndarray) -> np.ndarray:
    """Clip round-off negatives to 0 and renormalise so the weights sum to exactly ~1."""
    lam = np.clip(lam, 0.0, None)
    return lam / lam.sum(1, keepdims=True)


def locate(points, faces, queries) -> tuple[np.ndarray, np.ndarray]:
    """Containing face and central barycentric weights of each query direction.

    ``points`` (n, 3) on the unit sphere, ``faces`` (m, 3) outward-oriented (``hull_triangulation``),
    ``queries`` (Q, 3) directions (normalised internally). Returns ``face_ids`` (Q,) int64 and
    ``bary`` (Q, 3) float64, ≥ 0, rows summing to 1 (weights ≥ −1e-10 are clipped to 0).
    """
    return Locator(points, faces).locate(queries)


# ---------------------------------------------------------------------------------------------
# super-resolution sampler
# ---------------------------------------------------------------------------------------------
@dataclass
class SRSample:
    """One super-resolution batch (numpy; ``to_torch`` converts). Batch-first, see contracts.md."""

    sample_ids: np.ndarray    # (B, S) int64 template ids of the samples, parts concatenated in part order
    part_offsets: np.ndarray  # (P+1,) int64 per-part slices of S (same for every mesh)
    tri: np.ndarray           # (B, Q, 3) int64 indices into S of each query's triangle (its own part)
    bary: np.ndarray          # (B, Q, 3) float64 central barycentric weights
    query_ids: np.ndarray     # (Q,) int64 template ids of the queries (−1 for free directions)

    def to_torch(self, device=None) -> "SRSample":
        import torch

        def t(x):
            return torch.as_tensor(np.ascontiguousarray(x), device=device)

        return SRSample(t(self.sample_ids), t(self.part_offsets), t(self.tri), t(self.bary), t(self.query_ids))


class SuperResolutionSampler:
    """Per-part random vertex subsets, their spherical Delaunay hulls and located queries.

    ``part`` (V,) int64 part id per template vertex (0..P−1) and ``sphere`` (V, 3) unit sphere
    positions (each part mapped to its own sphere). Queries default to every template vertex.
    """

    def __init__(self, part, sphere, max_redraws: int = 100):
        part = np.asarray(part)
        sphere = np.asarray(sphere, dtype=np.float64)
        if part.ndim != 1 or sphere.shape != (len(part), 3):
            raise UserError(f"sphere: fields 'part' {part.shape} and 'sphere' {sphere.shape} must be (V,) and (V, 3)")
        if len(part) == 0 or part.min() < 0:
            raise UserError("sphere: field 'part' must be non-empty with ids ≥ 0")
        self.part = part.astype(np.int64)
        self.sphere = sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
        self.n_parts = int(self.part.max()) + 1
        self.part_vertices = [np.flatnonzero(self.part == p) for p in range(self.n_parts)]
        small = [p for p, v in enumerate(self.part_vertices) if len(v) < 4]
        if small:
            raise UserError(f"sphere: field 'part': part {small[0]} has {len(self.part_vertices[small[0]])} vertices (need ≥ 4)")
        self.n_vertices = len(part)
        self.max_redraws = int(max_redraws)

    def counts(self, n_points: int) -> np.ndarray:
        """Per-part sample counts: ``max(4, round(n·|part|/V))`` capped at ``|part|`` (so Σ ≈ n)."""
        if int(n_points) < 1:
            raise UserError(f"task: field 'points' must be ≥ 1, got {n_points}")
        sizes = np.array([len(v) for v in self.part_vertices], dtype=np.int64)
        c = np.floor(n_points * sizes / self.n_vertices + 0.5).astype(np.int64)
        return np.minimum(np.maximum(c, 4), sizes)

    # -- one subset ---------------------------------------------------------------------------
    def _draw(self, counts, rng):
        """Sorted template ids per part and their hull faces (local indices)."""
        ids, hulls = [], []
        for p, k in enumerate(counts):
            verts = self.part_vertices[p]
            for _ in range(self.max_redraws):
                pick = verts[np.sort(rng.choice(len(verts), size=int(k), replace=False))]
                try:
                    F = hull_triangulation(self.sphere[pick])
                    break
                except HullError as exc:
                    err = exc
            else:
                raise UserError(f"sphere: part {p}: no valid hull for {k} sampled points after {self.max_redraws} draws ({err})")
            ids.append(pick)
            hulls.append(F)
        return ids, hulls

    def _locate_subset(self, ids, hulls, offsets, query_part, query_dirs, query_is_sample=None):
        Q = len(query_part)
        tri = np.zeros((Q, 3), dtype=np.int64)
        bary = np.zeros((Q, 3))
        for p, (pick, F) in enumerate(zip(ids, hulls)):
            sel = np.flatnonzero(query_part == p)
            if not len(sel):
                continue
            fid, lam = Locator(self.sphere[pick], F).locate(query_dirs[sel])
            tri[sel] = F[fid] + offsets[p]
            bary[sel] = lam
            if query_is_sample is not None:
                # sampled vertices are hull vertices: exact one-hot weights in an incident face
                local = query_is_sample[sel]
                hit = np.flatnonzero(local >= 0)
                if len(hit):
                    loc = local[hit]
                    first = np.full(len(pick), -1, dtype=np.int64)
                    first[F.ravel()[::-1]] = np.repeat(np.arange(len(F)), 3)[::-1]
                    f = F[first[loc]]
                    tri[sel[hit]] = f + offsets[p]
                    bary[sel[hit]] = (f == loc[:, None]).astype(np.float64)
        return tri, bary

    def sample(self, n_points: int, batch_size: int, rng, subset: str = "per_batch", queries=None) -> SRSample:
        """Draw subsets of ``n_points`` (actual count, already scaled) and locate the queries.

        ``rng``: a ``numpy.random.Generator`` (or a seed). ``subset``: ``"per_batch"`` (one subset
        for every mesh, reference code) or ``"per_mesh"``. ``queries``: template vertex ids
        (default ``arange(V)``); each is located in its own part's hull.
        """
        if subset not in ("per_batch", "per_mesh"):
            raise UserError(f"task: field 'subset' must be 'per_batch' or 'per_mesh', got {subset!r}")
        if int(batch_size) < 1:
            raise UserError(f"train: field 'batch_size' must be ≥ 1, got {batch_size}")
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        counts = self.counts(n_points)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        query_ids = np.arange(self.n_vertices, dtype=np.int64) if queries is None else np.asarray(queries, dtype=np.int64).ravel()
        if len(query_ids) and (query_ids.min() < 0 or query_ids.max() >= self.n_vertices):
            raise UserError(f"task: field 'queries' has ids outside 0..{self.n_vertices - 1}")
        qpart, qdir = self.part[query_ids], self.sphere[query_ids]
        B, S, Q = int(batch_size), int(offsets[-1]), len(query_ids)
        sample_ids = np.empty((B, S), dtype=np.int64)
        tri = np.empty((B, Q, 3), dtype=np.int64)
        bary = np.empty((B, Q, 3))
        n_draws = 1 if subset == "per_batch" else B
        for b in range(n_draws):
            ids, hulls = self._draw(counts, rng)
            flat = np.concatenate(ids)
            slot = np.full(self.n_vertices, -1, dtype=np.int64)  # template id → local index in its part
            for p, pick in enumerate(ids):
                slot[pick] = np.arange(len(pick))
            t, w = self._locate_subset(ids, hulls, offsets, qpart, qdir, slot[query_ids])
            sample_ids[b], tri[b], bary[b] = flat, t, w
        if subset == "per_batch":
            sample_ids[1:], tri[1:], bary[1:] = sample_ids[0], tri[0], bary[0]
        return SRSample(sample_ids, offsets, tri, bary, query_ids)

    def locate_queries(self, sample: SRSample, part_of_query, query_dirs) -> SRSample:
        """Locate arbitrary sphere directions (dense decoding) in the hulls of ``sample``.

        ``part_of_query`` (Q,) part id per direction, ``query_dirs`` (Q, 3). The hulls are rebuilt
        from ``sample.sample_ids`` (deterministic). Returns a copy of ``sample`` with new
        ``tri``/``bary`` and ``query_ids`` = −1.
        """
        sid = np.asarray(sample.sample_ids)
        offsets = np.asarray(sample.part_offsets, dtype=np.int64)
        qpart = np.asarray(part_of_query, dtype=np.int64).ravel()
        qdir = _unit(query_dirs)
        if len(qpart) != len(qdir):
            raise ValueError(f"part_of_query has {len(qpart)} entries, query_dirs {len(qdir)}")
        if len(qpart) and (qpart.min() < 0 or qpart.max() >= self.n_parts):
            raise ValueError(f"part_of_query ids must be in 0..{self.n_parts - 1}")
        B, Q = sid.shape[0], len(qpart)
        tri = np.empty((B, Q, 3), dtype=np.int64)
        bary = np.empty((B, Q, 3))
        cache: dict = {}
        for b in range(B):
            key = sid[b].tobytes()
            if key not in cache:
                ids = [sid[b, offsets[p]:offsets[p + 1]] for p in range(self.n_parts)]
                hulls = [hull_triangulation(self.sphere[i]) for i in ids]
                cache[key] = self._locate_subset(ids, hulls, offsets, qpart, qdir)
            tri[b], bary[b] = cache[key]
        return replace(sample, tri=tri, bary=bary, query_ids=np.full(Q, -1, dtype=np.int64))
