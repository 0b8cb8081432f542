"""Split a template into genus-0 parts and check their topology (SPEC §3.1).

Parts are taken either from connected components (face adjacency through shared edges, numbered in
order of their smallest vertex id) or from a per-vertex label (a face belongs to a part iff its three
vertices carry that label; part id = label value). Every part is checked for degenerate faces,
unreferenced vertices, edge- and vertex-manifoldness, consistent orientation and genus
g = (2 − χ − b)/2 (b boundary loops); problems raise ``UserError`` naming ``where`` and the ids.
Template vertex ids are never renumbered: each part keeps its ascending template ids.
Everything is vectorised (numpy / scipy.sparse); only boundary loops are walked in Python.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from data_pipelines.errors import UserError
from data_pipelines.mesh_io import as_mesh_arrays, id_list, repeated_vertex_faces

__all__ = ["Part", "split_parts", "boundary_loops", "euler_characteristic", "check_part_topology"]

_MAX_IDS = 10  # how many offending ids an error message lists


@dataclass(frozen=True)
class Part:
    """One part of a template: its template vertex ids and its faces in local indices."""

    part_id: int                 # component index (ordered by smallest vertex id) or label value
    name: str                    # "component<k>" or the label's name
    vertices: np.ndarray         # (n,) int64 template vertex ids, ascending
    template_faces: np.ndarray   # (m,) int64 rows of the template F lying fully inside the part
    faces: np.ndarray            # (m,3) int64 local indices into `vertices`, same order and winding
    # topology of the (open) part, filled in by split_parts
    euler: int = 0
    boundary_loops: int = 0
    genus: int = 0
    loops: tuple = field(default=(), repr=False, compare=False)  # local-index loops (np arrays)


_ids = id_list


def _degenerate_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Faces with a repeated vertex or (numerically) zero area, relative to the mean edge length."""
    rep = repeated_vertex_faces(F)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    dbl = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    e2 = np.maximum.reduce([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)])
    # area relative to the squared longest edge: 1e-14 ≈ float64 round-off on the cross product
    return np.flatnonzero(rep | ~(dbl > 1e-14 * e2) | (e2 == 0))


def _id_map(ids: np.ndarray | None):
    """local index array → the ids an error names (``ids[local]``; the local ones when ``ids`` is None)."""
    return (lambda a: np.asarray(a)) if ids is None else (lambda a: np.asarray(ids)[np.asarray(a, dtype=np.int64)])


def _edges(F: np.ndarray):
    """Directed half-edges (3m,2), their undirected edge id (3m,), the unique undirected edges."""
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # half-edge of corner k: F[k]→F[k+1]
    n = int(F.max()) + 1 if len(F) else 1
    ukey = np.minimum(he[:, 0], he[:, 1]) * n + np.maximum(he[:, 0], he[:, 1])   # int64 keys: fast unique
    keys, inv, counts = np.unique(ukey, return_inverse=True, return_counts=True)
    uniq = np.stack([keys // n, keys % n], 1)
    return he, inv.ravel(), uniq, counts


def euler_characteristic(F: np.ndarray, n_vertices: int | None = None) -> int:
    """χ = V − E + F, with V the referenced vertices (or ``n_vertices``)."""
    F = np.asarray(F, dtype=np.int64)
    nv = len(np.unique(F)) if n_vertices is None else int(n_vertices)
    _, _, uniq, _ = _edges(F)
    return nv - len(uniq) + len(F)


def boundary_loops(F: np.ndarray, n_vertices: int, where: str = "mesh",
                   vertex_ids: np.ndarray | None = None) -> list[np.ndarray]:
    """Boundary loops of an edge-manifold, consistently oriented mesh, in boundary half-edge order.

    A boundary half-edge is a face half-edge (i → j) whose reverse (j → i) is in no face; each loop
    follows these half-edges (loop[k] → loop[k+1] is a face half-edge). Loops start at their smallest
    vertex id and are sorted by it. Raises ``UserError`` if a vertex starts two boundary half-edges
    (non-manifold boundary vertex). ``vertex_ids``: the ids errors name (a part's template ids; default
    the local ones).
    """
    vid = _id_map(vertex_ids)
    F = np.asarray(F, dtype=np.int64)
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = int(n_vertices)
    key = he[:, 0] * n + he[:, 1]
    rkey = he[:, 1] * n + he[:, 0]
    bnd = he[~np.isin(key, rkey)]
    if len(bnd) == 0:
        return []
    starts, cnt = np.unique(bnd[:, 0], return_counts=True)
    if (cnt > 1).any():
        raise UserError(f"{where}: boundary loop is not simple: it touches itself or another loop (pinched) at vertices {_ids(vid(starts[cnt > 1]))}")
    nxt = np.full(n, -1, dtype=np.int64)
    nxt[bnd[:, 0]] = bnd[:, 1]
    seen = np.zeros(n, dtype=bool)
    loops = []
    for s in np.sort(bnd[:, 0]):
        if seen[s]:
            continue
        loop = [s]
        seen[s] = True
        v = nxt[s]
        while v != s:
            if v < 0 or seen[v]:
                raise UserError(f"{where}: boundary at vertex {int(vid(np.array([v]))[0])} does not close into a loop")
            seen[v] = True
            loop.append(v)
            v = nxt[v]
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def check_part_topology(F: np.ndarray, n_vertices: int, where: str, vertex_ids: np.ndarray | None = None,
                        face_ids: np.ndarray | None = None) -> tuple[int, list[np.ndarray]]:
    """Check one part (local indices) for manifoldness/orientation; return (χ, boundary loops).

    Edge-manifold: each undirected edge used by ≤ 2 faces. Orientation: an edge used by 2 faces
    appears once in each direction. Vertex-manifold: the faces around each vertex form one fan
    (components of the corner graph linked across interior edges, counted per vertex). Errors name
    ``vertex_ids[i]`` / ``face_ids[f]`` (a part's template vertex and face ids) where given, so a user
    finds them in the file; the local ids otherwise.
    """
    vid, fid = _id_map(vertex_ids), _id_map(face_ids)
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    he, inv, uniq, counts = _edges(F)
    if (counts > 2).any():
        bad = vid(uniq[counts > 2])
        raise UserError(f"{where}: non-manifold edges (used by more than 2 faces) at vertex pairs "
                        + "; ".join(f"({int(a)}, {int(b)})" for a, b in bad[:_MAX_IDS]))
    # orientation: duplicated directed half-edge
    key = he[:, 0] * n_vertices + he[:, 1]
    uk, kc = np.unique(key, return_counts=True)
    if (kc > 1).any():
        dup = np.isin(key, uk[kc > 1])
        faces = np.unique(np.flatnonzero(dup) % m)
        raise UserError(f"{where}: inconsistent face orientation (an edge is used twice in the same direction) at faces {_ids(fid(faces))}")
    # vertex manifoldness: corner graph. Corner c = (face f, slot k) ↔ vertex F[f,k].
    # Half-edge row r = k*m + f goes F[f,k] → F[f,(k+1)%3]; interior edge joins two half-edges.
    order = np.argsort(inv, kind="stable")
    inv_s = inv[order]
    pair_start = np.flatnonzero(np.r_[True, inv_s[1:] != inv_s[:-1]])
    pair_len = np.diff(np.r_[pair_start, len(inv_s)])
    two = pair_start[pair_len == 2]
    h1, h2 = order[two], order[two + 1]          # opposite half-edges of interior edges
    f1, k1 = h1 % m, h1 // m
    f2, k2 = h2 % m, h2 // m
    # h1: a→b is corner (f1,k1) for a and (f1,k1+1) for b; h2: b→a is corner (f2,k2) for b, (f2,k2+1) for a
    c1a = k1 * m + f1
    c1b = ((k1 + 1) % 3) * m + f1
    c2b = k2 * m + f2
    c2a = ((k2 + 1) % 3) * m + f2
    rows = np.concatenate([c1a, c1b])
    cols = np.concatenate([c2a, c2b])
    G = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(3 * m, 3 * m))
    _, lab = connected_components(G, directed=False)
    corner_vertex = F.T.ravel()                   # corner index k*m+f → F[f,k]
    nl = int(lab.max()) + 1
    pairs = np.unique(corner_vertex * nl + lab)
    fans = np.bincount(pairs // nl, minlength=n_vertices)
    if (fans > 1).any():
        bad = np.flatnonzero(fans > 1)
        # a boundary vertex with two fans: a boundary loop passes through it twice (pinched)
        he_b = he[~np.isin(he[:, 0] * n_vertices + he[:, 1], he[:, 1] * n_vertices + he[:, 0])]
        pinched = np.intersect1d(bad, he_b[:, 0])
        if len(pinched):
            raise UserError(f"{where}: boundary loop is not simple: it touches itself or another loop (pinched) at vertices {_ids(vid(pinched))}; "
                            "a hole must be bounded by a simple loop — remove the faces between the touching parts or split there")
        raise UserError(f"{where}: non-manifold vertices (faces around them form more than one fan) at vertices {_ids(vid(bad))}")
    chi = n_vertices - len(uniq) + m
    loops = boundary_loops(F, n_vertices, where, vertex_ids)
    return chi, loops


def _name_for(names, pid: int, default: str) -> str:
    if names is None:
        return default
    if isinstance(names, Mapping):
        return str(names.get(pid, default))
    if 0 <= pid < len(names):
        return str(names[pid])
    return default


def split_parts(V, F, labels=None, names: Sequence[str] | Mapping[int, str] | None = None,
                where: str = "template") -> list[Part]:
    """Split (V, F) into parts and check each; see the module docstring.

    ``labels``: optional (V,) integer array; ``names``: optional names indexed by part id (a sequence
    indexed by component number / label value, or a mapping). Rejects genus > 0, non-manifold
    edges/vertices, inconsistent orientation, degenerate faces, unreferenced vertices and (with
    labels) label values whose faces form more than one component.
    """
    V, F = as_mesh_arrays(V, F, where)
    nv, m = len(V), len(F)
    deg = _degenerate_faces(V, F)
    if len(deg):
        raise UserError(f"{where}: degenerate (zero-area) faces {_ids(deg)}")
    used = np.zeros(nv, dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise UserError(f"{where}: unreferenced vertices (in no face) {_ids(np.flatnonzero(~used))}")

    if labels is None:
        # components over face adjacency through shared edges
        he, inv, uniq, _ = _edges(F)
        fidx = np.tile(np.arange(m), 3)
        inc = sp.coo_matrix((np.ones(3 * m), (fidx, inv)), shape=(m, len(uniq))).tocsr()
        ncomp, flab = connected_components(inc @ inc.T, directed=False)
        # order components by smallest vertex id
        vmin = np.full(ncomp, nv, dtype=np.int64)
        np.minimum.at(vmin, flab, F.min(axis=1))
        rank = np.empty(ncomp, dtype=np.int64)
        rank[np.argsort(vmin, kind="stable")] = np.arange(ncomp)
        face_part = rank[flab]
        # a vertex in two components is a non-manifold (touching) vertex
        vp = np.unique(F.ravel() * ncomp + np.repeat(face_part, 3))
        vp = np.stack([vp // ncomp, vp % ncomp], 1)
        cnt = np.bincount(vp[:, 0], minlength=nv)
        if (cnt > 1).any():
            raise UserError(f"{where}: non-manifold vertices shared by separate components {_ids(np.flatnonzero(cnt > 1))}")
        part_ids = np.arange(ncomp)
        vertex_part = np.empty(nv, dtype=np.int64)
        vertex_part[vp[:, 0]] = vp[:, 1]
        default_name = "component{}"
    else:
        lab = np.asarray(labels)
        if lab.shape != (nv,):
            raise UserError(f"{where}: field 'labels' must have shape ({nv},), got {lab.shape}")
        if not np.issubdtype(lab.dtype, np.integer) or lab.dtype == np.bool_:
            raise UserError(f"{where}: field 'labels' must be integers, got dtype {lab.dtype}")
        vertex_part = lab.astype(np.int64)
        fl = vertex_part[F]
        inside = (fl[:, 0] == fl[:, 1]) & (fl[:, 1] == fl[:, 2])
        face_part = np.where(inside, fl[:, 0], np.iinfo(np.int64).min)
        part_ids = np.unique(vertex_part)
        default_name = "part{}"
        covered = np.zeros(nv, dtype=bool)
        covered[F[inside].ravel()] = True
        if not covered.all():
            raise UserError(f"{where}: vertices in no face of their own label's part (every face around them "
                            f"straddles parts) {_ids(np.flatnonzero(~covered))}")

    order = np.argsort(face_part, kind="stable")
    fp_sorted = face_part[order]
    vorder = np.argsort(vertex_part, kind="stable")
    vp_sorted = vertex_part[vorder]
    if names is not None and not isinstance(names, Mapping) and len(names) != int(part_ids.max()) + 1:
        # e.g. SMPL's 10 names given for labels prepare already merged into 6: the legs would be called hands
        raise UserError(f"{where}: part_names has {len(names)} names for {'labels' if labels is not None else 'components'} "
                        f"0..{int(part_ids.max())} ({len(part_ids)} parts); give one name per part (the prepared "
                        "dataset's are manifest.json's part_names)")
    parts = []
    for pid in part_ids:
        lo, hi = np.searchsorted(fp_sorted, [pid, pid + 1])
        tf = np.sort(order[lo:hi])
        vlo, vhi = np.searchsorted(vp_sorted, [pid, pid + 1])
        verts = np.sort(vorder[vlo:vhi]).astype(np.int64)
        local = np.full(nv, -1, dtype=np.int64)
        local[verts] = np.arange(len(verts))
        lf = local[F[tf]]
        name = _name_for(names, int(pid), default_name.format(int(pid)))
        pwhere = f"{where}: part {int(pid)} ({name})"
        if len(tf) == 0:
            raise UserError(f"{pwhere}: has no faces")
        if labels is not None:
            # a label part must be one connected piece
            he, inv, uniq, _ = _edges(lf)
            fidx = np.tile(np.arange(len(lf)), 3)
            inc = sp.coo_matrix((np.ones(3 * len(lf)), (fidx, inv)), shape=(len(lf), len(uniq))).tocsr()
            nc, _ = connected_components(inc @ inc.T, directed=False)
            if nc > 1:
                raise UserError(f"{pwhere}: faces form {nc} connected pieces; a part must be one piece")
        chi, loops = check_part_topology(lf, len(verts), pwhere, verts, tf)
        b = len(loops)
        g2 = 2 - chi - b
        if g2 != 0:
            genus = g2 / 2
            raise UserError(f"{pwhere}: genus {genus:g} (χ = {chi}, {b} boundary loops); only genus-0 parts "
                            f"can be mapped to a sphere — cut handles or split the part")
        parts.append(Part(part_id=int(pid), name=name, vertices=verts, template_faces=tf.astype(np.int64),
                          faces=lf, euler=int(chi), boundary_loops=b, genus=0, loops=tuple(loops)))
    return parts
