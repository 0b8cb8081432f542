"""Per-part spherical parameterisation of a template (entry point; SPEC §3.1–3.3).

    python -m data_pipelines.parameterize mesh=<path .obj/.ply> out=<dir> [labels=<path .npy>]

Splits the template into parts (connected components, or per-vertex labels), closes every part's
boundary loops index-stably (``holes.fill_and_map``: where a patch folds, the map picks the patch), maps each closed part conformally to the unit
sphere (``spherical.spherical_map``) and writes, atomically:

* ``<dir>/sphere.npz``: ``part`` (V,) int64, ``sphere`` (V,3) float64, ``theta_phi`` (V,2) for every
  template vertex in input order; plus, per part i (in part order), ``p<i>_vertices`` (template ids of
  the closed part's first rows), ``p<i>_faces`` (closed faces, local; the first
  ``p<i>_n_template_faces`` rows are the part's template faces), ``p<i>_sphere`` (closed rows,
  fill vertices last) and ``part_ids`` (P,), for dense decoding inside fill patches;
  and ``map_method`` (the ``map_method`` it was built with; the runs check it against ``sphere_map``);
* ``<dir>/quality.json``: one object per part (``map_quality`` statistics over the part's template
  faces, ``min_sphere_edge`` and ``log_area_std`` included; ``flips``, ``flipped_area_fraction``,
  ``closed_min_relative_area`` and ``geodesic_area_fraction`` over all closed faces, fill faces
  included, whose fill vertices sphere.npz does not store on the mesh side; ``flips_template`` over
  the template faces), with
  ``candidates`` (every candidate map: method, flips, angle error, log-area std, min sphere edge,
  seconds, chosen) and, for ``map_method=balanced``, ``balanced`` (sweeps, goal_reached, figures
  before and after) and ``conformal_method``.

Definitions (``spherical.map_quality``): triangles are flat on both sides (chordal on the sphere), so
angle errors are per corner |mesh angle − chordal angle| in degrees (std: population, ddof 0); area
ratios are normalised by the faces' own totals (not 4π); ``centroid_norm`` is Baden's |Σ m_T ĉ_T|
(mesh-area weights m_T, unit face directions ĉ_T), the quantity Möbius centring drives to 0, not the
centroid of the mapped surface; ``min_sphere_edge`` and ``crowded_edges`` (shorter than
``CROWDED_EDGE``) count each template edge once. With labels, a face whose corners carry two labels
belongs to no part (its edges join two parts' maps), so a part's ``faces`` can sum to fewer than the
template's.

``map_method=balanced`` (conf/parameterize.yaml ``balanced.*``): a part whose map does not reach the
goal within ``balanced.max_sweeps`` gets a warning naming it; its map is still flip-free and written.

Exit 0 only when every part is closed genus 0 with 0 flipped faces; otherwise ``error: …`` on
stderr, exit 2, and no output directory.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np

from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.holes import fill_and_map
from data_pipelines.mesh_io import atomic_dir, read_mesh, save_json, sha256_arrays
from data_pipelines.spherical import MAP_METHODS, map_quality, spherical_map, theta_phi
from data_pipelines.topology import euler_characteristic, split_parts

__all__ = ["ClosedPart", "Parameterization", "parameterize", "save_parameterization", "load_sphere",
           "sphere_template_checksum", "load_labels", "run", "main"]


@dataclass
class ClosedPart:
    """A part closed by hole filling, with its sphere map."""

    part_id: int
    name: str
    vertices: np.ndarray        # (n,) template ids of rows 0..n-1 of V/sphere
    template_faces: np.ndarray  # (m,) rows of the template F = rows 0..m-1 of F
    V: np.ndarray               # (n+k, 3) positions; fill vertices last
    F: np.ndarray               # (m+t, 3) local faces; fill faces last
    sphere: np.ndarray          # (n+k, 3) unit vectors

    @property
    def n_template_faces(self) -> int:
        return len(self.template_faces)


@dataclass
class Parameterization:
    """Sphere map of a whole template: per template vertex, plus the closed parts."""

    part: np.ndarray            # (V,) int64 part id per template vertex
    sphere: np.ndarray          # (V,3) float64
    theta_phi: np.ndarray       # (V,2) float64
    quality: list               # one dict per part
    parts: list                 # list[ClosedPart]
    template_checksum: str = ""  # sphere_template_checksum(V, F) of the template it maps


# template edges shorter than this on the unit sphere: a float32 decoder can hardly tell their
# vertices apart, and det(s_i, s_j, s_k) of their faces is at the mercy of round-off
CROWDED_EDGE = 1e-6


def parameterize(V, F, labels=None, part_names=None, *, method: str = "auto", compare_below: int = 2000,
                 strict: bool = True, where: str = "template", balanced: dict | None = None,
                 max_triangles: int = 6) -> Parameterization:
    """Split, close and map every part of (V, F); see the module docstring.

    ``strict``: raise ``UserError`` when a part cannot be mapped without flipped faces.
    ``balanced``: keyword arguments of ``balanced.balanced_map`` (``method="balanced"``).
    """
    parts = split_parts(V, F, labels=labels, names=part_names, where=where)
    V = np.ascontiguousarray(V, dtype=np.float64)
    nv = len(V)
    part = np.full(nv, -1, dtype=np.int64)
    sphere = np.full((nv, 3), np.nan)
    quality, closed = [], []
    for p in parts:
        pwhere = f"{where}: part {p.part_id} ({p.name})"
        Vp = V[p.vertices]
        n = len(p.vertices)
        map_s = []

        def map_closed(Vc, Fc):   # the map decides between hole-fill candidates (holes.fill_and_map)
            m = spherical_map(Vc, Fc, mass_faces=len(p.faces), method=method, compare_below=compare_below,
                              max_triangles=max_triangles, balanced=balanced)
            map_s.append(m.seconds)
            return map_quality(Vc, Fc, m.sphere)["flips"], map_quality(Vp, p.faces, m.sphere[:n])["angle_error_mean"], m

        t0 = time.perf_counter()
        Vc, Fc, finfo, m = fill_and_map(Vp, p.faces, map_closed, where=pwhere)
        fill_s = time.perf_counter() - t0 - sum(map_s)
        q_t = map_quality(Vp, p.faces, m.sphere[:n])
        q_c = map_quality(Vc, Fc, m.sphere)
        rec = {
            "part": p.part_id, "name": p.name,
            "vertices": int(n), "faces": int(len(p.faces)),
            "fill_vertices": int(len(Vc) - n), "fill_faces": int(len(Fc) - len(p.faces)),
            "boundary_loops": int(p.boundary_loops), "euler_open": int(p.euler),
            "euler": int(euler_characteristic(Fc, len(Vc))), "genus": 0,
            "flips": q_c["flips"], "flips_template": q_t["flips"],
            "flipped_area_fraction": q_c["flipped_area_fraction"],
            "map_method": method, "method": m.method, "seconds": round(m.seconds, 6),
            "fill_seconds": round(fill_s, 6),
            "big_face": m.info.get("big_face"), "centre_iterations": m.info.get("centre_iterations"),
            "fill_loops": finfo["loops"], "fill_maps": finfo["fill_maps"], "closed_min_relative_area": q_c["min_relative_area"],
        }
        for k in ("angle_error_mean", "angle_error_median", "angle_error_p99", "angle_error_std",
                  "log_area_std", "log_area_abs_mean", "log_area_nonfinite", "min_relative_area",
                  "centroid_norm", "unit_norm_error", "finite"):
            rec[k] = q_t[k]
        rec["geodesic_area_fraction"] = q_c["geodesic_area_fraction"]
        pairs = np.unique(np.sort(np.stack([p.faces, np.roll(p.faces, -1, axis=1)], -1).reshape(-1, 2), axis=1), axis=0)
        edges = np.linalg.norm(m.sphere[:n][pairs[:, 0]] - m.sphere[:n][pairs[:, 1]], axis=1)   # each edge once
        rec["min_sphere_edge"] = float(edges.min())
        rec["crowded_edges"] = int((edges < CROWDED_EDGE).sum())
        # every candidate map with its figures (method, flips, angle error, log-area std, min edge, s);
        # an untangled one names the candidate it was made from (of_attempt: its index here)
        rec["candidates"] = [{k: a[k] for k in ("method", "method_name", "big_face", "tol", "of_attempt", "flips",
                                                "angle_error_mean", "log_area_std", "min_sphere_edge",
                                                "seconds", "chosen", "error") if k in a}
                             for a in m.info.get("attempts", [])]
        if "balanced" in m.info:
            b = m.info["balanced"]
            rec["conformal_method"] = m.info["conformal_method"]
            rec["balanced"] = {k: (round(v, 6) if k == "seconds" else v) for k, v in b.items()}
        if strict and (rec["flips"] > 0 or not q_c["finite"]):
            raise UserError(f"{pwhere}: spherical map has {rec['flips']} flipped faces after every method "
                            f"({', '.join(a['method'] for a in m.info.get('attempts', []))}); the part may be too long "
                            f"and thin or badly triangulated — split it into shorter parts")
        part[p.vertices] = p.part_id
        sphere[p.vertices] = m.sphere[:n]
        quality.append(rec)
        closed.append(ClosedPart(p.part_id, p.name, p.vertices, p.template_faces, Vc, Fc, m.sphere))
    return Parameterization(part=part, sphere=sphere, theta_phi=theta_phi(sphere), quality=quality, parts=closed,
                            template_checksum=sphere_template_checksum(V, F))


def sphere_template_checksum(V, F) -> str:
    """Which template a sphere map belongs to: sha256 of V (float64) and F (int64). Stored in
    sphere.npz (``template_checksum``); the runs refuse a map of another template (benchmarks/rundata.py)."""
    return sha256_arrays(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))


def save_parameterization(p: Parameterization, out_dir, *, overwrite: bool = False) -> Path:
    """Write ``sphere.npz`` and ``quality.json`` into ``out_dir`` atomically (must not exist or be empty)."""
    methods = sorted({str(q.get("map_method", "auto")) for q in p.quality}) or ["auto"]
    arrays = {"part": p.part.astype(np.int64), "sphere": p.sphere.astype(np.float64),
              "map_method": np.array(",".join(methods)),   # checked by the runs (benchmarks/rundata.py)
              "template_checksum": np.array(p.template_checksum),   # so is this
              "theta_phi": p.theta_phi.astype(np.float64),
              "part_ids": np.array([c.part_id for c in p.parts], dtype=np.int64)}
    for i, c in enumerate(p.parts):
        arrays[f"p{i}_vertices"] = c.vertices.astype(np.int64)
        arrays[f"p{i}_faces"] = c.F.astype(np.int64)
        arrays[f"p{i}_sphere"] = c.sphere.astype(np.float64)
        arrays[f"p{i}_n_template_faces"] = np.int64(c.n_template_faces)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        with open(tmp / "sphere.npz", "wb") as fh:
            np.savez(fh, **arrays)
        save_json(tmp / "quality.json", p.quality)
    return out_dir


def load_sphere(out_dir) -> dict:
    """Read ``<out_dir>/sphere.npz`` → dict of arrays (at least 'part', 'sphere', 'theta_phi'), checked."""
    path = Path(out_dir) / "sphere.npz"
    if not path.is_file():
        raise UserError(f"{path}: sphere map not found (run python -m data_pipelines.parameterize first)")
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except Exception as exc:
        raise UserError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    for k in ("part", "sphere", "theta_phi"):
        if k not in d:
            raise UserError(f"{path}: field {k!r} missing")
    n = len(d["part"])
    if d["part"].shape != (n,) or d["sphere"].shape != (n, 3) or d["theta_phi"].shape != (n, 2):
        raise UserError(f"{path}: fields 'part' {d['part'].shape}, 'sphere' {d['sphere'].shape}, "
                        f"'theta_phi' {d['theta_phi'].shape} do not agree")
    if not np.isfinite(d["sphere"]).all() or np.abs(np.linalg.norm(d["sphere"], axis=1) - 1).max() > 1e-9:
        raise UserError(f"{path}: field 'sphere' is not unit vectors")
    return d


def load_labels(path, n_vertices: int) -> np.ndarray:
    """Read a (V,) integer label array from ``.npy``; errors name the file and field."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: labels file not found")
    try:
        lab = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise UserError(f"{path}: cannot read labels ({type(exc).__name__}: {exc})") from None
    if not isinstance(lab, np.ndarray):
        raise UserError(f"{path}: field 'labels' must be a single .npy array")
    if lab.ndim != 1:
        raise UserError(f"{path}: field 'labels' must have shape ({n_vertices},), got {lab.shape}")
    if len(lab) != n_vertices:
        raise UserError(f"{path}: field 'labels' has {len(lab)} entries but the mesh has {n_vertices} vertices")
    if not np.issubdtype(lab.dtype, np.integer) or lab.dtype == np.bool_:
        raise UserError(f"{path}: field 'labels' must be integers, got dtype {lab.dtype}")
    return lab.astype(np.int64)


BALANCED_KEYS = {"alpha": float, "goal_log_area_std": float, "goal_min_edge": float, "max_sweeps": int}


def balanced_settings(node) -> dict:
    """``balanced.*`` of conf/parameterize.yaml → keyword arguments of ``balanced_map`` (checked)."""
    if node is None:
        return {}
    out = {}
    for k in node:
        if k not in BALANCED_KEYS:
            raise UserError(f"balanced.{k}: unknown key (one of {', '.join(BALANCED_KEYS)})")
        try:
            v = BALANCED_KEYS[k](node[k])
        except (TypeError, ValueError):
            raise UserError(f"balanced.{k}: must be a number, got {node[k]!r}") from None
        if not v > 0 or not np.isfinite(v):
            raise UserError(f"balanced.{k}: must be positive, got {node[k]!r}")
        out[k] = v
    return out


def run(cfg) -> Path:
    """The entry point's work on a plain config (mapping with mesh, out, labels, …)."""
    get = cfg.get
    if not get("mesh"):
        raise UserError("mesh: required (pass mesh=<path to .obj/.ply>)")
    if not get("out"):
        raise UserError("out: required (pass out=<new output directory>)")
    out = Path(str(get("out")))
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out}: output exists and is not an empty directory (remove it or choose another)")
    mesh = Path(str(get("mesh")))
    V, F = read_mesh(mesh)
    labels = load_labels(get("labels"), len(V)) if get("labels") else None
    names = get("part_names")
    names = list(names) if names is not None else None
    map_method = str(get("map_method", "auto"))
    if map_method not in MAP_METHODS:
        raise UserError(f"map_method: must be one of {', '.join(MAP_METHODS)}, got {map_method!r}")
    balanced = balanced_settings(get("balanced"))
    big = get("big_triangles", 6)
    if not isinstance(big, int) or isinstance(big, bool) or big < 1:
        raise UserError(f"big_triangles: must be a positive integer, got {big!r}")
    p = parameterize(V, F, labels, names, method=map_method, compare_below=int(get("compare_below", 2000)),
                     where=str(mesh), balanced=balanced, max_triangles=big)
    save_parameterization(p, out)
    for q in p.quality:
        print(f"part {q['part']} {q['name']}: {q['vertices']} v (+{q['fill_vertices']} fill), flips {q['flips']}, "
              f"angle error mean/median/p99 {q['angle_error_mean']:.3f}/{q['angle_error_median']:.3f}/"
              f"{q['angle_error_p99']:.3f} deg, {q['method']}, {q['seconds']:.3f} s")
    for q in p.quality:
        if q["crowded_edges"]:
            print(f"warning: part {q['part']} {q['name']}: {q['crowded_edges']} template edges shorter than "
                  f"{CROWDED_EDGE:g} on the sphere (min {q['min_sphere_edge']:.1e}; area distortion log std "
                  f"{q['log_area_std']:.1f}): the conformal map crowds this part's vertices; split it into "
                  "shorter, rounder parts (labels=…)", file=sys.stderr)
    for q in p.quality:
        if q["method"].startswith("tutte"):
            print(f"warning: {mesh}: part {q['part']} ({q['name']}): every conformal map of it folds faces, so "
                  f"it has the mean-value Tutte embedding ({q['method']}: 0 flips, angle error mean "
                  f"{q['angle_error_mean']:.1f}°); remesh the part more regularly or split it", file=sys.stderr)
    for q in p.quality:
        b = q.get("balanced")
        if b and not b["goal_reached"]:
            print(f"warning: {mesh}: part {q['part']} ({q['name']}): balanced map did not reach its goal within "
                  f"balanced.max_sweeps={b['max_sweeps']} (log-area std {b['log_area_std']:.2f}, goal ≤ "
                  f"{b['goal_log_area_std']:g}; min sphere edge {b['min_sphere_edge']:.1e}, goal ≥ "
                  f"{b['goal_min_edge']:g}); the map written is flip-free but less balanced — raise "
                  "balanced.max_sweeps or lower balanced.alpha", file=sys.stderr)
    print(f"wrote {out / 'sphere.npz'} and {out / 'quality.json'}")
    return out


@hydra.main(config_path="../conf", config_name="parameterize", version_base=None)
def main(cfg) -> None:
    """Hydra entry point: a thin wrapper around ``run``."""
    report_user_errors(run)(cfg)


if __name__ == "__main__":
    check_overrides("parameterize")
    main()
