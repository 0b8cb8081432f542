"""Preview pictures of the procedural datasets (template coloured by part + a few frames).

``python -m data_pipelines.synthetic.preview [--size small] [--seed 0] [--out results/plots]`` writes
``dataset_synth_face.png`` and ``dataset_synth_body.png``: flat-shaded (Lambert) matplotlib
renderings, equal aspect, y up. Outputs are written atomically.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from data_pipelines.errors import report_user_errors
from data_pipelines.mesh_io import atomic_path

PART_COLOURS = np.array([
    [0.85, 0.68, 0.58], [0.35, 0.55, 0.85], [0.90, 0.45, 0.35], [0.45, 0.75, 0.45], [0.80, 0.70, 0.30],
    [0.65, 0.45, 0.80], [0.30, 0.75, 0.75], [0.90, 0.55, 0.75], [0.55, 0.55, 0.55], [0.75, 0.85, 0.35],
])
SKIN = np.array([0.80, 0.74, 0.68])


def _to_plot(V):
    """Data frame (x right/left, y up, z forward) → matplotlib frame (X, Y=-z, Z=y)."""
    return np.stack([V[:, 0], -V[:, 2], V[:, 1]], axis=1)


def draw_mesh(ax, V, F, colours, view=(8.0, -90.0), light=(0.35, 0.45, 0.85)):
    """Draw a triangle mesh with per-face colours and Lambert shading (light in data frame)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    P = _to_plot(np.asarray(V, dtype=np.float64))
    tri = P[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    lvec = _to_plot(np.asarray(light, dtype=np.float64)[None])[0]
    lvec /= np.linalg.norm(lvec)
    # view direction (towards the camera) in plot coordinates
    elev, azim = np.radians(view[0]), np.radians(view[1])
    cam = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    facing = n @ cam
    lam = np.abs(n @ lvec)  # two-sided lighting (open surfaces show their inside)
    shade = 0.25 + 0.75 * lam
    # Orthographic view; back faces (seen through the mouth / neck openings) are drawn first in a
    # dark tone, front faces over them: avoids the painter's-order artefacts of large triangles.
    ax.computed_zorder = False
    keep = facing > 0
    back = np.full((int((~keep).sum()), 3), 0.18)
    ax.add_collection3d(Poly3DCollection(tri[~keep], facecolors=back, edgecolors=back, linewidths=0.15))
    rgb = np.clip(colours * shade[:, None], 0, 1)[keep]
    ax.add_collection3d(Poly3DCollection(tri[keep], facecolors=rgb, edgecolors=rgb, linewidths=0.15))
    lo, hi = P.min(0), P.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 * 1.02
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1), zoom=1.45)
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_proj_type("ortho")
    ax.set_axis_off()


def _part_colours(ds):
    """Per-face colour by part: label of the face's vertices (all equal) or component."""
    if ds.labels is not None:
        lab = ds.labels[ds.F]
        same = (lab[:, 0] == lab[:, 1]) & (lab[:, 1] == lab[:, 2])
        col = PART_COLOURS[lab[:, 0] % len(PART_COLOURS)].copy()
        col[~same] = 0.15  # faces across a cut belong to no part
        return col
    comp = ds.model.face_comp
    return PART_COLOURS[comp % len(PART_COLOURS)]


def render_dataset(ds, path, frame_picks, view, title_extra=""):
    """Template (by part) + the given frames, one panel each, written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 1 + len(frame_picks)
    fig = plt.figure(figsize=(3.0 * n, 3.9), dpi=120)
    size = ds.params["size"]
    fig.suptitle(f"{ds.name} ({size}, seed {ds.params['seed']}): template {len(ds.template_V)} vertices, "
                 f"{len(ds.F)} faces, {len(ds)} meshes in {len(ds.sequence_names)} sequences{title_extra}", fontsize=10)
    ax = fig.add_subplot(1, n, 1, projection="3d")
    draw_mesh(ax, ds.template_V, ds.F, _part_colours(ds), view=view)
    names = ds.part_names
    half = (len(names) + 1) // 2
    ax.set_title("template by part: " + ", ".join(names[:half]) + ",\n" + ", ".join(names[half:])
                 + ("" if ds.labels is None else " (black: faces across cuts)"), fontsize=7)
    colours = np.repeat(SKIN[None], len(ds.F), axis=0)
    if ds.labels is None:
        colours[ds.model.face_comp > 0] = [0.95, 0.95, 0.97]
    X = ds.frames([i for i, _ in frame_picks])
    for k, (i, label) in enumerate(frame_picks):
        ax = fig.add_subplot(1, n, k + 2, projection="3d")
        draw_mesh(ax, X[k], ds.F, colours, view=view)
        ax.set_title(f"frame {i}: {label}", fontsize=7)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.88, wspace=0.0)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
        tmp.chmod(0o644)  # mkstemp creates 0600
    plt.close(fig)
    return path


def _peak_frame(ds, seq):
    """Frame id of the middle (peak intensity) of sequence ``seq``."""
    ids = np.flatnonzero(ds.frame_sequence == seq)
    return int(ids[len(ids) // 2])


def preview_face(size="small", seed=0, out="results/plots"):
    from data_pipelines.synthetic import generate

    ds = generate("synth_face", size, seed)
    names = ds.sequence_names
    wanted = ["id00/mouth_open", "id01/high_smile", "id02/eyebrow", "id00/mouth_side"]
    picks = [(_peak_frame(ds, names.index(w)), w) for w in wanted if w in names]
    return render_dataset(ds, Path(out) / "dataset_synth_face.png", picks, view=(10.0, -62.0))


def preview_body(size="small", seed=0, out="results/plots"):
    from data_pipelines.synthetic import generate

    ds = generate("synth_body", size, seed)
    names = ds.sequence_names
    picks = []
    for w in ["subject00/jumping_jacks", "subject01/knee_bends", "subject02/punching", "subject00/running_on_spot"]:
        if w in names:
            seq = names.index(w)
            ids = np.flatnonzero(ds.frame_sequence == seq)
            picks.append((int(ids[int(len(ids) * 0.4)]), w))
    return render_dataset(ds, Path(out) / "dataset_synth_body.png", picks, view=(8.0, -58.0),
                          title_extra=f", {len(ds.part_names)} parts")


@report_user_errors
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="small", choices=["tiny", "small", "full"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/plots")
    ap.add_argument("--only", choices=["face", "body"], default=None)
    a = ap.parse_args(argv)
    if a.only in (None, "face"):
        print(preview_face(a.size, a.seed, a.out))
    if a.only in (None, "body"):
        print(preview_body(a.size, a.seed, a.out))


if __name__ == "__main__":
    main()
