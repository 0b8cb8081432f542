"""Export a decoded high-resolution mesh of a test mesh (issue 12, arbitrary-resolution decoding).

    python -m benchmarks.export_mesh RUN_DIR --level 3 --out face_l3.ply [--mesh 0] [--split test]
                                     [--chunk auto] [--memory-gib 2]

``RUN_DIR`` is a finished run folder of a continuous method (``sis``, ``sis_local``,
``sis_wo_fusion``, ``tdeform``; its ``.hydra/overrides.yaml`` rebuilds the config, its checkpoint —
``eval.checkpoint``, default best — gives the weights). The template is midpoint-subdivided
``--level`` times (every face into 4 per level: ~4^level × the template's faces); every point of the
subdivided template is decoded (``methods.decode.decode_chunked``, peak memory bounded by
``--memory-gib``), de-normalised to metres and written with the subdivided faces as a binary
``.ply`` (atomically). Super-resolution methods encode the mesh's sampled input points
(``task.points``, seeded as evaluation) and decode the dense points located in their hulls.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from data_pipelines.errors import UserError, report_user_errors

MAX_LEVEL = 6       # 4^6 = 4096 faces per template face: ~41M faces on a 10k-face template


def midpoint_subdivision(F: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``levels`` rounds of midpoint (1-to-4) subdivision of the triangles ``F`` (#F×3).

    Returns ``face_ids`` (#P,) and ``bary`` (#P×3) — each point of the subdivided mesh as a point of
    an original face (barycentric weights of that face's corners; the template's own vertices first,
    in id order) — and the subdivided faces ``F_sub`` (#F·4^levels × 3, indices into the points,
    orientation kept). Points on an edge shared by two faces appear once."""
    F = np.asarray(F, dtype=np.int64)
    nV = int(F.max()) + 1 if len(F) else 0
    verts, first = np.unique(F.ravel(), return_index=True)
    if len(verts) != nV:
        raise UserError(f"subdivision: vertices {sorted(set(range(nV)) - set(verts.tolist()))[:5]} belong to no face")
    face_ids = [first // 3]
    bary = [np.eye(3)[first % 3]]
    sf = F.copy()                                   # sub-faces: point ids
    sf_orig = np.arange(len(F))                     # … their original face
    sf_bary = np.tile(np.eye(3), (len(F), 1, 1))    # … their corners' weights in that face (Fs, 3 corners, 3)
    n_pts = nV
    for _ in range(int(levels)):
        e = np.stack([sf[:, [0, 1]], sf[:, [1, 2]], sf[:, [2, 0]]], 1)          # (Fs, 3, 2): ab, bc, ca
        key = np.sort(e.reshape(-1, 2), axis=1)
        uniq, idx, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        mid = n_pts + inv.reshape(-1, 3)                                        # (Fs, 3) point ids of ab, bc, ca
        mb = 0.5 * (sf_bary + sf_bary[:, [1, 2, 0]])                            # (Fs, 3, 3) weights of ab, bc, ca
        face_ids.append(np.repeat(sf_orig, 3)[idx])
        bary.append(mb.reshape(-1, 3)[idx])
        n_pts += len(uniq)
        a, b, c = sf[:, 0], sf[:, 1], sf[:, 2]
        ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
        wa, wb, wc = sf_bary[:, 0], sf_bary[:, 1], sf_bary[:, 2]
        wab, wbc, wca = mb[:, 0], mb[:, 1], mb[:, 2]
        sf = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
        sf_bary = np.concatenate([np.stack(t, 1) for t in ((wa, wab, wca), (wab, wb, wbc), (wca, wbc, wc), (wab, wbc, wca))])
        sf_orig = np.tile(sf_orig, 4)
    return np.concatenate(face_ids).astype(np.int64), np.concatenate(bary), sf


def export_dense_mesh(cfg, level: int, out: str | Path, mesh: int = 0, split: str = "test", chunk: Any = "auto",
                      memory_gib: float = 2.0, data=None) -> dict[str, Any]:
    """Decode mesh ``mesh`` of ``split`` on the ``level``-times subdivided template and write ``out``
    (.ply, metres). Returns a summary (points, faces, seconds)."""
    from benchmarks.batches import BatchMaker, actual_points
    from benchmarks.evaluate import is_trainable, load_run_weights, out_dir, setup_run
    from data_pipelines.mesh_io import write_ply
    from methods.decode import check_decodable, decode_chunked

    out = Path(out)
    if out.suffix.lower() != ".ply":
        raise UserError(f"{out}: --out must be a .ply file")
    if not 0 <= int(level) <= MAX_LEVEL:
        raise UserError(f"--level {level}: use a subdivision level in 0..{MAX_LEVEL}")
    run = out_dir(cfg)
    device, data, model, ctx = setup_run(cfg, run, data)
    check_decodable(model)
    if split not in data.splits:
        raise UserError(f"--split {split}: the run's data has splits {', '.join(sorted(data.splits))}")
    X = data.splits[split]
    if not 0 <= int(mesh) < len(X):
        raise UserError(f"--mesh {mesh}: the {split} split has meshes 0..{len(X) - 1}")
    if is_trainable(model):
        load_run_weights(model, run, cfg, device, "decode")
    model.eval()
    t0 = time.perf_counter()
    face_ids, bary, F_sub = midpoint_subdivision(data.F, int(level))
    query = {k: v.to(device) for k, v in ctx.query_from_faces(face_ids, bary).items()}
    bm = BatchMaker(data, cfg, device)
    rng = np.random.default_rng([int(cfg.seed), 7, 0]) if bm.sr else None
    n_pts = actual_points(int(cfg.task.points), data) if bm.sr else None
    batch = bm.make(np.asarray(X[[int(mesh)]]), rng, n_pts)
    if bm.sr:
        s = batch["sr"]
        np_s = type(s)(*(np.asarray(getattr(s, f).cpu()) for f in ("sample_ids", "part_offsets", "tri", "bary", "query_ids")))
        query["sr"] = bm.sampler.locate_queries(np_s, query["part"].cpu().numpy(), query["sphere"].cpu().numpy()).to_torch(device)
    with torch.no_grad():
        y = decode_chunked(model, model.encode(batch), query, chunk, memory_gib)[0].double()
    if bm.normalize:
        corners = torch.as_tensor(np.asarray(data.F)[face_ids], device=device)
        b = torch.as_tensor(bary, device=device)
        mean = sum(bm.mean[corners[:, k]].double() * b[:, k, None] for k in range(3))
        std = sum(bm.std[corners[:, k]].double() * b[:, k, None] for k in range(3))
        y = y * std + mean
    V = y.cpu().numpy()
    if not np.isfinite(V).all():
        raise UserError(f"{run}: the decoded mesh has non-finite vertices (diverged checkpoint?); nothing written")
    write_ply(out, V, F_sub)
    return {"points": int(len(V)), "faces": int(len(F_sub)), "level": int(level), "mesh": int(mesh), "split": split,
            "seconds": time.perf_counter() - t0, "out": str(out)}


def run_config(run_dir: Path):
    """The config of the run in ``run_dir``: its saved Hydra overrides (and ``hydra.searchpath``, where
    the run was given one), ``out_dir`` = the folder."""
    from omegaconf import OmegaConf

    from benchmarks.perf import compose

    ov_path = run_dir / ".hydra" / "overrides.yaml"
    if not ov_path.is_file():
        raise UserError(f"{run_dir}: not a run folder (no .hydra/overrides.yaml); pass the hydra.run.dir of a "
                        "finished `python -m benchmarks.train` run")
    overrides = [str(o) for o in OmegaConf.load(ov_path) if not str(o).lstrip("+~").startswith(("hydra.", "out_dir"))]
    # a method config found through hydra.searchpath (a user's own method) needs that search path again
    hydra_yaml = run_dir / ".hydra" / "hydra.yaml"
    if hydra_yaml.is_file():
        given = OmegaConf.select(OmegaConf.load(hydra_yaml), "hydra.overrides.hydra", default=None) or []
        overrides += [str(o) for o in given if str(o).lstrip("+").startswith("hydra.searchpath")]
    return compose(overrides + [f"out_dir={run_dir}"])


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.export_mesh", description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="a finished run folder of a continuous method")
    ap.add_argument("--level", type=int, required=True, help=f"midpoint subdivision level of the template (0..{MAX_LEVEL})")
    ap.add_argument("--out", required=True, help="output .ply (metres)")
    ap.add_argument("--mesh", type=int, default=0, help="index of the mesh in --split (default 0)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--chunk", default="auto", help="query points per decode call: auto (from --memory-gib), N, or 0 (one call)")
    ap.add_argument("--memory-gib", type=float, default=2.0, help="memory limit of the decoding (default 2)")
    return ap.parse_args(argv)


@report_user_errors
def main(argv=None) -> None:
    a = parse_args(argv)
    run = Path(a.run_dir)
    chunk = a.chunk if a.chunk == "auto" else _int(a.chunk, "--chunk")
    res = export_dense_mesh(run_config(run), a.level, a.out, a.mesh, a.split, chunk, a.memory_gib)
    print(f"wrote {res['out']}: {res['points']:,} vertices, {res['faces']:,} faces (level {res['level']}, "
          f"{res['split']} mesh {res['mesh']}) in {res['seconds']:.1f} s", file=sys.stderr)
    print(res["out"])


def _int(s: str, what: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise UserError(f"{what} {s!r}: use auto or a number of query points") from None


if __name__ == "__main__":
    main()
