"""COMA registered meshes: ``<root>/<subject>/<expression>/<expression>.<6-digit frame>.ply``.

Paths are globbed as ``*/*/*.ply`` and **sorted** (the peers use filesystem order, which is not
portable) by subject, expression, file stem and frame number: COMA's zero-padded names sort the same
as plain strings, and a tree renamed without the padding (``bareteeth.12.ply``) keeps its frames in
time order, which the ``runs`` split and ``val=last`` rely on. A file whose name has no frame number
is refused by name. Sequence = ``<subject>/<expression>``; group (for the extrapolation split) = expression.
Meshes are read with ``mesh_io.parse_ply`` (binary or ASCII; falls back to trimesh for unusual
layouts); every frame's triangles are checked against the template's (a file cut short in its face
block or of another topology is refused), and each file is hashed while it is read. Hidden files
(``._*`` written by macOS) are skipped.
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, existing_dir, frames_within_sequences, load_labels, rel_path, require, has

_FRAME = re.compile(r"^(?P<stem>.+)\.(?P<frame>\d+)\.ply$")


def _frame_key(root: Path, rel: str) -> tuple:
    """Sort key of ``<subject>/<expression>/<stem>.<frame>.ply``: the frame compared as a number."""
    subject, expression, name = rel.split("/")
    m = _FRAME.match(name)
    if m is None:
        raise UserError(f"{root / rel}: file name is not <expression>.<frame number>.ply (COMA's layout, e.g. "
                        f"{expression}.000001.ply): its frame order is unknown")
    return subject, expression, m["stem"], int(m["frame"]), rel


class ComaSource(MeshSource):
    root: Path
    paths: list[Path]
    hashes: dict[str, str]

    @classmethod
    def from_config(cls, ds) -> "ComaSource":
        root = existing_dir(ds, "root")
        # hidden entries (macOS ``._*`` resource forks, ``.git``) are skipped, as the peers' glob.glob does
        found = (p.relative_to(root).as_posix() for p in root.glob("*/*/*.ply") if p.is_file())
        rel = sorted((r for r in found if not any(part.startswith(".") for part in r.split("/"))),
                     key=lambda r: _frame_key(root, r))
        if not rel:
            raise UserError(f"dataset.root={root}: no meshes found (expected <subject>/<expression>/<expression>.<frame>.ply)")
        template = require(ds, "template") if has(ds, "template") else None
        if template:
            tpath = Path(str(template)).expanduser()
            template_V, F = mesh_io.read_mesh(tpath)
            note = f"dataset.template {rel_path(tpath)}"
        else:
            template_V, F = mesh_io.read_mesh(root / rel[0])
            note = f"first mesh {rel[0]}"
        seq_keys = [r.rsplit("/", 1)[0] for r in rel]
        seq_names = sorted(set(seq_keys))
        seq_index = {s: i for i, s in enumerate(seq_names)}
        sequence = np.array([seq_index[s] for s in seq_keys], dtype=np.int64)
        groups = np.array([r.split("/")[1] for r in rel], dtype=object)
        labels, names = load_labels(ds, len(template_V))
        src = cls(
            name=str(ds.name), kind=str(ds.kind), template_V=template_V, F=F, ids=rel,
            sequence=sequence, frame=frames_within_sequences(sequence), sequence_names=seq_names,
            labels=labels, part_names=names, groups=groups, template_note=note,
        )
        src.root = root
        src.paths = [root / r for r in rel]
        src.hashes = {}
        return src

    def describe(self, index: int) -> str:
        return str(self.paths[index])

    def _read_one(self, i: int) -> np.ndarray:
        path = self.paths[i]
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise UserError(f"{path}: cannot read mesh ({exc.strerror or exc})") from None
        self.hashes[self.ids[i]] = hashlib.sha256(data).hexdigest()
        parsed = mesh_io.parse_ply(data, str(path))
        V, F = mesh_io.read_mesh(path) if parsed is None else parsed
        if len(V) != self.n_vertices:
            raise UserError(f"{path}: field 'vertex' has {len(V)} vertices, the template has {self.n_vertices} "
                            f"({self.template_note}); every mesh must have the template's topology (if the "
                            "template is the odd one, name a good one with dataset.template)")
        if F is not None and not mesh_io.same_faces(F, self.F):
            raise UserError(f"{path}: field 'face' holds other triangles than the template's ({len(F)} faces, "
                            f"the template {len(self.F)}: {self.template_note}); every mesh must have the template's "
                            "topology (if the template is the odd one, name a good one with dataset.template)")
        if not np.isfinite(V).all():
            raise UserError(f"{path}: field 'vertex' has non-finite (NaN/Inf) coordinates")
        return V

    def _read(self, indices: np.ndarray) -> np.ndarray:
        out = np.empty((len(indices), self.n_vertices, 3), dtype=np.float32)
        for k, i in enumerate(indices.tolist()):
            out[k] = self._read_one(i)
        return out

    def provenance(self) -> dict:
        missing = [i for i in self.ids if i not in self.hashes]
        for i in missing:  # every mesh is normally read once by prepare; hash the rest
            self.hashes[i] = mesh_io.sha256_file(self.root / i)
        return {
            "format": "coma-ply-tree",
            "root": rel_path(self.root),
            "template": self.template_note,
            "inputs_sha256": {i: self.hashes[i] for i in self.ids},
        }
