"""Neural3DMM layout: ``<root>/train.npy``, ``<root>/test.npy`` (N, V, 3) + ``<root>/template.obj``.

This is what the reference code consumes. Global order = train.npy rows, then test.npy rows;
the given assignment is used by ``dataset.split=given``. Each file is one "sequence" (the format
has no sequence information), so the runs split draws runs of consecutive rows.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, existing_dir, load_labels, rel_path, require, has

FILES = ("train.npy", "test.npy")


class NpySource(MeshSource):
    arrays: list[np.ndarray]
    paths: list[Path]
    offsets: np.ndarray

    @classmethod
    def from_config(cls, ds) -> "NpySource":
        root = existing_dir(ds, "root")
        tname = require(ds, "template") if has(ds, "template") else None
        tpath = Path(str(tname)).expanduser() if tname else root / "template.obj"
        if not tpath.is_file():
            raise UserError(f"{tpath}: template mesh not found (dataset.template, or template.obj in dataset.root={root})"
                            if not tname else f"{tpath}: template mesh not found (dataset.template)")
        template_V, F = mesh_io.read_mesh(tpath)
        arrays, paths, given, ids, seq = [], [], [], [], []
        for si, name in enumerate(FILES):
            p = root / name
            if not p.is_file():
                raise UserError(f"{p}: file not found (dataset.root={root} must hold train.npy, test.npy, template.obj)")
            try:
                a = np.load(p, mmap_mode="r", allow_pickle=False)
            except Exception as exc:
                raise UserError(f"{p}: not a readable .npy array ({type(exc).__name__}: {exc})") from None
            if a.ndim != 3 or a.shape[2] != 3:
                raise UserError(f"{p}: shape {a.shape}, expected (N, V, 3)")
            if a.shape[1] != len(template_V):
                raise UserError(f"{p}: meshes have {a.shape[1]} vertices, the template {tpath} has {len(template_V)}")
            if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
                raise UserError(f"{p}: dtype {a.dtype} is not numeric")
            arrays.append(a)
            paths.append(p)
            stem = name.split(".")[0]
            given += [stem] * a.shape[0]
            ids += [f"{stem}/{i:06d}" for i in range(a.shape[0])]
            seq.append(np.full(a.shape[0], si, dtype=np.int64))
        sequence = np.concatenate(seq)
        frame = np.concatenate([np.arange(a.shape[0], dtype=np.int64) for a in arrays])
        labels, names = load_labels(ds, len(template_V))
        src = cls(
            name=str(ds.name), kind=str(ds.kind), template_V=template_V, F=F, ids=ids,
            sequence=sequence, frame=frame, sequence_names=[f.split(".")[0] for f in FILES],
            labels=labels, part_names=names, groups=None, given=np.array(given, dtype=object),
            template_note=f"template {rel_path(tpath)}",
        )
        src.arrays, src.paths = arrays, paths + [tpath]
        src.offsets = np.concatenate([[0], np.cumsum([a.shape[0] for a in arrays])]).astype(np.int64)
        return src

    def describe(self, index: int) -> str:
        s = int(self.sequence[index])
        return f"{self.paths[s]}: row {int(self.frame[index])}"

    def _read(self, indices: np.ndarray) -> np.ndarray:
        out = np.empty((len(indices), self.n_vertices, 3), dtype=np.float32)
        for s, a in enumerate(self.arrays):
            m = self.sequence[indices] == s
            if m.any():
                rows = self.frame[indices[m]]
                out[m] = np.asarray(a[rows], dtype=np.float32)
        return out

    def provenance(self) -> dict:
        return {
            "format": "neural3dmm-npy",
            "template": self.template_note,
            "inputs_sha256": {rel_path(p): mesh_io.sha256_file(p) for p in self.paths},
        }
