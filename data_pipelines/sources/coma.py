"""COMA registered meshes: ``<root>/<subject>/<expression>/<expression>.<6-digit frame>.ply``.

Paths are globbed as ``*/*/*.ply`` and **sorted** (the peers use filesystem order, which is not
portable). Sequence = ``<subject>/<expression>``; group (for the extrapolation split) = expression.
Meshes are read with a small PLY vertex reader (binary or ASCII; falls back to trimesh for
unusual layouts); each file is hashed while it is read.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, existing_dir, frames_within_sequences, load_labels, rel_path, require, has

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def ply_vertices(data: bytes, where: str) -> tuple[np.ndarray, int] | None:
    """Parse the vertex block of a PLY (binary or ASCII) held in ``data`` → (V float64 (n,3), n).

    Returns ``None`` when the layout is not handled here (vertex element not first, list
    properties on vertices): the caller then falls back to trimesh. Raises ``UserError`` on a
    malformed or truncated file.
    """
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise UserError(f"{where}: not a PLY file (missing 'ply' magic or 'end_header')")
    nl = data.find(b"\n", end)
    if nl < 0:
        raise UserError(f"{where}: truncated PLY header")
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = nl + 1
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str | None]]]] = []
    for line in header[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] == "element" and len(parts) == 3:
            try:
                elements.append((parts[1], int(parts[2]), []))
            except ValueError:
                raise UserError(f"{where}: bad PLY element line {line!r}") from None
        elif parts[0] == "property" and elements:
            if parts[1] == "list":
                elements[-1][2].append((parts[-1], None))
            elif len(parts) == 3 and parts[1] in _PLY_TYPES:
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
            else:
                return None
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        return None
    if not elements or elements[0][0] != "vertex":
        return None
    _, n, props = elements[0]
    if any(t is None for _, t in props):
        return None
    names = [p for p, _ in props]
    if not all(c in names for c in "xyz"):
        raise UserError(f"{where}: PLY vertex element lacks x/y/z properties")
    if fmt == "ascii":
        lines = data[body:].split(b"\n", n)[:n]
        try:
            table = np.array(b" ".join(lines).split(), dtype=np.float64).reshape(n, len(props))
        except ValueError:
            raise UserError(f"{where}: truncated or malformed ASCII PLY vertex block") from None
        return np.ascontiguousarray(table[:, [names.index(c) for c in "xyz"]]), n
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(p, order + t) for p, t in props])
    need = body + n * dtype.itemsize
    if len(data) < need:
        raise UserError(f"{where}: truncated PLY file ({len(data)} bytes, vertex block needs {need})")
    rec = np.frombuffer(data, dtype=dtype, count=n, offset=body)
    V = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    return V, n


class ComaSource(MeshSource):
    root: Path
    paths: list[Path]
    hashes: dict[str, str]

    @classmethod
    def from_config(cls, ds) -> "ComaSource":
        root = existing_dir(ds, "root")
        rel = sorted(p.relative_to(root).as_posix() for p in root.glob("*/*/*.ply") if p.is_file())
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
        parsed = ply_vertices(data, str(path))
        if parsed is None:
            V, _ = mesh_io.read_mesh(path)
        else:
            V, _ = parsed
        if len(V) != self.n_vertices:
            raise UserError(f"{path}: field 'vertex' has {len(V)} vertices, the template has {self.n_vertices} ({self.template_note})")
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
