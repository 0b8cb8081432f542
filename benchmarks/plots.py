"""Figures for results/plots/: matplotlib (Agg), each saved as PNG and PDF, atomically.

Meshes are drawn by a small orthographic renderer (painter's algorithm over a PolyCollection,
Lambert-style shading from the face normal), which is fast and needs no OpenGL. Convention: the
meshes are y-up and face +z (COMA/DFAUST convention); ``view`` = (elevation, azimuth) in degrees.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from benchmarks.paper import METHOD_LABELS  # noqa: E402
from data_pipelines.mesh_io import atomic_path  # noqa: E402

DPI = 150
METHOD_STYLE = {
    "sis_local": dict(color="tab:blue", marker="o"),
    "sis_wo_fusion": dict(color="tab:orange", marker="s", linestyle="--"),
    "bci": dict(color="tab:gray", marker="^", linestyle=":"),
    "sis_wo_fusion_matched": dict(color="tab:red", marker="D", linestyle="-."),
}


def save_figure(fig, stem: Path) -> list[Path]:
    """Write ``stem``.png and ``stem``.pdf atomically; close the figure."""
    stem = Path(stem)
    out = []
    for fmt in ("png", "pdf"):
        path = stem.with_name(f"{stem.name}.{fmt}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=DPI, bbox_inches="tight",
                        metadata={"CreationDate": None} if fmt == "pdf" else {"Software": None})
        out.append(path)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------------
# line plots
# --------------------------------------------------------------------------------------------
def plot_points_curves(df: pd.DataFrame, methods: Sequence[str], stem: Path, title: str) -> list[Path]:
    """L2 (mm) vs nominal input points, one panel per dataset, one line per method (± 95 % CI)."""
    datasets = list(dict.fromkeys(df["dataset"]))
    fig, axes = plt.subplots(1, max(len(datasets), 1), figsize=(4.6 * max(len(datasets), 1), 3.8), squeeze=False)
    for ax, ds in zip(axes[0], datasets):
        for method in methods:
            g = df[(df["dataset"] == ds) & (df["method"] == method)].sort_values("points")
            g = g[np.isfinite(g["l2_mm"].astype(float))]
            if g.empty:
                continue
            ci = g["l2_mm_ci95"].astype(float).to_numpy()
            ax.errorbar(g["points"], g["l2_mm"].astype(float), yerr=np.where(np.isfinite(ci), ci, 0.0),
                        capsize=3, label=METHOD_LABELS.get(method, method), **METHOD_STYLE.get(method, {}))
        ax.set_title(ds)
        ax.set_xlabel("input points (nominal, full-size template)")
        ax.set_ylabel("L2 error (mm)")
        ax.set_xticks(sorted(df["points"].unique()))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
        else:
            ax.text(0.5, 0.5, "missing runs", transform=ax.transAxes, ha="center", va="center", color="red")
            pts = sorted(df["points"].unique())
            ax.set_xlim(pts[0] - 100, pts[-1] + 100)
    profiles = sorted({p for p in df.get("profile", []) if isinstance(p, str) and p})
    fig.suptitle(f"{title} ({', '.join(profiles) or 'unknown'} profile; error bars: 95 % CI over test meshes)",
                 fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def _status_counts(df: pd.DataFrame) -> str:
    """``1 failed, 2 missing``: the jobs that are not ok, by status."""
    counts = df.loc[df["status"] != "ok", "status"].astype(str).value_counts()
    return ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))


def plot_sweep(df: pd.DataFrame, swept: Sequence[str], stem: Path, name: str,
               metric: str = "l2_mm_mean") -> list[Path]:
    """Sweep overview: ``metric`` vs the first swept key, one line per combination of the others;
    error bars: the 95 % CI over test meshes (``l2_mm_ci95``) where the metric is ``l2_mm_mean``."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ok = df[df.get("status", "ok") == "ok"] if "status" in df else df
    ci_col = "l2_mm_ci95" if metric == "l2_mm_mean" and "l2_mm_ci95" in df else None

    def yerr(g):
        if ci_col is None:
            return None
        ci = g[ci_col].astype(float).to_numpy()
        return np.where(np.isfinite(ci), ci, 0.0)
    ylabel = {"l2_mm_mean": "L2 error (mm)", "test_set_inference_s": "test-set inference time (s)"}.get(metric, metric)
    if ok.empty or metric not in ok:
        ax.text(0.5, 0.5, "no finished jobs", ha="center", va="center", transform=ax.transAxes, color="red")
    elif not swept:
        ax.bar(ok["job"].astype(str), ok[metric].astype(float), yerr=yerr(ok), capsize=3)
        ax.set_xlabel("job")
    else:
        x, others = swept[0], list(swept[1:])
        numeric = pd.to_numeric(ok[x], errors="coerce").notna().all()
        groups = ok.groupby(others, dropna=False) if others else [((), ok)]
        cats = list(dict.fromkeys(ok[x].astype(str)))
        for key, g in groups:
            key = key if isinstance(key, tuple) else (key,)
            label = ", ".join(f"{k}={v}" for k, v in zip(others, key)) or metric
            if numeric:
                g = g.assign(_x=pd.to_numeric(g[x])).sort_values("_x")
                ax.errorbar(g["_x"], g[metric].astype(float), yerr=yerr(g), marker="o", capsize=3, label=label)
            else:
                ax.errorbar([cats.index(v) for v in g[x].astype(str)], g[metric].astype(float), yerr=yerr(g),
                            marker="o", capsize=3, linestyle="none", label=label)
        if not numeric:
            ax.set_xticks(range(len(cats)), cats, rotation=30, ha="right")
        else:
            xs = sorted(pd.to_numeric(ok[x]).unique())
            if xs[0] > 0 and xs[-1] / xs[0] >= 10:  # learning rates and the like: log axis
                ax.set_xscale("log")
            if len(xs) <= 10:
                ax.set_xticks(xs, [f"{v:g}" for v in xs])
                ax.minorticks_off()
        ax.set_xlabel(x)
        if others:
            ax.legend(fontsize=8)
    ax.set_ylabel(ylabel)
    n_missing = int((df["status"] != "ok").sum()) if "status" in df else 0
    profiles = sorted({str(p) for p in df.get("profile", []) if isinstance(p, str) and p})
    notes = [f"{', '.join(profiles)} profile" if profiles else "", "error bars: 95 % CI over test meshes" if ci_col else ""]
    ax.set_title(f"sweep {name}: {ylabel} per job" + (f" ({'; '.join(n for n in notes if n)})" if any(notes) else "")
                 + (f"\n({n_missing} of {len(df)} jobs without metrics: {_status_counts(df)})" if n_missing else ""),
                 fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, stem)


# --------------------------------------------------------------------------------------------
# mesh rendering
# --------------------------------------------------------------------------------------------
def view_rotation(elev: float, azim: float) -> np.ndarray:
    """World → camera rotation for a y-up world; the camera looks down −z_cam (from +z)."""
    a, e = math.radians(azim), math.radians(elev)
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    rx = np.array([[1, 0, 0], [0, math.cos(e), -math.sin(e)], [0, math.sin(e), math.cos(e)]])
    return rx @ ry


def render_mesh(ax, V: np.ndarray, F: np.ndarray, face_values: np.ndarray | None = None, *,
                cmap="viridis", norm: Normalize | None = None, view=(10.0, 0.0),
                base_color=(0.8, 0.8, 0.82)) -> None:
    """Draw a shaded triangle mesh into a 2-D axes (orthographic, painter's algorithm)."""
    P = np.asarray(V, dtype=np.float64) @ view_rotation(*view).T
    tri = P[np.asarray(F)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    shade = 0.35 + 0.65 * np.abs(n[:, 2]) / np.maximum(np.linalg.norm(n, axis=1), 1e-30)
    order = np.argsort(tri[:, :, 2].mean(axis=1))  # far (small z) first
    if face_values is None:
        rgb = np.tile(np.asarray(base_color, dtype=np.float64), (len(F), 1))
    else:
        cm = plt.get_cmap(cmap) if isinstance(cmap, str) else cmap
        rgb = cm((norm or Normalize())(np.asarray(face_values, dtype=np.float64)))[:, :3]
    rgb = np.clip(rgb * shade[:, None], 0, 1)[order]
    ax.add_collection(PolyCollection(tri[order][:, :, :2], facecolors=rgb, edgecolors=rgb, linewidths=0.15))
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    pad = 0.03 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()


def vertex_to_face(values: np.ndarray, F: np.ndarray) -> np.ndarray:
    return np.asarray(values)[np.asarray(F)].mean(axis=1)


def plot_qualitative(entries: Mapping[str, Mapping[str, Mapping[str, np.ndarray] | None]],
                     methods: Sequence[str], stem: Path, missing_note: Sequence[str] = ()) -> list[Path]:
    """Per-vertex error maps (mm) of one test mesh: per dataset a row [ground truth, method…].

    ``entries[dataset][method]`` = {"pred": (V,3) m, "target": (V,3) m, "faces": (F,3)} or None,
    optionally ``points`` (nominal input size), ``actual_points`` (the count used on this template:
    nominal × V / nominal_vertices, from the run's metrics.json) and ``profile`` (the title says it).
    Colour scale shared per row (0 … 99th percentile over the row's methods).
    """
    datasets = list(entries)
    ncol = 1 + len(methods)
    aspects = [float(np.clip(e[0] / max(e[1], 1e-12), 0.45, 2.0))
               for items in entries.values() for it in items.values() if it is not None
               for e in [np.ptp(np.asarray(it["target"]) @ view_rotation(10.0, 0.0).T, axis=0)]]
    aspect = max(aspects, default=1.0)
    panel_h = 3.2
    fig, axes = plt.subplots(len(datasets), ncol, figsize=(max(panel_h * aspect, 3.0) * ncol + 1.6, (panel_h + 0.6) * len(datasets)),
                             squeeze=False, layout="constrained")
    for row, ds in zip(axes, datasets):
        items = entries[ds]
        errs = {m: np.linalg.norm(it["pred"] - it["target"], axis=1) * 1000.0
                for m, it in items.items() if it is not None}
        vmax = float(np.percentile(np.concatenate(list(errs.values())), 99)) if errs else 1.0
        norm = Normalize(0.0, max(vmax, 1e-6))
        ref = next((it for it in items.values() if it is not None), None)
        if ref is not None:
            render_mesh(row[0], ref["target"], ref["faces"])
            row[0].set_title(f"{ds}\nground truth (test mesh {int(ref.get('index', 0))})", fontsize=9)
        else:
            row[0].set_axis_off()
        for ax, m in zip(row[1:], methods):
            it = items.get(m)
            if it is None:
                ax.set_axis_off()
                ax.text(0.5, 0.5, f"missing:\n{METHOD_LABELS.get(m, m)} qualitative.npz", ha="center",
                        va="center", color="red", transform=ax.transAxes, fontsize=9)
                continue
            render_mesh(ax, it["pred"], it["faces"], vertex_to_face(errs[m], it["faces"]), cmap="inferno", norm=norm)
            pts, actual = it.get("points"), it.get("actual_points")
            pts_txt = ""
            if actual is not None and int(actual) > 0:     # the count the model saw, with the nominal one
                pts_txt = f", {int(actual)} input points" + (f" ({int(pts)} nominal)" if pts is not None else "")
            elif pts is not None and int(pts) > 0:
                pts_txt = f", {int(pts)} input points (nominal)"
            ax.set_title(f"{METHOD_LABELS.get(m, m)}{pts_txt}\nmean error {errs[m].mean():.3f} mm", fontsize=9)
        sm = plt.cm.ScalarMappable(norm=norm, cmap="inferno")
        fig.colorbar(sm, ax=list(row), shrink=0.85, label="per-vertex L2 error (mm)\n(scale clipped at the 99th pct.)")
    title = "Qualitative super-resolution: per-vertex error on the predicted mesh"
    profiles = sorted({str(it["profile"]) for items in entries.values() for it in items.values()
                       if it is not None and it.get("profile")})
    if profiles:
        title += f" ({', '.join(profiles)} profile)"
    if missing_note:
        title += "\n(missing: " + ", ".join(missing_note) + ")"
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, stem)


def spherical_coords(sphere: np.ndarray) -> np.ndarray:
    """Paper Eq. 2: θ̂ = atan2(√(x²+y²), z)/π, φ̂ = atan2(y, x)/(2π) + 0.5 (each in [0, 1])."""
    x, y, z = np.asarray(sphere, dtype=np.float64).T
    return np.stack([np.arctan2(np.hypot(x, y), z) / np.pi, np.arctan2(y, x) / (2 * np.pi) + 0.5], axis=1)


def plot_spherical(items: Sequence[Mapping], stem: Path) -> list[Path]:
    """A part coloured by θ̂ and φ̂ on the mesh and on its sphere, one row per item.

    ``items``: dicts with ``dataset``, ``part_name``, ``V`` (n,3 part vertices, metres),
    ``F`` (m,3 local faces), ``sphere`` (n,3 unit vectors). Face colours come from the
    coordinates of each face's normalised sphere centroid (no smearing across the φ̂ seam).
    """
    fig, axes = plt.subplots(len(items), 4, figsize=(14.0, 3.4 * len(items) + 1.0), squeeze=False,
                             layout="constrained")
    norm = Normalize(0.0, 1.0)
    for row, it in zip(axes, items):
        S, F = np.asarray(it["sphere"]), np.asarray(it["F"])
        c = S[F].mean(axis=1)
        tp = spherical_coords(c / np.linalg.norm(c, axis=1, keepdims=True))
        panels = [(it["V"], tp[:, 0], "viridis", "θ̂ on the mesh"),
                  (S, tp[:, 0], "viridis", "θ̂ on the sphere"),
                  (it["V"], tp[:, 1], "twilight", "φ̂ on the mesh"),
                  (S, tp[:, 1], "twilight", "φ̂ on the sphere")]
        for k, (ax, (V, val, cmap, name)) in enumerate(zip(row, panels)):
            view = (10.0, 0.0) if k in (0, 2) else (25.0, 35.0)
            render_mesh(ax, V, F, val, cmap=cmap, norm=norm, view=view)
            ax.set_title(f"{it['dataset']} / {it['part_name']}: {name}", fontsize=9)
    for cmap, axs, label in (("viridis", axes[:, 0:2], "θ̂ = polar angle / π   (0 = north pole, +z of the sphere)"),
                             ("twilight", axes[:, 2:4], "φ̂ = azimuth / 2π + 0.5   (cyclic: 0 ≡ 1)")):
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axs.ravel().tolist(), location="bottom",
                     shrink=0.8, aspect=40, label=label)
    fig.suptitle("Spherical coordinates (paper Eq. 2) of a part, on the part and on its conformal sphere\n"
                 "(gaps on the sphere = the part's open boundaries, filled only to compute the map)", fontsize=11)
    return save_figure(fig, stem)
