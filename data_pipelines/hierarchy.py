"""Mesh hierarchy for the mesh-convolution encoder and decoders (SPEC §3.4).

Per level ``l`` (finest first) the hierarchy holds the coarse mesh, a down-sampling matrix
``D_l`` (n_{l+1} × n_l, a 0/1 selection, one 1 per row), an up-sampling matrix ``U_l``
(n_l × n_{l+1}, convex barycentric weights) and K = 9 neighbourhoods.

Algorithm (facts from the COMA paper, Ranjan et al. ECCV 2018, and its ``mesh_sampling`` as
described in ``notes/peers.md`` §2.1; this is an independent implementation):

* **Decimation** = quadric-error (Garland & Heckbert 1997) **half-edge collapse**: per-face
  plane quadrics from the unit face normal (no area weighting), vertex quadric = sum over incident
  faces; every edge (r, c) costs ``min(p_rᵀ(Q_r+Q_c)p_r, p_cᵀ(Q_r+Q_c)p_c)`` and the endpoint with
  the smaller error survives **at its original position**, so every level's vertices are a subset
  of the finer level's vertices and ``D`` is an exact selection. Edges are processed from one
  global lazy-deletion heap ordered by ``(tier, cost, r, c)`` (deterministic), so templates with
  several connected components (COMA: head + two eyeballs) are decimated jointly and the target
  ``ceil(n / factor)`` is hit **exactly** (one vertex disappears per collapse).
  Differences from the peers' code, all deliberate: collapses that would make the mesh
  non-manifold are refused (link condition: the endpoints' common neighbours must be exactly the
  edge's opposite vertices; no interior edge between two boundary vertices; no opposite vertex may
  drop below valence 3 (interior: 4)); collapses that flip a face normal are deferred to a second
  tier (taken only when nothing else is left). As a consequence a closed component shrinks at most
  to a tetrahedron instead of vanishing (COMA's eyeballs vanish at level 4 in the peers' pickle);
  only if no valid collapse remains does the smallest component that fits the remaining excess
  get removed whole (logged in ``Hierarchy.notes``).
* **Up-sampling**: each fine vertex's nearest point on the coarse surface of its own connected
  component (``igl.point_mesh_squared_distance``; the peers search the whole coarse mesh, so e.g.
  COMA eyeball vertices can take weights from the eyelids) and its barycentric weights in that
  face, clipped to ≥ 0
  and renormalised (the peers solve an unconstrained least-squares system instead, which gives
  weights outside [0, 1] and row sums ≠ 1); kept vertices get identity rows.
* **Neighbourhoods** (LSA-Conv / SIS ``get_adj_trigs`` convention, ``notes/reference_code.md``
  §3.1): slot 0 = the vertex itself, then its first 8 1-ring neighbours in **ascending vertex id**
  order (truncated when the valence exceeds 8), padded with the dummy index ``n_l`` which points
  at an appended zero row.

Entry point (Hydra, ``conf/hierarchy.yaml``)::

    python -m data_pipelines.hierarchy mesh=<template mesh> out=<dir> [overwrite=true]

writes ``<dir>/levels.json`` (``vertices``, ``faces`` = per-level counts, ``checksum``, ...),
``level_<l>.npz`` (V, F, neighbours, template_ids) and ``down_<l>.npz`` / ``up_<l>.npz``
(``scipy.sparse.save_npz``), atomically.
"""
from __future__ import annotations

import heapq
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import as_mesh_arrays, atomic_dir, check_no_repeated_vertex_faces, save_json, sha256_arrays

#: bump when the algorithm changes, so cached hierarchies are rebuilt
ALGORITHM_VERSION = 2
#: neighbourhood width: self + 8 neighbours
K_NEIGHBOURS = 9
NEIGHBOUR_ORDER = "self, then the first 8 1-ring neighbours in ascending vertex id; padding = n_l"


@dataclass
class Hierarchy:
    vertices: list[int]                    # level sizes, finest first
    faces: list[np.ndarray]                # per-level F (int64, local ids of that level)
    level_V: list[np.ndarray]              # per-level positions (float64)
    down: list[sp.csr_matrix]              # D_l: (n_{l+1}, n_l)
    up: list[sp.csr_matrix]                # U_l: (n_l, n_{l+1})
    neighbours: list[np.ndarray]           # (n_l, 9) int64; slot 0 = self; padding = n_l
    template_ids: list[np.ndarray] = field(default_factory=list)  # per level: template vertex ids
    checksum: str = ""                     # template_checksum(V, F, factors, min_vertices)
    notes: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# level sizes, checksum
# ---------------------------------------------------------------------------------------------
def level_sizes(n: int, factors=(4, 4, 4, 4), min_vertices: int = 16) -> list[int]:
    """``[n, ceil(n/f1), ceil(n/f1/f2), ...]``, stopping before a level below ``min_vertices``."""
    sizes = [int(n)]
    for f in factors:
        nxt = int(math.ceil(sizes[-1] / float(f)))
        if nxt < min_vertices or nxt >= sizes[-1]:
            break
        sizes.append(nxt)
    return sizes


def template_checksum(V, F, factors=(4, 4, 4, 4), min_vertices: int = 16) -> str:
    """Cache key of a hierarchy: template arrays + parameters + algorithm version."""
    return sha256_arrays(
        np.asarray(V, dtype=np.float64),
        np.asarray(F, dtype=np.int64),
        np.asarray(factors, dtype=np.float64),
        np.asarray([min_vertices, ALGORITHM_VERSION], dtype=np.int64),
    )


# ---------------------------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------------------------
def _validate(V: np.ndarray, F: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    V, F = as_mesh_arrays(V, F, where)
    check_no_repeated_vertex_faces(F, where)
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    if not used.all():
        raise UserError(f"{where}: field 'vertex' has {int((~used).sum())} vertices not used by any face, first {int(np.flatnonzero(~used)[0])}")
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    if (counts > 2).any():
        raise UserError(f"{where}: field 'face' is not manifold ({int((counts > 2).sum())} edges shared by more than two faces)")
    from data_pipelines.topology import _degenerate_faces, _ids, check_part_topology

    zero = _degenerate_faces(V, F)
    if len(zero):   # quadrics of a zero-area face are undefined; the sphere map refuses it too
        raise UserError(f"{where}: degenerate (zero-area) faces {_ids(zero)}")
    check_part_topology(F, len(V), where)   # orientation and vertex-manifoldness, as parameterize
    return V, F


# ---------------------------------------------------------------------------------------------
# decimation
# ---------------------------------------------------------------------------------------------
def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (k, 3) arrays (cheaper than ``np.cross`` for tiny k)."""
    return np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                     u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                     u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)


def _face_quadrics(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(#V, 4, 4) vertex quadrics: sum of the unit-normal plane quadrics of incident faces."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    ok = length > 0
    n[ok] /= length[ok, None]
    n[~ok] = 0.0
    p = np.concatenate([n, -(n * a).sum(1, keepdims=True)], axis=1)  # (m, 4), plane n·x + d = 0
    K = p[:, :, None] * p[:, None, :]
    Q = np.zeros((len(V), 4, 4))
    for k in range(3):
        np.add.at(Q, F[:, k], K)
    return Q


def _edge_costs(Q: np.ndarray, Vh: np.ndarray, r: np.ndarray, c: np.ndarray):
    """Vectorised half-edge collapse costs → (cost, survivor) for edges (r, c)."""
    Qs = Q[r] + Q[c]
    er = np.einsum("ei,eij,ej->e", Vh[r], Qs, Vh[r])
    ec = np.einsum("ei,eij,ej->e", Vh[c], Qs, Vh[c])
    keep_r = er <= ec
    return np.where(keep_r, er, ec), np.where(keep_r, r, c)


def decimate(V: np.ndarray, F: np.ndarray, target: int, notes: list[str] | None = None):
    """Half-edge-collapse quadric decimation of (V, F) to exactly ``target`` vertices.

    Returns ``(kept, F_coarse)``: ``kept`` (target,) int64 ascending ids of the surviving
    vertices (their positions are ``V[kept]``) and ``F_coarse`` (m', 3) int64 indexing ``kept``.
    Raises ``ValueError`` when ``target`` cannot be reached without breaking the mesh.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    if target >= n:
        return np.arange(n, dtype=np.int64), F.copy()
    notes = notes if notes is not None else []
    Q = _face_quadrics(V, F)
    Vh = np.concatenate([V, np.ones((n, 1))], axis=1)

    faces = F.tolist()
    face_alive = [True] * len(faces)
    vf: list[set] = [set() for _ in range(n)]
    nbr: list[set] = [set() for _ in range(n)]
    for fi, (i, j, k) in enumerate(faces):
        vf[i].add(fi); vf[j].add(fi); vf[k].add(fi)
        nbr[i].update((j, k)); nbr[j].update((i, k)); nbr[k].update((i, j))
    alive = np.ones(n, bool)
    n_alive = n
    version = [0] * n

    def push_edges(r: np.ndarray, c: np.ndarray, heap: list) -> None:
        if len(r) == 0:
            return
        lo, hi = np.minimum(r, c), np.maximum(r, c)
        cost, keep = _edge_costs(Q, Vh, lo, hi)
        for cst, i, j, kp in zip(cost.tolist(), lo.tolist(), hi.tolist(), keep.tolist()):
            heapq.heappush(heap, (0, cst, i, j, kp, version[i], version[j]))

    def all_edges() -> tuple[np.ndarray, np.ndarray]:
        fa = np.array([f for f, ok in zip(faces, face_alive) if ok], dtype=np.int64).reshape(-1, 3)
        e = np.unique(np.sort(fa[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
        return e[:, 0], e[:, 1]

    def is_boundary(x: int) -> bool:
        return len(nbr[x]) != len(vf[x])

    def topology_ok(a: int, b: int) -> bool:
        fab = vf[a] & vf[b]
        if not 1 <= len(fab) <= 2:
            return False
        opp = set()
        for f in fab:
            opp.update(faces[f])
        opp.discard(a); opp.discard(b)
        if (nbr[a] & nbr[b]) != opp:
            return False
        if len(fab) == 2 and is_boundary(a) and is_boundary(b):
            return False
        for x in opp:
            if len(nbr[x]) < (3 if is_boundary(x) else 4):
                return False
        return True

    def flips(a: int, b: int) -> bool:
        moved = [f for f in vf[a] if b not in faces[f]]
        if not moved:
            return False
        tri = np.array([faces[f] for f in moved], dtype=np.int64)
        P = V[tri]
        n_old = _cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        P[tri == a] = V[b]
        n_new = _cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        return bool(((n_old * n_new).sum(1) <= 0).any())

    def collapse(a: int, b: int) -> None:
        nonlocal n_alive
        for f in vf[a] & vf[b]:
            for x in faces[f]:
                vf[x].discard(f)
            face_alive[f] = False
        for f in vf[a]:
            tri = faces[f]
            tri[tri.index(a)] = b
            vf[b].add(f)
        vf[a] = set()
        for x in nbr[a]:
            nbr[x].discard(a)
            if x != b:
                nbr[x].add(b)
                nbr[b].add(x)
        nbr[b].discard(a)
        nbr[a] = set()
        Q[b] += Q[a]
        alive[a] = False
        n_alive -= 1
        version[b] += 1
        version[a] += 1

    def remove_component() -> bool:
        """Drop the smallest connected component that fits the remaining excess (last resort)."""
        nonlocal n_alive
        r, c = all_edges()
        g = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
        _, lab = sp.csgraph.connected_components(g, directed=False)
        ids = np.flatnonzero(alive)
        comp, size = np.unique(lab[ids], return_counts=True)
        fits = size <= n_alive - target
        if not fits.any():
            return False
        pick = comp[fits][np.argmin(size[fits])]
        gone = ids[lab[ids] == pick]
        for x in gone.tolist():
            for f in vf[x]:
                face_alive[f] = False
            vf[x] = set(); nbr[x] = set()
            alive[x] = False
            version[x] += 1
        n_alive -= len(gone)
        notes.append(f"removed a whole component of {len(gone)} vertices (no valid collapse left)")
        return True

    heap: list = []
    push_edges(*all_edges(), heap)
    collapsed_since_rebuild = True
    while n_alive > target:
        if not heap:
            if not collapsed_since_rebuild:
                if remove_component():
                    collapsed_since_rebuild = True
                    continue
                raise ValueError(f"decimation stuck at {n_alive} vertices (target {target}): no collapse keeps the mesh manifold")
            collapsed_since_rebuild = False
            push_edges(*all_edges(), heap)
            continue
        tier, cost, i, j, keep, vi, vj = heapq.heappop(heap)
        if not (alive[i] and alive[j]) or version[i] != vi or version[j] != vj or j not in nbr[i]:
            continue
        b = keep
        a = j if keep == i else i
        if not topology_ok(a, b):
            continue
        if tier == 0 and flips(a, b):
            heapq.heappush(heap, (1, cost, i, j, keep, vi, vj))
            continue
        collapse(a, b)
        collapsed_since_rebuild = True
        nb = np.fromiter(nbr[b], dtype=np.int64, count=len(nbr[b]))
        push_edges(np.full(len(nb), b, dtype=np.int64), nb, heap)

    kept = np.flatnonzero(alive).astype(np.int64)
    remap = np.full(n, -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    Fc = np.array([f for f, ok in zip(faces, face_alive) if ok], dtype=np.int64).reshape(-1, 3)
    return kept, remap[Fc]


# ---------------------------------------------------------------------------------------------
# matrices and neighbourhoods
# ---------------------------------------------------------------------------------------------
def down_matrix(kept: np.ndarray, n_fine: int) -> sp.csr_matrix:
    """0/1 selection D (len(kept) × n_fine), one 1 per row at the kept fine vertex."""
    m = len(kept)
    return sp.csr_matrix((np.ones(m), (np.arange(m), kept)), shape=(m, n_fine))


def component_labels(F: np.ndarray, n: int) -> np.ndarray:
    """Connected component of each of the n vertices over the edges of the faces F."""
    e = np.asarray(F, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return sp.csgraph.connected_components(g, directed=False)[1]


def _nearest_weights(P: np.ndarray, Vc: np.ndarray, Fc: np.ndarray):
    """Nearest point of each P on (Vc, Fc) → (face corner ids (k, 3), convex weights (k, 3))."""
    import igl

    _, I, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), Vc, Fc)
    tri = Fc[I]
    A, B, Cc = (np.ascontiguousarray(Vc[tri[:, k]]) for k in range(3))
    w = igl.barycentric_coordinates(np.ascontiguousarray(C), A, B, Cc)
    w = np.where(np.isfinite(w), w, 0.0)
    w[~(w > 1e-12)] = 0.0  # clip (and drop round-off weights)
    s = w.sum(1)
    bad = s <= 1e-300  # degenerate face: fall back to its nearest corner
    if bad.any():
        d = np.linalg.norm(Vc[tri[bad]] - P[bad, None, :], axis=2)
        w[bad] = 0.0
        w[np.flatnonzero(bad), d.argmin(1)] = 1.0
        s = w.sum(1)
    return tri, w / s[:, None]


def up_matrix(V_fine: np.ndarray, kept: np.ndarray, V_coarse: np.ndarray, F_coarse: np.ndarray,
              F_fine: np.ndarray | None = None) -> sp.csr_matrix:
    """U (n_fine × n_coarse): convex barycentric weights of the nearest coarse surface point.

    Kept vertices get identity rows; other rows have ≤ 3 non-zeros, ≥ 0, summing to 1. With
    ``F_fine`` the nearest point is searched on the coarse faces of the vertex's own connected
    component (so an eyeball vertex never takes weights from the head surface next to it; the
    peers search the whole coarse mesh); a component without coarse faces uses the whole mesh.
    """
    n, m = len(V_fine), len(kept)
    is_kept = np.zeros(n, bool)
    is_kept[kept] = True
    rest = np.flatnonzero(~is_kept)
    rows, cols, vals = [kept], [np.arange(m)], [np.ones(m)]
    Vc = np.ascontiguousarray(V_coarse, dtype=np.float64)
    Fc = np.ascontiguousarray(F_coarse, dtype=np.int64)
    if len(rest):
        if F_fine is not None:
            lab = component_labels(F_fine, n)
            face_lab = lab[kept][Fc[:, 0]]
            groups = [(rest[lab[rest] == c], face_lab == c) for c in np.unique(lab[rest])]
        else:
            groups = [(rest, np.ones(len(Fc), bool))]
        for sel, fmask in groups:
            faces = Fc[fmask] if fmask.any() else Fc
            tri, w = _nearest_weights(V_fine[sel], Vc, np.ascontiguousarray(faces))
            rows.append(np.repeat(sel, 3))
            cols.append(tri.ravel())
            vals.append(w.ravel())
    U = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, m))
    U.sum_duplicates()
    U.eliminate_zeros()
    return U


def neighbourhoods(F: np.ndarray, n: int, k: int = K_NEIGHBOURS) -> np.ndarray:
    """(n, k) int64: self, then the first k−1 1-ring neighbours in ascending id, padded with n."""
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    e = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    e = np.concatenate([e, e[:, ::-1]])
    A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    A.sum_duplicates()
    A.sort_indices()
    out = np.full((n, k), n, dtype=np.int64)
    out[:, 0] = np.arange(n)
    deg = np.diff(A.indptr)
    slot = np.arange(k - 1)
    take = slot[None, :] < deg[:, None]
    pos = A.indptr[:-1, None] + slot[None, :]
    out[:, 1:][take] = A.indices[pos[take]]
    return out


# ---------------------------------------------------------------------------------------------
# build / save / load / cache
# ---------------------------------------------------------------------------------------------
def build_hierarchy(V, F, factors=(4, 4, 4, 4), min_vertices: int = 16, where: str = "template") -> Hierarchy:
    """Decimate ``(V, F)`` level by level (``ceil(n/f)`` vertices) and build D, U, neighbourhoods."""
    V, F = _validate(V, F, where)
    sizes = level_sizes(len(V), factors, min_vertices)
    notes: list[str] = []
    level_V, faces, down, up = [V], [F], [], []
    template_ids = [np.arange(len(V), dtype=np.int64)]
    for l, target in enumerate(sizes[1:]):
        Vl, Fl = level_V[-1], faces[-1]
        level_notes: list[str] = []
        try:
            kept, Fc = decimate(Vl, Fl, target, level_notes)
        except ValueError as exc:
            raise UserError(f"{where}: cannot build hierarchy level {l + 1} ({exc})") from None
        notes.extend(f"level {l + 1}: {s}" for s in level_notes)
        Vc = Vl[kept]
        down.append(down_matrix(kept, len(Vl)))
        up.append(up_matrix(Vl, kept, Vc, Fc, Fl))
        level_V.append(Vc)
        faces.append(Fc)
        template_ids.append(template_ids[-1][kept])
    nbrs = [neighbourhoods(f, len(v)) for v, f in zip(level_V, faces)]
    return Hierarchy(
        vertices=[len(v) for v in level_V], faces=faces, level_V=level_V, down=down, up=up,
        neighbours=nbrs, template_ids=template_ids,
        checksum=template_checksum(V, F, factors, min_vertices), notes=notes,
    )


def _meta(h: Hierarchy, factors, min_vertices) -> dict:
    return {
        "vertices": [int(x) for x in h.vertices],
        "faces": [int(len(f)) for f in h.faces],
        "checksum": h.checksum,
        "factors": [float(f) if float(f) != int(f) else int(f) for f in factors] if factors is not None else None,
        "min_vertices": min_vertices,
        "algorithm_version": ALGORITHM_VERSION,
        "neighbour_order": NEIGHBOUR_ORDER,
        "notes": list(h.notes),
    }


def _write(h: Hierarchy, tmp: Path, meta: dict) -> None:
    for l in range(len(h.vertices)):
        np.savez(tmp / f"level_{l}.npz", V=h.level_V[l], F=h.faces[l], neighbours=h.neighbours[l],
                 template_ids=h.template_ids[l] if h.template_ids else np.arange(h.vertices[l]))
    for l, (D, U) in enumerate(zip(h.down, h.up)):
        sp.save_npz(tmp / f"down_{l}.npz", D.tocsr())
        sp.save_npz(tmp / f"up_{l}.npz", U.tocsr())
    save_json(tmp / "levels.json", meta)


def save_hierarchy(h: Hierarchy, out_dir, *, overwrite: bool = False, factors=(4, 4, 4, 4), min_vertices: int = 16) -> None:
    """Write the hierarchy to ``out_dir`` atomically (see module docstring for the files)."""
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        _write(h, Path(tmp), _meta(h, factors, min_vertices))


def hierarchy_sha256(h: Hierarchy) -> str:
    """sha256 of what a run reads from a hierarchy: every level's V, F, neighbours and template ids,
    and every D/U matrix (CSR indptr, indices, data) — the run's record of the hierarchy it used."""
    import hashlib

    sha = hashlib.sha256()
    # canonical dtypes and CSR form: a hierarchy built in memory and the same one loaded hash alike
    arrays = [np.asarray(a, dtype=np.float64) for a in h.level_V]
    arrays += [np.asarray(a, dtype=np.int64) for a in (*h.faces, *h.neighbours, *h.template_ids)]
    for M in [*h.down, *h.up]:
        M = sp.csr_matrix(M, copy=True)
        M.sum_duplicates()
        M.sort_indices()
        arrays += [M.indptr.astype(np.int64), M.indices.astype(np.int64), M.data.astype(np.float64)]
    for a in arrays:
        a = np.ascontiguousarray(a)
        sha.update(f"{a.dtype.str}{a.shape}".encode())
        sha.update(a.tobytes())
    return sha.hexdigest()


def load_hierarchy(out_dir) -> Hierarchy:
    """Read a directory written by ``save_hierarchy``; ``UserError`` naming the file if broken."""
    out_dir = Path(out_dir)
    meta_path = out_dir / "levels.json"
    try:
        meta = json.loads(meta_path.read_text())
        sizes = [int(x) for x in meta["vertices"]]
    except FileNotFoundError:
        raise UserError(f"{meta_path}: hierarchy file not found") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{meta_path}: field 'vertices' unreadable ({exc})") from None
    level_V, faces, nbrs, tids, down, up = [], [], [], [], [], []
    for l in range(len(sizes)):
        path = out_dir / f"level_{l}.npz"
        try:
            with np.load(path) as z:
                level_V.append(z["V"]); faces.append(z["F"]); nbrs.append(z["neighbours"]); tids.append(z["template_ids"])
        except (OSError, KeyError, ValueError) as exc:
            raise UserError(f"{path}: cannot read hierarchy level ({exc})") from None
        if len(level_V[-1]) != sizes[l]:
            raise UserError(f"{path}: field 'V' has {len(level_V[-1])} rows, levels.json says {sizes[l]}")
    for l in range(len(sizes) - 1):
        for name, lst, shape in (("down", down, (sizes[l + 1], sizes[l])), ("up", up, (sizes[l], sizes[l + 1]))):
            path = out_dir / f"{name}_{l}.npz"
            try:
                M = sp.load_npz(path).tocsr()
            except (OSError, KeyError, ValueError) as exc:
                raise UserError(f"{path}: cannot read sparse matrix ({exc})") from None
            if M.shape != shape:
                raise UserError(f"{path}: matrix shape {M.shape}, expected {shape}")
            lst.append(M)
    return Hierarchy(vertices=sizes, faces=faces, level_V=level_V, down=down, up=up, neighbours=nbrs,
                     template_ids=tids, checksum=str(meta.get("checksum", "")), notes=list(meta.get("notes", [])))


def cached_hierarchy(V, F, cache_dir, factors=(4, 4, 4, 4), min_vertices: int = 16) -> Hierarchy:
    """Load ``cache_dir`` when its checksum matches ``(V, F, factors, min_vertices)``, else build + save."""
    cache_dir = Path(cache_dir)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    want = template_checksum(V, F, factors, min_vertices)
    meta_path = cache_dir / "levels.json"
    if meta_path.is_file():
        try:
            if json.loads(meta_path.read_text()).get("checksum") == want:
                return load_hierarchy(cache_dir)
        except (ValueError, UserError, AttributeError):
            pass  # unreadable cache: rebuild below
    h = build_hierarchy(V, F, factors, min_vertices)
    save_hierarchy(h, cache_dir, overwrite=True, factors=factors, min_vertices=min_vertices)
    return h


# ---------------------------------------------------------------------------------------------
# entry point
# ---------------------------------------------------------------------------------------------
def run(mesh, out, factors=(4, 4, 4, 4), min_vertices: int = 16, overwrite: bool = False) -> dict:
    """Plain entry function: read ``mesh``, build the hierarchy, write ``out``; returns levels.json's
    fields plus ``seconds`` (the build's wall time, printed, not written)."""
    from data_pipelines.mesh_io import read_mesh

    try:
        factors = [float(f) for f in factors]
    except (TypeError, ValueError):
        raise UserError(f"hierarchy: field 'factors' must be a list of numbers, got {factors!r}") from None
    if not factors or any(f <= 1 for f in factors):
        raise UserError(f"hierarchy: field 'factors' must be numbers > 1, got {factors}")
    if int(min_vertices) < 4:
        raise UserError(f"hierarchy: field 'min_vertices' must be ≥ 4, got {min_vertices}")
    factors = [int(f) if f == int(f) else f for f in factors]
    V, F = read_mesh(mesh)
    t0 = time.perf_counter()
    h = build_hierarchy(V, F, factors, int(min_vertices), where=str(mesh))
    meta = _meta(h, factors, int(min_vertices))
    seconds = round(time.perf_counter() - t0, 3)
    # levels.json holds no wall time: a rebuild gives a byte-identical folder, so DVC keeps every
    # stage that depends on it (a time in it would retrain all runs after any rebuild)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        _write(h, Path(tmp), meta)
    return {**meta, "seconds": seconds}


def _hydra_main():
    import hydra
    from omegaconf import DictConfig, OmegaConf

    @hydra.main(config_path="../conf", config_name="hierarchy", version_base=None)
    def main(cfg: DictConfig) -> None:
        _run_cfg(cfg)

    @report_user_errors
    def _run_cfg(cfg) -> None:
        for key in ("mesh", "out"):
            if OmegaConf.is_missing(cfg, key) or cfg.get(key) in (None, ""):
                raise UserError(f"hierarchy: field '{key}' is required (python -m data_pipelines.hierarchy mesh=<path> out=<dir>)")
        meta = run(cfg.mesh, cfg.out, list(cfg.factors), int(cfg.min_vertices), bool(cfg.overwrite))
        print(f"hierarchy: {meta['vertices']} vertices, {meta['faces']} faces, {meta['seconds']} s → {cfg.out}")

    main()


if __name__ == "__main__":
    check_overrides("hierarchy")
    _hydra_main()
