"""``TemplateContext``: everything a method needs about the template, as tensors (SPEC §4).

Holds the template xyz (metres), faces, per-vertex part ids, sphere points (float64 — they stay
float64 until Fourier-encoded), hierarchy level sizes, D/U as index/weight tensors, the K = 9
neighbourhoods per level (slot 0 = self, padding = n_l = the dummy row), each level's 1-ring edge
list (FeaStNet), the template's 1-ring (Laplacian loss) and the training mean/std (V, 3).

Constructors: ``from_arrays`` (plain arrays; what tests use) and ``from_dirs(prepared, sphere,
hierarchy)`` (the data pipelines' loaders, docs/contracts.md), plus ``from_config(cfg)`` which
reads ``cfg.paths.{prepared,sphere,hierarchy}``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from data_pipelines.errors import UserError

from .blocks.pooling import sparse_to_tensors


def dataset_family(name: str | None) -> str:
    """'face' (COMA-like), 'body' (DFAUST-like) or 'generic', from a dataset/source name."""
    n = (name or "").lower()
    if "face" in n or "coma" in n or "head" in n:
        return "face"
    if "body" in n or "dfaust" in n or "smpl" in n:
        return "body"
    return "generic"


def _check_finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise UserError(f"template context: field '{name}' contains NaN or Inf")


def _edges_from_faces(faces: np.ndarray, n: int) -> np.ndarray:
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])
    e = e[e[:, 0] != e[:, 1]]
    e = np.unique(e, axis=0)
    return e.T.copy()                                        # (2, E) directed, both ways


def _edges_from_neighbours(nbr: np.ndarray, n: int) -> np.ndarray:
    nbr = np.asarray(nbr, dtype=np.int64)
    src = np.repeat(np.arange(len(nbr)), nbr.shape[1] - 1)
    dst = nbr[:, 1:].reshape(-1)
    keep = (dst < n) & (dst != src)
    e = np.stack([src[keep], dst[keep]], 1)
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)
    return e.T.copy()


class TemplateContext:
    """Template tensors for the methods (a plain class, not a dataclass: Hydra's ``instantiate``
    would turn a dataclass keyword argument into a structured config)."""

    def __init__(self, name: str, family: str, xyz: torch.Tensor, faces: torch.Tensor,
                 part: torch.Tensor, sphere: torch.Tensor, level_sizes: list[int], down: list[tuple],
                 up: list[tuple], neighbours: list[torch.Tensor], level_edges: list[torch.Tensor],
                 mean: torch.Tensor, std: torch.Tensor):
        self.name = name
        self.family = family
        self.xyz = xyz                      # (V,3) float32 metres
        self.faces = faces                  # (F,3) int64
        self.part = part                    # (V,) int64 part id 0..P-1
        self.sphere = sphere                # (V,3) float64 unit vectors (per-part sphere map)
        self.level_sizes = level_sizes
        self.down = down                    # per level l: (rows, cols, weights, (n_{l+1}, n_l))
        self.up = up                        # per level l: (rows, cols, weights, (n_l, n_{l+1}))
        self.neighbours = neighbours        # per level (n_l, 9) int64, slot 0 self, pad = n_l
        self.level_edges = level_edges      # per level (2, E) int64 1-ring edges (both directions)
        self.mean = mean                    # (V,3) float32
        self.std = std                      # (V,3) float32
        self.counting_only = False          # True: placeholder sphere/neighbourhoods (counts only)
        self.part_names = None              # per part id, where the data names them (manifest part_names)
        self._post_init()

    def __repr__(self) -> str:
        return (f"TemplateContext({self.name!r}, family={self.family!r}, V={self.n_vertices}, "
                f"parts={self.part_sizes}, levels={self.level_sizes})")

    def _post_init(self):
        self.edges = self.level_edges[0] if self.level_edges else torch.as_tensor(
            _edges_from_faces(self.faces.numpy(), self.n_vertices))
        ids = self.part.numpy()
        self.part_vertices = [torch.as_tensor(np.flatnonzero(ids == p)) for p in range(self.n_parts)]

    # -- derived sizes ---------------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def n_parts(self) -> int:
        return int(self.part.max()) + 1

    @property
    def part_sizes(self) -> list[int]:
        return [int(v.numel()) for v in self.part_vertices]

    # -- constructors ----------------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, template_V, faces, part, sphere, level_sizes: Sequence[int] | None = None,
                    down: Sequence[Any] = (), up: Sequence[Any] = (), neighbours: Sequence[Any] = (),
                    mean=None, std=None, level_faces: Sequence[Any] | None = None,
                    name: str = "template", family: str | None = None) -> "TemplateContext":
        V = np.array(template_V, dtype=np.float64)          # copies: inputs may be read-only memmaps
        F = np.array(faces, dtype=np.int64)
        part = np.array(part, dtype=np.int64)
        S = np.array(sphere, dtype=np.float64)
        for fname, arr in (("template_V", V), ("sphere", S)):
            _check_finite(fname, arr)
        n = len(V)
        if part.shape != (n,) or S.shape != (n, 3):
            raise UserError(f"template context: 'part' {part.shape} / 'sphere' {S.shape} do not "
                            f"match {n} template vertices")
        if part.min() < 0 or np.unique(part).size != part.max() + 1:
            raise UserError("template context: part ids must be 0..P-1, every part non-empty")
        mean = np.zeros((n, 3)) if mean is None else np.array(mean, dtype=np.float64)
        std = np.ones((n, 3)) if std is None else np.array(std, dtype=np.float64)
        if mean.shape != (n, 3) or std.shape != (n, 3):
            raise UserError(f"template context: mean {mean.shape} / std {std.shape} must be ({n}, 3)")
        _check_finite("mean", mean), _check_finite("std", std)
        std = np.where(std == 0, 1.0, std)
        nbrs = [np.asarray(a, dtype=np.int64) for a in neighbours]
        sizes = list(level_sizes) if level_sizes is not None else [len(a) for a in nbrs]
        if not nbrs or sizes[0] != n or len(sizes) != len(nbrs) or len(down) != len(sizes) - 1 \
                or len(up) != len(sizes) - 1:
            raise UserError(f"template context: hierarchy does not match the template (level sizes "
                            f"{sizes}, {len(nbrs)} neighbourhoods, {len(down)} D, {len(up)} U, V={n})")
        for l, a in enumerate(nbrs):
            if a.shape[0] != sizes[l] or a.min() < 0 or a.max() > sizes[l]:
                raise UserError(f"template context: neighbours[{l}] has shape {a.shape} / ids "
                                f"outside 0..{sizes[l]} for level size {sizes[l]}")
        d_t = [sparse_to_tensors(m) for m in down]
        u_t = [sparse_to_tensors(m) for m in up]
        for l in range(len(sizes) - 1):
            if tuple(d_t[l][3]) != (sizes[l + 1], sizes[l]) or tuple(u_t[l][3]) != (sizes[l], sizes[l + 1]):
                raise UserError(f"template context: D[{l}] {d_t[l][3]} / U[{l}] {u_t[l][3]} do not "
                                f"match level sizes {sizes[l]}→{sizes[l + 1]}")
        edges = []
        for l in range(len(sizes)):
            lf = None if level_faces is None or l >= len(level_faces) else level_faces[l]
            if l == 0:
                lf = F if lf is None else lf
            edges.append(torch.as_tensor(_edges_from_faces(lf, sizes[l]) if lf is not None and len(lf)
                                         else _edges_from_neighbours(nbrs[l], sizes[l])))
        return cls(name=name, family=family or dataset_family(name),
                   xyz=torch.as_tensor(V, dtype=torch.float32), faces=torch.as_tensor(F),
                   part=torch.as_tensor(part), sphere=torch.as_tensor(S),
                   level_sizes=[int(s) for s in sizes], down=d_t, up=u_t,
                   neighbours=[torch.as_tensor(a) for a in nbrs], level_edges=edges,
                   mean=torch.as_tensor(mean, dtype=torch.float32),
                   std=torch.as_tensor(std, dtype=torch.float32))

    @classmethod
    def from_sizes(cls, n_vertices: int, part_sizes: Sequence[int], level_sizes: Sequence[int],
                   name: str = "template", family: str | None = None, V=None, F=None,
                   part=None) -> "TemplateContext":
        """Count-only context from sizes alone (no data files): placeholder geometry, sphere,
        neighbourhoods (self only) and D/U with the right shapes. Parameter counts depend on
        sizes only, so methods built on it have their exact parameter counts (budget checks)."""
        import scipy.sparse as sp

        L = [int(n) for n in level_sizes]
        if L[0] != n_vertices or sum(part_sizes) != n_vertices:
            raise UserError(f"sizes: level sizes {L} / part sizes {list(part_sizes)} do not add up "
                            f"to {n_vertices} vertices")
        rng = np.random.default_rng(0)
        V = rng.normal(size=(n_vertices, 3)) if V is None else V
        part = np.repeat(np.arange(len(part_sizes)), part_sizes) if part is None else part
        S = rng.normal(size=(n_vertices, 3))
        S /= np.linalg.norm(S, axis=1, keepdims=True)
        ids = np.arange(n_vertices)
        F = np.stack([ids, np.roll(ids, -1), np.roll(ids, -2)], 1) if F is None else F
        nbrs = [np.concatenate([np.arange(n)[:, None], np.full((n, 8), n)], 1) for n in L]
        D = [sp.csr_matrix((np.ones(L[i + 1]), (np.arange(L[i + 1]), np.arange(L[i + 1]))),
                           shape=(L[i + 1], L[i])) for i in range(len(L) - 1)]
        U = [sp.csr_matrix((np.ones(L[i]), (np.arange(L[i]), np.arange(L[i]) % L[i + 1])),
                           shape=(L[i], L[i + 1])) for i in range(len(L) - 1)]
        ctx = cls.from_arrays(V, F, part, S, L, D, U, nbrs, name=name, family=family)
        ctx.counting_only = True
        return ctx

    @classmethod
    def from_dirs(cls, prepared: str | Path, sphere: str | Path, hierarchy: str | Path,
                  name: str | None = None) -> "TemplateContext":
        """Build from a prepared dataset dir, a parameterisation dir and a hierarchy dir."""
        try:
            from data_pipelines.hierarchy import load_hierarchy
            from data_pipelines.parameterize import load_sphere
            from data_pipelines.prepared import load_prepared
        except ImportError as exc:   # pragma: no cover - depends on the pipelines landing
            raise UserError(f"template context: data pipeline loaders unavailable ({exc})") from exc
        for what, p in (("prepared", prepared), ("sphere", sphere), ("hierarchy", hierarchy)):
            if not Path(p).exists():
                raise UserError(f"template context: {what} directory {p} does not exist "
                                f"(run the data pipeline first)")
        ds = load_prepared(prepared)
        sph = load_sphere(sphere)
        h = load_hierarchy(hierarchy)
        manifest = getattr(ds, "manifest", {}) or {}
        nm = name or manifest.get("name") or manifest.get("dataset") or Path(prepared).name
        fam = dataset_family(str(nm) + " " + str(manifest.get("source", "")))
        ctx = cls.from_arrays(ds.template_V, ds.F, sph["part"], sph["sphere"],
                              level_sizes=h.vertices, down=h.down, up=h.up, neighbours=h.neighbours,
                              mean=ds.mean, std=ds.std, level_faces=h.faces, name=str(nm), family=fam)
        ctx.part_names = list(manifest.get("part_names") or []) or None
        return ctx

    @classmethod
    def from_config(cls, cfg) -> "TemplateContext":
        return cls.from_dirs(cfg.paths.prepared, cfg.paths.sphere, cfg.paths.hierarchy,
                             name=str(cfg.dataset.name))

    # -- queries ---------------------------------------------------------------------------------
    def template_query(self) -> dict:
        return {"part": self.part, "sphere": self.sphere, "xyz": self.xyz, "mean": self.mean,
                "std": self.std, "ids": torch.arange(self.n_vertices)}

    def query_from_faces(self, face_ids, bary) -> dict:
        """Dense query points given as template face id + barycentric weights (SPEC §6).

        Sphere point = normalised barycentric interpolation of the corner sphere points; corners of
        another part than the dominant corner (largest λ) are dropped (only faces across part
        borders of label-split templates have such corners). xyz/mean/std are interpolated
        linearly (decoded outputs are in the normalised space of the interpolated stats).
        """
        fid = torch.as_tensor(np.asarray(face_ids), dtype=torch.long)
        lam = torch.as_tensor(np.asarray(bary), dtype=torch.float64)
        if not torch.isfinite(lam).all():
            raise UserError("query: barycentric weights contain NaN or Inf")
        corners = self.faces[fid]                                   # (Q,3)
        cpart = self.part[corners]
        dom = cpart.gather(1, lam.argmax(1, keepdim=True)).squeeze(1)
        w = lam * (cpart == dom[:, None])
        w = w / w.sum(1, keepdim=True)
        s = (w[..., None] * self.sphere[corners]).sum(1)
        s = s / s.norm(dim=1, keepdim=True)
        lin = lambda a: (lam[..., None].to(a.dtype) * a[corners]).sum(1)
        return {"part": dom, "sphere": s, "xyz": lin(self.xyz), "mean": lin(self.mean),
                "std": lin(self.std)}

    def query_from_sphere(self, sphere, part) -> dict:
        """Arbitrary sphere points (Q,3) float64 with their part ids (Q,) (SIS-style decoders only)."""
        s = torch.as_tensor(np.asarray(sphere), dtype=torch.float64)
        p = torch.as_tensor(np.asarray(part), dtype=torch.long)
        if not torch.isfinite(s).all():
            raise UserError("query: sphere points contain NaN or Inf")
        if p.numel() and (p.min() < 0 or p.max() >= self.n_parts):
            raise UserError(f"query: part ids outside 0..{self.n_parts - 1}")
        return {"part": p, "sphere": s / s.norm(dim=-1, keepdim=True)}
