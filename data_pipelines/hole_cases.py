"""Constructed hard boundary loops for the hole filler, and a report of how they fill and map.

    python -m data_pipelines.hole_cases [--sizes tiny small full]
    python -m data_pipelines.hole_cases --irregular synth_body small 4   # badly triangulated templates

prints, per case (each an open genus-0 surface, one part), the loops (vertices, bounding box,
whether the projection onto the loop's best-fit plane is a simple polygon, the fold score of a
plain minimal-area membrane), then per part of the closed result: flipped faces on template and
fill faces, mean angle error on template faces, fill methods, fill and map seconds. The cases:

* ``synth_face`` head at each size: inward-rolled lips (mouth) and a flared saddle neck;
* ``spiral slot``: a band cut out of a sphere along a curve winding 450° about z, so the loop's
  best-fit-plane projection overlaps itself;
* ``saddle cap``: a sphere with everything above a saddle z = 0.35 + 0.45 (x² − y²) removed;
* ``thin tube``: a long capsule (radius 1, 16 around) with a saddle-shaped cut at one end and a
  side window wrapping 270° around it; ``coarse thin tube``: the same at 8 around;
* ``irregular synth_face small head``: the small head badly triangulated (``irregular``: random edge
  flips and tangential jitter, ~1,300 obtuse corners of 5,800): every linear conformal map of it
  folds a few slivers, which ``data_pipelines.untangle`` re-embeds;
* ``irregular synth_body small left arm``: the coarse arm (152 vertices) made more irregular (seed 3,
  5 flip rounds, jitter 0.45, the seams kept): every conformal map folds faces (cotangent and
  intrinsic Delaunay Laplacian alike) and untangling them fails too, so the part gets the mean-value
  Tutte embedding (``spherical.tutte_map``), flip-free but far from conformal.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from data_pipelines.topology import boundary_loops, check_part_topology

__all__ = ["carve", "spiral_slot", "saddle_cap", "thin_tube", "irregular", "polygon_is_simple",
           "best_fit_projection", "cases", "report", "irregular_sweep", "pinched_sphere", "self_touching_slit"]


def carve(V: np.ndarray, F: np.ndarray, drop_vertex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove the faces touching ``drop_vertex`` vertices, then faces that would leave a pinched
    (non-manifold) vertex or a dangling ear, until the rest is a manifold surface; compact ids."""
    F = F[~drop_vertex[F].any(1)]
    for _ in range(100):
        n = len(V)
        he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        key = he[:, 0] * n + he[:, 1]
        bnd = ~np.isin(key, he[:, 1] * n + he[:, 0])
        starts = np.bincount(he[bnd, 0], minlength=n)
        bad_v = starts > 1                                    # a vertex on two boundary runs: pinch
        ears = np.bincount(np.tile(np.arange(len(F)), 3)[bnd], minlength=len(F)) >= 2
        drop = bad_v[F].any(1) | ears
        if not drop.any():
            break
        F = F[~drop]
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.ascontiguousarray(V[used]), np.ascontiguousarray(remap[F])


def _icosphere(sub: int):
    import trimesh

    m = trimesh.creation.icosphere(sub)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def spiral_slot(sub: int = 4, turns: float = 1.25, width: float = 0.1):
    """Unit sphere minus a band of half-width ``width`` around a curve winding ``turns`` × 360° about z."""
    V, F = _icosphere(sub)
    t = np.linspace(0.0, 1.0, 2000)
    phi, lat = 2 * np.pi * turns * t, -0.55 + 1.1 * t
    C = np.stack([np.cos(phi) * np.cos(lat), np.sin(phi) * np.cos(lat), np.sin(lat)], 1)
    d = np.min(np.linalg.norm(V[:, None, :] - C[None, ::4, :], axis=2), axis=1)
    return carve(V, F, d < width)


def saddle_cap(sub: int = 4):
    """Unit sphere minus everything above the saddle z = 0.35 + 0.45 (x² − y²)."""
    V, F = _icosphere(sub)
    return carve(V, F, V[:, 2] > 0.35 + 0.45 * (V[:, 0] ** 2 - V[:, 1] ** 2))


def thin_tube(n_around: int = 16, length_over_circumference: float = 3.0):
    """Capsule (radius 1) cut at one end along a saddle, with a side window wrapping 270° around it."""
    from data_pipelines.spherical import capsule_mesh

    V, F = capsule_mesh(length_over_circumference, n_around)
    ang = np.arctan2(V[:, 1], V[:, 0])
    top = V[:, 2].max()
    end = V[:, 2] > top - 3.0 + 1.2 * np.cos(2 * ang)
    window = (np.abs(V[:, 2]) < 0.9) & (np.abs(ang) < np.radians(135))
    return carve(V, F, end | window)


def _flip_edges(V: np.ndarray, F: np.ndarray, rng: np.random.Generator, fraction: float,
                labels: np.ndarray | None = None) -> np.ndarray:
    """Flip a random ``fraction`` of the half-edges' edges (each face at most once; never creating a
    duplicate edge or turning the quad's normal by 90° or more). Boundary edges stay, and with
    per-vertex ``labels`` so does every quad whose four vertices are not of one label."""
    F = F.copy()
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    where = {(int(a), int(b)): (i % len(F), i // len(F)) for i, (a, b) in enumerate(he)}
    edges = {(min(a, b), max(a, b)) for a, b in where}
    touched = np.zeros(len(F), bool)
    for h in rng.permutation(len(he))[: int(fraction * len(he))]:
        a, b = int(he[h, 0]), int(he[h, 1])
        if (b, a) not in where:
            continue
        (f1, k1), (f2, k2) = where[(a, b)], where[(b, a)]
        if touched[f1] or touched[f2]:
            continue
        c, d = int(F[f1, (k1 + 2) % 3]), int(F[f2, (k2 + 2) % 3])
        if (min(c, d), max(c, d)) in edges or (labels is not None and len(set(labels[[a, b, c, d]])) > 1):
            continue
        n_old = np.cross(V[b] - V[a], V[c] - V[a]) + np.cross(V[a] - V[b], V[d] - V[b])
        if np.cross(V[a] - V[c], V[d] - V[c]) @ n_old <= 0 or np.cross(V[b] - V[d], V[c] - V[d]) @ n_old <= 0:
            continue
        F[f1], F[f2] = (c, a, d), (d, b, c)          # quad a, d, b, c: the diagonal a–b becomes c–d
        touched[[f1, f2]] = True
        edges.discard((min(a, b), max(a, b)))
        edges.add((min(c, d), max(c, d)))
    return F


def irregular(V: np.ndarray, F: np.ndarray, seed: int = 0, flip_rounds: int = 3, jitter: float = 0.3,
              labels: np.ndarray | None = None):
    """A badly triangulated copy of the surface (V, F): ``flip_rounds`` rounds of random edge flips
    (5 % of the edges each), then every non-boundary vertex moved tangentially by ``jitter`` × its mean
    edge length, moves halved where a face would turn by ≥ 78° or get a corner under 2° (the surface
    stays embedded, without needles). Same vertex count and boundary; many obtuse corners, i.e.
    negative cotangent weights. ``labels`` (per vertex): part seams keep their faces."""
    import igl

    rng = np.random.default_rng(seed)
    for _ in range(flip_rounds):
        F = _flip_edges(V, F, rng, 0.05, labels)
    A = igl.adjacency_matrix(F).tocsr()
    deg = np.diff(A.indptr)
    h = np.add.reduceat(np.linalg.norm(V[A.indices] - np.repeat(V, deg, 0), axis=1), A.indptr[:-1]) / deg
    N = igl.per_vertex_normals(V, F)
    d = rng.standard_normal(V.shape)
    d -= (d * N).sum(1, keepdims=True) * N
    move = np.ones(len(V), bool)
    loops = boundary_loops(F, len(V))
    if loops:
        move[np.concatenate(loops)] = False

    def normals(X):
        return np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])

    N0 = normals(V)
    X = V.copy()
    X[move] += jitter * h[move, None] * d[move]
    for _ in range(30):
        N1 = normals(X)
        steep = (N1 * N0).sum(1) <= 0.2 * np.linalg.norm(N0, axis=1) * np.linalg.norm(N1, axis=1)
        steep |= igl.internal_angles(X, F).min(1) < np.radians(2.0)     # no needle: a real mesh has none
        if not steep.any():
            break
        v = np.unique(F[steep])
        X[v] = 0.5 * (X[v] + V[v])
    return X, F


# bad input: loops that are not simple

def pinched_sphere():
    """A sphere with two holes that share one vertex: one boundary loop through it twice."""
    V, F = _icosphere(3)
    f0 = 0
    v = F[f0, 0]
    ring = [f for f in np.flatnonzero((F == v).any(1)) if len(set(F[f]) & set(F[f0])) == 1]
    return V, F[np.setdiff1d(np.arange(len(F)), [f0, ring[0]])]


def self_touching_slit():
    """A sphere with a thin slit whose two sides touch at one point (distinct vertex ids, same place)."""
    V, F = _icosphere(3)
    V, F = carve(V, F, (np.abs(V[:, 2]) < 0.1) & (V[:, 0] > 0.3))
    V = V.copy()
    loop = boundary_loops(F, len(V))[0]
    P = V[loop]
    n = len(loop)
    i, j = np.triu_indices(n, 3)
    keep = (j - i) <= n - 3
    i, j = i[keep], j[keep]
    k = np.argmin(np.linalg.norm(P[i] - P[j], axis=1))
    V[loop[i[k]]] = V[loop[j[k]]]
    return V, F


def best_fit_projection(P: np.ndarray) -> np.ndarray:
    """2-D coordinates of points P (n,3) in their least-squares plane (first two principal axes)."""
    Q = P - P.mean(0)
    _, _, vt = np.linalg.svd(Q, full_matrices=False)
    return Q @ vt[:2].T


def polygon_is_simple(Q: np.ndarray) -> bool:
    """Whether the closed polygon Q (n,2) has no two non-adjacent edges that intersect."""
    n = len(Q)
    A, B = Q, np.roll(Q, -1, 0)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    i, j = np.triu_indices(n, 2)
    keep = ~((i == 0) & (j == n - 1))
    i, j = i[keep], j[keep]
    a, b, c, d = A[i], B[i], A[j], B[j]
    cross = (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)
    return not bool(cross.any())


def cases(sizes=("tiny", "small", "full")):
    """(name, V, F) of every constructed hard case (each one open genus-0 part)."""
    from data_pipelines.synthetic import generate
    from data_pipelines.topology import split_parts

    for size in sizes:
        ds = generate("synth_face", size, 0)
        p = split_parts(ds.template_V, ds.F)[0]
        yield f"synth_face {size} head", ds.template_V[p.vertices], p.faces
    yield ("spiral slot",) + spiral_slot()
    yield ("saddle cap",) + saddle_cap()
    yield ("thin tube",) + thin_tube()
    yield ("coarse thin tube",) + thin_tube(8)
    if "small" in sizes:
        ds = generate("synth_face", "small", 0)
        p = split_parts(ds.template_V, ds.F)[0]
        yield ("irregular synth_face small head",) + irregular(ds.template_V[p.vertices], p.faces)
        body = generate("synth_body", "small", 0)
        Vb, Fb = irregular(body.template_V, body.F, 3, 5, 0.45, body.labels)
        arm = split_parts(Vb, Fb, body.labels, body.part_names)[2]
        yield "irregular synth_body small left arm", Vb[arm.vertices], arm.faces


def report(sizes=("tiny", "small", "full")) -> list[dict]:
    """Fill + map every case as ``parameterize`` does (synth_face: the whole template, head and
    eyes); print and return one record per part."""
    from data_pipelines.holes import _fold_score, fill_loop
    from data_pipelines.parameterize import parameterize
    from data_pipelines.synthetic import generate

    out = []
    for name, V, F in cases(sizes):
        for k, l in enumerate(boundary_loops(F, len(V), name)):
            X, T = fill_loop(V, F, l, 0, "dp")
            fold = _fold_score(np.vstack([V, X]), np.vstack([F, T]), len(F))
            simple = polygon_is_simple(best_fit_projection(V[l]))
            bbox = np.ptp(V[l], 0)
            print(f"{name}: loop {k}: {len(l)} v, bbox {bbox[0]:.3g} × {bbox[1]:.3g} × {bbox[2]:.3g}, "
                  f"best-fit projection simple: {simple}, membrane min normal cos {fold:.2f}")
        if name.startswith("synth_face"):
            ds = generate("synth_face", name.split()[1], 0)
            V, F, names = ds.template_V, ds.F, ds.part_names
        else:
            names = None
        t0 = time.perf_counter()
        p = parameterize(V, F, None, names, strict=False, where=name)
        total = time.perf_counter() - t0
        for q in p.quality:
            rec = {"case": name, "part": q["name"], "flips_template": q["flips_template"],
                   "flips_fill": q["flips"] - q["flips_template"], "angle_error_mean": q["angle_error_mean"],
                   "fill": [x["method"] for x in q["fill_loops"]], "fill_maps": q["fill_maps"],
                   "fill_seconds": q["fill_seconds"], "map_seconds": q["seconds"]}
            print(f"{name} / {q['name']}: flips template {rec['flips_template']}, fill {rec['flips_fill']}; "
                  f"angle error mean {rec['angle_error_mean']:.3f}°; fill {rec['fill']} ({rec['fill_maps']} maps); "
                  f"fill {rec['fill_seconds']:.2f} s, final map {rec['map_seconds']:.2f} s")
            out.append(rec)
        print(f"{name}: parameterize {total:.2f} s")
    return out


def irregular_sweep(dataset: str, size: str, seeds: int, map_method: str = "auto") -> list[dict]:
    """Parameterize ``irregular`` copies of a synthetic template (whole template, its own parts) for
    seeds 0..seeds-1 at two strengths (3 flip rounds + jitter 0.3; 5 + 0.45) with ``map_method``;
    print and return one record each: per part the method, mean angle error and flips (and for
    ``balanced``: log-area std, min sphere edge, goal reached, seconds), or the error message."""
    from data_pipelines.errors import UserError
    from data_pipelines.parameterize import parameterize
    from data_pipelines.synthetic import generate

    ds = generate(dataset, size, 0)
    labels = getattr(ds, "labels", None)
    out = []
    for seed in range(seeds):
        for rounds, jitter in ((3, 0.3), (5, 0.45)):
            V, F = irregular(ds.template_V, ds.F, seed, rounds, jitter, labels)
            t0 = time.perf_counter()
            rec = {"dataset": dataset, "size": size, "seed": seed, "flip_rounds": rounds, "jitter": jitter}
            try:
                q = parameterize(V, F, labels, ds.part_names, method=map_method,
                                 where=f"irregular {dataset} {size}").quality
                rec.update(methods=[x["method"] for x in q], angle_error_mean=[round(x["angle_error_mean"], 3) for x in q],
                           flips=[x["flips"] for x in q])
                if map_method == "balanced":
                    rec.update(log_area_std=[round(x["log_area_std"], 3) for x in q],
                               min_sphere_edge=[float(f"{x['min_sphere_edge']:.2e}") for x in q],
                               goal_reached=[x["balanced"]["goal_reached"] for x in q],
                               balanced_seconds=[round(x["balanced"]["seconds"], 1) for x in q])
            except UserError as exc:
                rec["error"] = str(exc)
            rec["seconds"] = round(time.perf_counter() - t0, 1)
            print(rec, flush=True)
            out.append(rec)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="*", default=["tiny", "small", "full"])
    ap.add_argument("--irregular", nargs=3, metavar=("DATASET", "SIZE", "SEEDS"),
                    help="instead: parameterize badly triangulated copies of a synthetic template")
    ap.add_argument("--map-method", default="auto", choices=["auto", "balanced"],
                    help="with --irregular: the sphere map (default auto, the conformal one)")
    args = ap.parse_args()
    if args.irregular:
        irregular_sweep(args.irregular[0], args.irregular[1], int(args.irregular[2]), args.map_method)
    else:
        report(tuple(args.sizes))
