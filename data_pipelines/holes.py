"""Index-stable hole filling (SPEC §3.2).

Every boundary loop of an open genus-0 part is closed by a patch so the result has χ = 2, with the
original vertex rows and face rows first and unchanged (bit-identical) and new vertices/faces
appended. Per loop (Liepa 2003, "Filling holes in meshes", simplified):

1. minimal-area triangulation of the loop polygon by dynamic programming (Barequet–Sharir), with
   chords that already are mesh edges forbidden and triangles that fold back onto the neighbouring
   boundary face penalised; long loops are split into short runs first so the O(n³) DP stays small;
2. refinement to the loop's mean boundary edge length by conforming red–green midpoint splits of
   patch edges (boundary edges are never split, so no T-junction appears);
3. fairing of the new vertices only (uniform-Laplacian membrane, loop vertices fixed) and Delaunay
   edge flips inside the patch, alternated a few times.

Patches are checked for folds: a new face whose normal is nearly opposite to a neighbour's
(cos < −0.7) is a fold; a fan from the loop centroid is tried as a second candidate, and a dome
(the membrane inflated along its normal, for flat or shallow open surfaces whose membrane would
fold 180° onto them) as the third.

A simple loop is never refused. Some loops fold every patch spanned in 3-D: lips rolled inward
into the mouth (COMA's mouth loop: the dp membrane's min normal cos is −0.91), flared saddle necks,
windows wrapping round thin tubes. A fold is extrinsic; Choi's map depends only on the triangles'
shapes (cotangent weights, Beltrami coefficients), not on how they sit in space (synth_face: dp,
fan and dome all fold on the mouth, and every combination maps with 0 flips). So ``fill_holes`` keeps the least folded patch, and
``fill_and_map`` (used by ``parameterize``) lets the map decide between the candidates of every
loop: fewest flipped faces, then lowest mean angle error on the template faces. Refused by name:
a loop that touches itself (pinched at a vertex: ``topology``; two loop edges meeting in space:
here) and a result that is not closed genus 0.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from data_pipelines.errors import UserError
from data_pipelines.topology import boundary_loops, check_part_topology

__all__ = ["fill_holes", "fill_loop"]

FOLD_COS = -0.7          # normals of adjacent faces this opposed = folded patch
_DP_MAX = 240            # longest loop handled by one DP; longer loops are split into runs


def _unit_normals(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    n = np.cross(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def _dp_triangulate(P: np.ndarray, nb_normal: np.ndarray, forbidden: np.ndarray) -> list[tuple[int, int, int]]:
    """Minimal-area triangulation of the closed polygon P[0..n-1]; returns triples (i, m, k), i<m<k.

    ``nb_normal[i]``: unit normal of the original face on boundary edge (i, i+1) (index n-1 is the
    closing edge (n-1, 0)), oriented like a patch face written (i, k, m). ``forbidden[i, k]``: the
    chord (i, k) already is a mesh edge. Vectorised over each diagonal of the DP table.
    """
    n = len(P)
    W = np.full((n, n), np.inf)
    idx = np.arange(n - 1)
    W[idx, idx + 1] = 0.0
    arg = np.zeros((n, n), dtype=np.int64)
    scale = np.mean(np.linalg.norm(P - np.roll(P, -1, 0), axis=1)) ** 2
    for d in range(2, n):
        i = np.arange(0, n - d)
        k = i + d
        m = i[:, None] + np.arange(1, d)[None, :]
        ii = np.broadcast_to(i[:, None], m.shape)
        kk = np.broadcast_to(k[:, None], m.shape)
        # patch face orientation (i, k, m): normal (P_k - P_i) x (P_m - P_i)
        nrm = np.cross(P[kk] - P[ii], P[m] - P[ii])
        area = 0.5 * np.linalg.norm(nrm, axis=-1)
        un = nrm / np.maximum(2 * area, 1e-300)[..., None]
        pen = np.zeros_like(area)
        # boundary edges of this triangle: (i, i+1) when m == i+1; (m, m+1) when k == m+1; (0, n-1)
        e1 = m == ii + 1
        pen += e1 * ((un * nb_normal[ii]).sum(-1) < FOLD_COS)
        e2 = kk == m + 1
        pen += e2 * ((un * nb_normal[m]).sum(-1) < FOLD_COS)
        if d == n - 1:
            pen += (un * nb_normal[n - 1]).sum(-1) < FOLD_COS
        cost = W[ii, m] + W[m, kk] + area + 1e3 * scale * pen + 1e-3 * scale * (area <= 1e-12 * scale)
        if d < n - 1:
            cost = cost + np.where(forbidden[i, k], np.inf, 0.0)[:, None]
        # first index within round-off of the row minimum: a regular loop has many equal-area
        # triangulations, and a plain argmin would choose among them by round-off
        mn = cost.min(axis=1, keepdims=True)
        best = np.argmax(cost <= mn + 1e-9 * (np.abs(np.where(np.isfinite(mn), mn, 0.0)) + scale), axis=1)
        W[i, k] = cost[np.arange(len(i)), best]
        arg[i, k] = m[np.arange(len(i)), best]
    tris = []
    stack = [(0, n - 1)]
    while stack:
        i, k = stack.pop()
        if k - i < 2:
            continue
        m = int(arg[i, k])
        tris.append((i, m, k))
        stack.append((i, m))
        stack.append((m, k))
    return tris


def _triangulate_loop(P: np.ndarray, nb_normal: np.ndarray, forbidden: np.ndarray) -> np.ndarray:
    """Triangulate polygon indices 0..n-1 → faces (t,3) written with patch orientation (i, k, m)."""
    n = len(P)
    if n == 3:
        return np.array([[0, 2, 1]], dtype=np.int64)
    if n <= _DP_MAX:
        tris = _dp_triangulate(P, nb_normal, forbidden)
        return np.array([(i, k, m) for i, m, k in tris], dtype=np.int64)
    # long loop: split into runs of s edges, triangulate each run's ear polygon, then the coarse polygon
    s = int(np.ceil(n / (_DP_MAX // 2)))
    coarse = np.arange(0, n, s)
    faces = []
    for a in range(len(coarse)):
        lo = coarse[a]
        hi = coarse[a + 1] if a + 1 < len(coarse) else n
        run = np.arange(lo, hi + 1) % n
        if len(run) >= 3:
            sub_nb = np.vstack([nb_normal[run[:-1]], np.zeros((1, 3))])  # closing chord: no neighbour
            sub = _triangulate_loop(P[run], sub_nb, forbidden[np.ix_(run, run)])
            faces.append(run[sub])
    cn = np.zeros((len(coarse), 3))   # coarse edges are chords: no original neighbour
    faces.append(coarse[_triangulate_loop(P[coarse], cn, forbidden[np.ix_(coarse, coarse)])])
    return np.vstack(faces)


def _refine(X: list, T: np.ndarray, fixed_edges: set, h: float, max_rounds: int = 8) -> np.ndarray:
    """Red–green midpoint refinement of patch faces T (indices into X, a list of 3-vectors, grown in place).

    Edges in ``fixed_edges`` (undirected, the loop) are never split; other edges longer than 1.4·h are.
    """
    for _ in range(max_rounds):
        P = np.asarray(X)
        mid = {}
        for a, b, c in T.tolist():
            for u, v in ((a, b), (b, c), (c, a)):
                key = (min(u, v), max(u, v))
                if key in fixed_edges or key in mid:
                    continue
                if np.linalg.norm(P[u] - P[v]) > 1.4 * h * (1 + 1e-9):  # margins: ties → same choice after a rigid motion
                    mid[key] = None
        if not mid:
            break
        for key in sorted(mid):
            mid[key] = len(X)
            X.append(0.5 * (P[key[0]] + P[key[1]]))
        new = []
        for tri in T.tolist():
            ms = [mid.get((min(tri[j], tri[(j + 1) % 3]), max(tri[j], tri[(j + 1) % 3]))) for j in range(3)]
            cnt = sum(x is not None for x in ms)
            if cnt == 0:
                new.append(tri)
                continue
            # rotate so the pattern is canonical: split edges start at slot 0
            for r in range(3):
                rt = tri[r:] + tri[:r]
                rm = ms[r:] + ms[:r]
                if cnt == 3 or (cnt == 1 and rm[0] is not None) or (cnt == 2 and rm[0] is not None and rm[1] is not None):
                    break
            a, b, c = rt
            mab, mbc, mca = rm
            if cnt == 3:
                new += [[a, mab, mca], [mab, b, mbc], [mca, mbc, c], [mab, mbc, mca]]
            elif cnt == 1:
                new += [[a, mab, c], [mab, b, c]]
            else:
                new += [[mab, b, mbc]]
                # quad a, mab, mbc, c: split along the shorter diagonal
                if np.linalg.norm(np.asarray(X[a]) - X[mbc]) <= np.linalg.norm(np.asarray(X[mab]) - X[c]) * (1 + 1e-9):
                    new += [[a, mab, mbc], [a, mbc, c]]
                else:
                    new += [[a, mab, c], [mab, mbc, c]]
        T = np.asarray(new, dtype=np.int64)
    return T


def _uniform_laplacian(T: np.ndarray, nv: int) -> sp.csr_matrix:
    """Graph Laplacian D − A (unit edge weights) of the triangles T over nv vertices."""
    e = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    e = np.unique(np.sort(e, 1), axis=0)
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(nv, nv)).tocsr()
    A.data[:] = 1.0
    return (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()


def _fair(X: np.ndarray, T: np.ndarray, n_fixed_below: int, loop_ids: np.ndarray) -> np.ndarray:
    """Move patch vertices with id ≥ n_fixed_below to the uniform-Laplacian membrane (loop fixed)."""
    nv = len(X)
    free = np.arange(n_fixed_below, nv)
    if len(free) == 0:
        return X
    L = _uniform_laplacian(T, nv)
    fixed = np.setdiff1d(np.arange(nv), free)
    Lff = L[free][:, free].tocsc()
    rhs = -(L[free][:, fixed] @ X[fixed])
    X = X.copy()
    X[free] = spla.splu(Lff).solve(rhs)
    return X


def _delaunay_flips(X: np.ndarray, T: np.ndarray, fixed_edges: set, max_passes: int = 20) -> np.ndarray:
    """Flip interior patch edges whose opposite angles sum to more than π (Delaunay on the patch).

    Each pass evaluates every candidate edge at once and flips a non-conflicting subset (each face at
    most once per pass, no flip that would duplicate an existing edge).
    """
    T = np.array(T, dtype=np.int64)
    t = len(T)
    nX = len(X)
    for _ in range(max_passes):
        he = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
        fid = np.tile(np.arange(t), 3)
        cor = np.repeat(np.arange(3), t)
        key = he[:, 0] * nX + he[:, 1]
        rkey = he[:, 1] * nX + he[:, 0]
        order = np.argsort(key)
        pos = np.minimum(np.searchsorted(key[order], rkey), len(order) - 1)
        has = key[order][pos] == rkey
        cand = np.flatnonzero(has & (he[:, 0] < he[:, 1]))
        if fixed_edges:
            fx = np.array(sorted(fixed_edges), dtype=np.int64)
            fkey = fx[:, 0] * nX + fx[:, 1]
            cand = cand[~np.isin(key[cand], fkey)]
        if len(cand) == 0:
            break
        other = order[pos[cand]]
        f, k = fid[cand], cor[cand]
        g, kg = fid[other], cor[other]
        a, b = he[cand, 0], he[cand, 1]
        c = T[f, (k + 2) % 3]
        d = T[g, (kg + 2) % 3]

        def ang(p, q, r):
            u, v = X[q] - X[p], X[r] - X[p]
            return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), (u * v).sum(1))

        excess = ang(c, a, b) + ang(d, a, b) - np.pi
        sel = np.flatnonzero((excess > 1e-9) & (c != d))
        if len(sel) == 0:
            break
        und = set((np.minimum(he[:, 0], he[:, 1]) * nX + np.maximum(he[:, 0], he[:, 1])).tolist())
        used = np.zeros(t, dtype=bool)
        flipped = 0
        for i in sel[np.argsort(-np.round(excess[sel] * 1e9), kind="stable")].tolist():  # ties: index order
            fi, gi = f[i], g[i]
            ci, di = int(c[i]), int(d[i])
            ek = min(ci, di) * nX + max(ci, di)
            if used[fi] or used[gi] or ek in und:
                continue
            ai, bi = int(a[i]), int(b[i])
            T[fi] = (ci, ai, di)       # (a, b, c) + (b, a, d) → (c, a, d) + (d, b, c)
            T[gi] = (di, bi, ci)
            used[fi] = used[gi] = True
            und.add(ek)
            und.discard(min(ai, bi) * nX + max(ai, bi))
            flipped += 1
        if not flipped:
            break
    return T


def _fold_score(Xall: np.ndarray, Fall: np.ndarray, first_new: int) -> float:
    """Smallest cos between a new face's normal and any edge-neighbour's normal (1 = flat)."""
    new = np.arange(first_new, len(Fall))
    if len(new) == 0:
        return 1.0
    N = _unit_normals(Xall, Fall)
    m = len(Fall)
    he = np.concatenate([Fall[:, [0, 1]], Fall[:, [1, 2]], Fall[:, [2, 0]]])
    fid = np.tile(np.arange(m), 3)
    n = len(Xall)
    key = he[:, 0] * n + he[:, 1]
    rkey = he[:, 1] * n + he[:, 0]
    order = np.argsort(key)
    pos = np.searchsorted(key[order], rkey)
    pos = np.minimum(pos, len(order) - 1)
    ok = key[order][pos] == rkey
    nbr = np.where(ok, fid[order][pos], -1)
    sel = (fid >= first_new) & (nbr >= 0)
    if not sel.any():
        return 1.0
    return float((N[fid[sel]] * N[nbr[sel]]).sum(1).min())


def fill_loop(V: np.ndarray, F: np.ndarray, loop: np.ndarray, n_extra: int = 0, method: str = "dp"):
    """Patch for one boundary loop: (new vertex positions (k,3), new faces (t,3) in global ids).

    ``loop`` follows the boundary half-edges; new vertex ids start at ``len(V)`` (+ ``n_extra``
    ids already taken by earlier patches). ``method``: "dp" (minimal area), "fan" (centroid fan) or "dome" (dp, inflated: flat surfaces).
    """
    loop = np.asarray(loop, dtype=np.int64)
    n = len(loop)
    P = V[loop]
    base = len(V) + n_extra
    h = float(np.mean(np.linalg.norm(P - np.roll(P, -1, 0), axis=1)))
    # normals of the original faces on each boundary edge (loop[i] → loop[i+1])
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    fid = np.tile(np.arange(len(F)), 3)
    nvert = len(V)
    key = he[:, 0] * nvert + he[:, 1]
    want = loop * nvert + np.roll(loop, -1)
    order = np.argsort(key)
    pos = np.searchsorted(key[order], want)
    nb_face = fid[order][pos]
    nb_normal = _unit_normals(V, F[nb_face])
    # local numbering: 0..n-1 loop vertices, n.. new vertices
    if method in ("dp", "dome"):
        # chords that already are edges between loop vertices are forbidden
        local = {int(v): i for i, v in enumerate(loop)}
        forbidden = np.zeros((n, n), dtype=bool)
        inloop = np.isin(he[:, 0], loop) & np.isin(he[:, 1], loop)
        for a, b in he[inloop].tolist():
            i, k = local[a], local[b]
            forbidden[i, k] = forbidden[k, i] = True
        T = _triangulate_loop(P, nb_normal, forbidden)
        X = [p for p in P]
    else:
        c = P.mean(0)
        X = [p for p in P] + [c]
        i = np.arange(n)
        T = np.stack([np.roll(i, -1), i, np.full(n, n)], 1)
    fixed_edges = {(min(i, (i + 1) % n), max(i, (i + 1) % n)) for i in range(n)}
    T = _refine(X, T, fixed_edges, h)
    X = np.asarray(X, dtype=np.float64)
    for _ in range(3):
        X = _fair(X, T, n, np.arange(n))
        T = _delaunay_flips(X, T, fixed_edges)
    X = _fair(X, T, n, np.arange(n))
    if method == "dome":
        X = _inflate(X, T, n)
    gid = np.concatenate([loop, base + np.arange(len(X) - n)])
    return X[n:], gid[T]


def _inflate(X: np.ndarray, T: np.ndarray, n_fixed_below: int) -> np.ndarray:
    """Bulge a (nearly flat) membrane patch outward into a dome as high as the loop's radius.

    The membrane closing a flat or shallow open surface lies in the surface's own plane, so the
    closed part folds 180° along the loop. Lifted along the patch's mean normal (outward for the
    closed part) by R·√(h/max h), h the Poisson bump (Δh = −1, h = 0 on the loop; √ makes the dome
    meet the loop steeply, like a hemisphere), the seam opens (15×15 planar grid: min normal cos
    −1.00 → −0.32).
    """
    nv = len(X)
    free = np.arange(n_fixed_below, nv)
    if len(free) == 0:
        return X
    a = np.cross(X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]]).sum(0) / 2   # patch area vector
    area = float(np.linalg.norm(a))
    if area <= 0:
        return X
    L = _uniform_laplacian(T, nv)
    h = spla.splu(L[free][:, free].tocsc()).solve(np.ones(len(free)))
    X = X.copy()
    X[free] += (np.sqrt(area / np.pi) * np.sqrt(np.maximum(h, 0) / h.max()))[:, None] * (a / area)
    return X


FILL_METHODS = ("dp", "fan", "dome")   # candidate patches per loop, in order of preference


def _loop_is_simple(V: np.ndarray, loop: np.ndarray, where: str, li: int) -> None:
    """Refuse a loop that touches itself in space: two non-adjacent loop edges closer than 1e-9 of the
    mean loop edge (a pinched loop that reuses a vertex is refused by ``boundary_loops``)."""
    n = len(loop)
    if n < 4:
        return
    P = V[loop]
    Q = np.roll(P, -1, 0)
    h = float(np.mean(np.linalg.norm(Q - P, axis=1)))
    for lo in range(0, n, 512):          # chunks of edges against all edges: memory O(512·n)
        i = np.arange(lo, min(lo + 512, n))[:, None]
        j = np.arange(n)[None, :]
        gap = (j - i) % n
        far = (gap >= 2) & (gap <= n - 2) & (j > i)
        if not far.any():
            continue
        ii, jj = np.broadcast_to(i, far.shape)[far], np.broadcast_to(j, far.shape)[far]
        d = _segment_distance(P[ii], Q[ii], P[jj], Q[jj])
        bad = d <= 1e-9 * h
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            a, b = int(ii[k]), int(jj[k])
            raise UserError(f"{where}: boundary loop {li} is not simple: its edges ({int(loop[a])}, {int(loop[(a + 1) % n])}) "
                            f"and ({int(loop[b])}, {int(loop[(b + 1) % n])}) touch (distance {d[k]:.3g}); "
                            "separate the touching boundary or remove the faces between them")


def _segment_distance(a, b, c, d) -> np.ndarray:
    """Distances between 3-D segments [a, b] and [c, d] (rows), clamped closest-point parameters."""
    u, v, w = b - a, d - c, a - c
    A, B, C = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    D, E = (u * w).sum(1), (v * w).sum(1)
    den = A * C - B * B
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(np.where(den > 1e-30 * A * C, (B * E - C * D) / den, 0.0), 0.0, 1.0)
        t = np.clip(np.where(C > 0, (B * s + E) / C, 0.0), 0.0, 1.0)
        s = np.clip(np.where(A > 0, (B * t - D) / A, 0.0), 0.0, 1.0)
    return np.linalg.norm(a + s[:, None] * u - c - t[:, None] * v, axis=1)


def loop_patches(V, F, loop, methods=FILL_METHODS, first_unfolded: bool = False) -> list[dict]:
    """Candidate patches for one loop: dicts with method, X (new vertices), T (faces; new vertex ids
    from len(V)) and score (``_fold_score``); stops after the first unfolded one if asked."""
    nv = len(V)
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    edges = np.unique(np.minimum(he[:, 0], he[:, 1]) * nv + np.maximum(he[:, 0], he[:, 1]))
    out = []
    for method in methods:
        X, T = fill_loop(V, F, loop, 0, method)
        # a chord between loop vertices that already is a mesh edge would make that edge
        # non-manifold (the DP avoids them where the loop allows it; the fan has no chords)
        pe = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
        pe = pe[(pe < nv).all(1)]
        pk = np.unique(np.minimum(pe[:, 0], pe[:, 1]) * nv + np.maximum(pe[:, 0], pe[:, 1]))
        lk = np.minimum(loop, np.roll(loop, -1)) * nv + np.maximum(loop, np.roll(loop, -1))
        valid = not np.isin(pk[~np.isin(pk, lk)], edges).any()
        score = _fold_score(np.vstack([V, X]), np.vstack([F, T]), len(F)) if valid else -np.inf
        out.append({"method": method, "X": X, "T": T, "score": score, "valid": valid})
        if first_unfolded and valid and score >= FOLD_COS:
            break
    return out


def _default_choice(patches: list[dict]) -> int:
    """First unfolded candidate, else the least folded valid one (a simple loop is never refused:
    the fan is always valid)."""
    for k, c in enumerate(patches):
        if c["valid"] and c["score"] >= FOLD_COS:
            return k
    return int(np.argmax([c["score"] for c in patches]))


def _assemble(V, F, loops, patches, choice, where):
    """Closed mesh from one patch per loop (ids of each patch's new vertices shifted past the earlier ones)."""
    nv = len(V)
    newV, newF, recs = [], [], []
    n_extra = 0
    for loop, cands, k in zip(loops, patches, choice):
        c = cands[k]
        T = c["T"].copy()
        T[T >= nv] += n_extra
        newV.append(c["X"])
        newF.append(T)
        n_extra += len(c["X"])
        recs.append({"edges": int(len(loop)), "new_vertices": int(len(c["X"])), "new_faces": int(len(T)),
                     "method": c["method"], "min_normal_cos": round(c["score"], 6),
                     "folded": bool(c["score"] < FOLD_COS)})
    Vc = np.vstack([V] + newV) if newV else V.copy()
    Fc = np.vstack([F] + newF) if newF else F.copy()
    if loops:
        chi, rest = check_part_topology(Fc, len(Vc), f"{where} (after hole filling)")
        if rest:
            raise UserError(f"{where}: {len(rest)} boundary loops remain after hole filling")
        if chi != 2:
            raise UserError(f"{where}: genus {(2 - chi) / 2:g} after hole filling (χ = {chi}); only genus-0 parts "
                            "can be mapped to a sphere — cut handles or split the part")
    return Vc, Fc, {"loops": recs}


def _prepare_loops(V, F, where):
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    loops = boundary_loops(F, len(V), where)
    for li, loop in enumerate(loops):
        _loop_is_simple(V, loop, where, li)
    return V, F, loops


def fill_holes(V, F, *, where: str = "part", return_info: bool = False):
    """Close every boundary loop of (V, F); returns (V_closed, F_closed) (and an info dict).

    ``V_closed[:len(V)]`` is ``V`` and ``F_closed[:len(F)]`` is ``F`` (same rows, order, winding);
    new vertices and faces are appended, loop by loop in ``boundary_loops`` order. Per loop the first
    candidate of ``FILL_METHODS`` that does not fold is kept, else the least folded one: a simple loop
    is never refused (a fold is a 3-D property, the sphere map sees only the patch's triangles;
    ``fill_and_map`` lets the map choose). A loop touching itself and a result that is not closed
    genus 0 raise ``UserError`` naming ``where``.
    """
    V, F, loops = _prepare_loops(V, F, where)
    patches = [loop_patches(V, F, loop, first_unfolded=True) for loop in loops]
    Vc, Fc, info = _assemble(V, F, loops, patches, [_default_choice(p) for p in patches], where)
    return (Vc, Fc, info) if return_info else (Vc, Fc)


def fill_and_map(V, F, map_fn, *, where: str = "part"):
    """Close (V, F) and map it, letting the map choose the patches where the 3-D check is not enough.

    ``map_fn(Vc, Fc) → (flips, angle_error, result)`` (``UserError`` = failed). The default fill
    (``fill_holes``) is mapped first; it is kept when no loop's patch folds and the map has no flipped
    face. Otherwise every loop's candidates (``FILL_METHODS``) are tried in turn, one loop at a time
    (coordinate descent, loops in order), keeping a change when it lowers (flips, angle error).
    Returns (Vc, Fc, info, result) of the best; info["fill_maps"] = maps computed.
    """
    V, F, loops = _prepare_loops(V, F, where)
    patches = [loop_patches(V, F, loop, first_unfolded=True) for loop in loops]
    choice = [_default_choice(p) for p in patches]

    def evaluate(ch):
        Vc, Fc, info = _assemble(V, F, loops, patches, ch, where)
        try:
            flips, err, res = map_fn(Vc, Fc)
        except UserError as exc:
            return (np.inf, np.inf), (Vc, Fc, info, exc)
        return (flips, err), (Vc, Fc, info, res)

    key, best = evaluate(choice)
    n_maps = 1
    if key[0] > 0 or any(p[k]["score"] < FOLD_COS for p, k in zip(patches, choice)):
        for li, loop in enumerate(loops):
            done = {c["method"] for c in patches[li]}
            patches[li] += loop_patches(V, F, loop, [m for m in FILL_METHODS if m not in done])
            current = choice[li]
            for k in range(len(patches[li])):
                if k == current or not patches[li][k]["valid"]:
                    continue
                trial = choice[:li] + [k] + choice[li + 1:]
                tkey, tres = evaluate(trial)
                n_maps += 1
                # a clear improvement only: near-ties keep the earlier choice (rigid motions of the
                # input change the angle error at round-off level)
                if tkey[0] < key[0] or (tkey[0] == key[0] and tkey[1] < key[1] - 1e-6 * max(1.0, abs(key[1]))):
                    key, best, choice = tkey, tres, trial
    Vc, Fc, info, res = best
    if isinstance(res, UserError):
        raise res
    info["fill_maps"] = n_maps
    return Vc, Fc, info, res
