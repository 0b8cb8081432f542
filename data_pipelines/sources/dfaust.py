"""DFAUST registrations: ``registrations_f.hdf5`` / ``registrations_m.hdf5``.

Each file holds one dataset per ``<subject>_<sequence>`` stored (V, 3, T) and a shared ``faces``
dataset (F, 3), 0-based. Meshes are ordered by file (as listed in ``dataset.files``), then by sorted
key, then by frame (a file listed twice, or a key found in two files, is refused: its meshes would
land in both train and test); they are read sequence by sequence (hyperslabs of the frame axis),
never all at once. Sequence = the key; group (extrapolation) = the motion name without the subject prefix.
Part labels come from ``dataset.labels`` (a .npy of V ints).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, existing_dir, load_labels, rel_path, require, has

_KEY = re.compile(r"^(\d+)_(.+)$")


def _open(path: Path):
    import h5py

    try:
        return h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot open HDF5 file (truncated or corrupt?): {exc}") from None


class DfaustSource(MeshSource):
    files: list[Path]
    handles: dict
    seq_loc: list[tuple[int, str]]      # per sequence: (file index, key)
    seq_start: np.ndarray               # first global index of each sequence

    @classmethod
    def from_config(cls, ds) -> "DfaustSource":
        root = existing_dir(ds, "root")
        names = require(ds, "files")
        if not names:
            raise UserError("dataset.files: empty list (expected registrations_f.hdf5 and/or registrations_m.hdf5)")
        files = []
        for n in names:
            p = root / str(n)
            if not p.is_file():
                raise UserError(f"{p}: DFAUST file not found (dataset.root={root}, dataset.files)")
            files.append(p)
        seen: dict[Path, int] = {}
        for i, p in enumerate(files):   # the same file twice (also via a link or ../): its meshes in train and test
            j = seen.setdefault(p.resolve(), i)
            if j != i:
                same = f"{names[j]!r} and {names[i]!r}" if str(names[j]) != str(names[i]) else f"{names[i]!r} twice"
                raise UserError(f"dataset.files: {p} is listed more than once ({same}, items {j} and {i}); its meshes "
                                "would be counted twice and land in both train and test: list each file once")
        handles = {}
        key_file: dict[str, int] = {}   # key → the file it was first found in
        F = None
        seq_loc, seq_names, seq_len = [], [], []
        first_key = None
        try:
            for fi, p in enumerate(files):
                h = handles[fi] = _open(p)
                if "faces" not in h:
                    raise UserError(f"{p}: key 'faces' missing (not a DFAUST registrations file?)")
                try:
                    f = np.asarray(h["faces"][()])
                except Exception as exc:
                    raise UserError(f"{p}: key 'faces': cannot read ({type(exc).__name__}: {exc})") from None
                if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer) and not np.issubdtype(f.dtype, np.floating):
                    raise UserError(f"{p}: key 'faces' has shape {f.shape} dtype {f.dtype}, expected (F, 3) integers")
                f = f.astype(np.int64)
                keys = sorted(k for k in h.keys() if k != "faces")
                if not keys:
                    raise UserError(f"{p}: no '<subject>_<sequence>' datasets found")
                for k in keys:
                    if not _KEY.match(k):
                        raise UserError(f"{p}: unexpected key {k!r} (expected '<subject>_<sequence>' or 'faces')")
                    if key_file.setdefault(k, fi) != fi:
                        raise UserError(f"{p}: key {k!r} is also in {files[key_file[k]]} (dataset.files): one sequence "
                                        "in two files would be counted twice and land in both train and test; "
                                        "keep each <subject>_<sequence> in one file")
                    d = h[k]
                    shape = getattr(d, "shape", None)
                    if shape is None or len(shape) != 3 or shape[1] != 3:
                        raise UserError(f"{p}: key {k!r} has shape {shape}, expected (V, 3, T)")
                    if first_key is None:
                        first_key = (fi, k, shape[0])
                    seq_loc.append((fi, k))
                    seq_names.append(k)
                    seq_len.append(int(shape[2]))
                # this file's faces against its own vertices first, so a bad file is the one named
                nv = int(h[keys[0]].shape[0])
                if f.size and (f.min() < 0 or f.max() >= nv):
                    hint = " (1-based? DFAUST's are 0-based)" if f.min() == 1 and f.max() == nv else ""
                    bad = int(f.max()) if f.max() >= nv else int(f.min())
                    raise UserError(f"{p}: key 'faces' indexes vertex {bad} outside 0..{nv - 1}{hint}")
                if F is None:
                    F = f
                elif not np.array_equal(F, f):
                    raise UserError(f"{p}: key 'faces' differs from {files[0]}'s (the files must share one topology)")
            template = require(ds, "template") if has(ds, "template") else None
            if template:
                tpath = Path(str(template)).expanduser()
                template_V, tF = mesh_io.read_mesh(tpath)
                if len(template_V) != first_key[2]:
                    raise UserError(f"{tpath}: dataset.template has {len(template_V)} vertices, {files[first_key[0]]} key {first_key[1]!r} has {first_key[2]}")
                note = f"dataset.template {rel_path(tpath)} (faces from the HDF5 'faces' dataset)"
            else:
                fi, k, _ = first_key
                template_V = _read_frames(handles[fi], files[fi], k, 0, 1)[0].astype(np.float64)
                note = f"frame 0 of {files[fi].name}:{k}"
            mesh_io.check_mesh_arrays(template_V, F, note)
            labels, names_ = load_labels(ds, len(template_V))
        except BaseException:
            for h in handles.values():
                h.close()
            raise
        seq_len_a = np.asarray(seq_len, dtype=np.int64)
        sequence = np.repeat(np.arange(len(seq_len), dtype=np.int64), seq_len_a)
        frame = np.concatenate([np.arange(t, dtype=np.int64) for t in seq_len]) if seq_len else np.zeros(0, np.int64)
        ids = [f"{seq_names[s]}/{t:06d}" for s, t in zip(sequence.tolist(), frame.tolist())]
        groups = np.array([_KEY.match(seq_names[s]).group(2) for s in sequence.tolist()], dtype=object)
        src = cls(
            name=str(ds.name), kind=str(ds.kind), template_V=template_V, F=F, ids=ids,
            sequence=sequence, frame=frame, sequence_names=seq_names, labels=labels,
            part_names=names_, groups=groups, template_note=note,
        )
        src.files, src.handles, src.seq_loc = files, handles, seq_loc
        src.seq_start = np.concatenate([[0], np.cumsum(seq_len_a)]).astype(np.int64)
        return src

    def describe(self, index: int) -> str:
        fi, k = self.seq_loc[int(self.sequence[index])]
        return f"{self.files[fi]}: key {k!r} frame {int(self.frame[index])}"

    def _read(self, indices: np.ndarray) -> np.ndarray:
        out = np.empty((len(indices), self.n_vertices, 3), dtype=np.float32)
        seqs = self.sequence[indices]
        pos = 0
        # consecutive runs of the same sequence → one hyperslab read each
        breaks = np.flatnonzero(np.diff(seqs)) + 1
        for chunk in np.split(np.arange(len(indices)), breaks):
            if not len(chunk):
                continue
            s = int(seqs[chunk[0]])
            fi, k = self.seq_loc[s]
            frames = self.frame[indices[chunk]]
            lo, hi = int(frames.min()), int(frames.max()) + 1
            block = _read_frames(self.handles[fi], self.files[fi], k, lo, hi, self.n_vertices)
            out[pos:pos + len(chunk)] = block[frames - lo]
            pos += len(chunk)
        return out

    def provenance(self) -> dict:
        return {
            "format": "dfaust-hdf5",
            "template": self.template_note,
            "inputs_sha256": {rel_path(p): mesh_io.sha256_file(p) for p in self.files},
        }

    def close(self) -> None:
        for h in self.handles.values():
            try:
                h.close()
            except Exception:
                pass
        self.handles = {}


def _read_frames(h, path: Path, key: str, lo: int, hi: int, n_vertices: int | None = None) -> np.ndarray:
    """Frames ``lo:hi`` of dataset ``key`` → (hi-lo, V, 3) float32, with errors naming file and key."""
    d = h[key]
    if n_vertices is not None and d.shape[0] != n_vertices:
        raise UserError(f"{path}: key {key!r} has {d.shape[0]} vertices, the template has {n_vertices}")
    try:
        block = np.asarray(d[:, :, lo:hi], dtype=np.float32)
    except Exception as exc:
        raise UserError(f"{path}: key {key!r}: cannot read frames {lo}..{hi - 1} (truncated or corrupt file?): {type(exc).__name__}: {exc}") from None
    block = np.ascontiguousarray(block.transpose(2, 0, 1))
    bad = ~np.isfinite(block).all(axis=(1, 2))
    if bad.any():
        raise UserError(f"{path}: key {key!r} frame {lo + int(np.flatnonzero(bad)[0])}: non-finite (NaN/Inf) vertex coordinates")
    return block
