"""The prepared dataset: the one format every method reads (SPEC §2.3).

Folder ``data/prepared/<name>-<size>/``::

    train.npy  val.npy  test.npy   (N, V, 3) float32, metres, rows in source order
    template.ply                   template mesh (binary PLY; vertex order = the arrays' order)
    labels.npy                     (V,) int64 part labels (only for labelled datasets)
    stats.npz                      mean, std float32 (V, 3) over train (= train minus validation)
    manifest.json                  see ``prepare.build_manifest``

``load_prepared(root)`` checks the files and their shapes; ``split(name)`` is memory-mapped.
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError

FORMAT_VERSION = 1
SPLIT_NAMES = ("train", "val", "test")
MANIFEST = "manifest.json"


@dataclass
class PreparedDataset:
    root: Path
    manifest: dict
    template_V: np.ndarray          # (V,3) float64
    F: np.ndarray                   # (F,3) int64
    labels: np.ndarray | None       # (V,) int64
    mean: np.ndarray                # (V,3) float32
    std: np.ndarray                 # (V,3) float32
    _splits: dict = field(default_factory=dict, repr=False)
    _generator: object = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.manifest["name"]

    @property
    def kind(self) -> str:
        return self.manifest["kind"]

    @property
    def nominal_vertices(self) -> int:
        return int(self.manifest["nominal_vertices"])

    @property
    def part_names(self) -> list[str]:
        return list(self.manifest.get("part_names") or [])

    @property
    def is_synthetic(self) -> bool:
        return self.manifest.get("source") == "synthetic"

    def split(self, name: str) -> np.ndarray:
        """(N, V, 3) float32 read-only memmap of split ``name`` (train | val | test)."""
        if name not in SPLIT_NAMES:
            raise UserError(f"split {name!r}: unknown split (use {', '.join(SPLIT_NAMES)})")
        if name not in self._splits:
            self._splits[name] = np.load(self.root / f"{name}.npy", mmap_mode="r")
        return self._splits[name]

    def ids(self, name: str) -> list[str]:
        """Source ids of split ``name``, in row order."""
        return list(self.manifest["splits"][name]["ids"])

    def source_index(self, name: str) -> np.ndarray:
        """Global source indices (synthetic: generator frame ids) of split ``name``, in row order."""
        return np.asarray(self.manifest["splits"][name]["index"], dtype=np.int64)

    def normalise(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=np.float32) - self.mean) / self.std

    def denormalise(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float32) * self.std + self.mean


def _file(root: Path, name: str) -> Path:
    p = root / name
    if not p.is_file():
        raise UserError(f"{p}: prepared dataset file missing (run: python -m data_pipelines.prepare)")
    return p


def _npy_header(path: Path) -> tuple[tuple, np.dtype]:
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = reader(fh)
    except Exception as exc:
        raise UserError(f"{path}: not a readable .npy file ({type(exc).__name__}: {exc})") from None
    return tuple(shape), np.dtype(dtype)


def load_prepared(root: str | Path, *, verify: bool = False) -> PreparedDataset:
    """Open a prepared dataset folder, checking that every file exists and the shapes agree.

    ``verify=True`` also recomputes every file's sha256 against the manifest.
    """
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"{root}: prepared dataset folder not found (run: python -m data_pipelines.prepare)")
    mpath = _file(root, MANIFEST)
    try:
        manifest = json.loads(mpath.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{mpath}: unreadable manifest ({exc})") from None
    if manifest.get("format_version") != FORMAT_VERSION:
        raise UserError(f"{mpath}: field 'format_version' is {manifest.get('format_version')!r}, this code reads {FORMAT_VERSION} (re-run prepare)")
    files = manifest.get("files") or {}
    for name in files:
        _file(root, name)
    template_V, F = mesh_io.read_mesh(_file(root, "template.ply"))
    n_v = len(template_V)
    if manifest.get("vertices") != n_v:
        raise UserError(f"{root / 'template.ply'}: {n_v} vertices, manifest field 'vertices' says {manifest.get('vertices')}")
    for s in SPLIT_NAMES:
        p = _file(root, f"{s}.npy")
        shape, dtype = _npy_header(p)
        want = (int(manifest["sizes"][s]), n_v, 3)
        if shape != want or dtype != np.float32:
            raise UserError(f"{p}: shape {shape} dtype {dtype}, expected {want} float32 (manifest 'sizes' and template.ply)")
    labels = None
    if manifest.get("labelled"):
        p = _file(root, "labels.npy")
        labels = np.load(p, allow_pickle=False)
        if labels.shape != (n_v,) or not np.issubdtype(labels.dtype, np.integer):
            raise UserError(f"{p}: shape {labels.shape} dtype {labels.dtype}, expected ({n_v},) integers")
        labels = labels.astype(np.int64)
    p = _file(root, "stats.npz")
    try:
        with np.load(p, allow_pickle=False) as z:
            mean, std = z["mean"], z["std"]
    except Exception as exc:
        raise UserError(f"{p}: unreadable stats ({type(exc).__name__}: {exc})") from None
    for key, a in (("mean", mean), ("std", std)):
        if a.shape != (n_v, 3):
            raise UserError(f"{p}: field {key!r} has shape {a.shape}, expected ({n_v}, 3)")
    if not (std > 0).all():
        raise UserError(f"{p}: field 'std' has non-positive entries")
    if verify:
        verify_checksums(root, manifest)
    return PreparedDataset(root=root, manifest=manifest, template_V=template_V, F=F, labels=labels,
                           mean=mean.astype(np.float32), std=std.astype(np.float32))


def verify_checksums(root: Path, manifest: dict) -> None:
    for name, digest in (manifest.get("files") or {}).items():
        got = mesh_io.sha256_file(root / name)
        if got != digest:
            raise UserError(f"{root / name}: sha256 {got[:12]}… does not match manifest field 'files' ({digest[:12]}…): "
                            "the file changed after prepare wrote it; re-run prepare")


def dense_ground_truth(prepared: PreparedDataset, split: str, face_ids, bary, *, rows=None, chunk: int = 64) -> np.ndarray:
    """Continuous ground truth of split ``split`` at surface points (template face id + barycentric).

    Synthetic datasets only: rebuilds the generator from the manifest parameters and evaluates
    its meshes (``rows``: optional subset of the split's rows) → (n, Q, 3) float64, metres.
    """
    if not prepared.is_synthetic:
        raise UserError(f"{prepared.root}: dense ground truth exists only for synthetic datasets (source is {prepared.manifest.get('source')!r})")
    gen = prepared._generator
    if gen is None:
        from data_pipelines.sources.synthetic import generate

        g = prepared.manifest["provenance"]["generator"]
        gen = generate(g["name"], g["size"], int(g["seed"]), g.get("parts"))
        if _jsonable(gen.params) != g["params"]:
            raise UserError(f"{prepared.root / MANIFEST}: field 'provenance.generator.params' does not match the current generator (code changed?); re-run prepare")
        prepared._generator = gen
    ids = prepared.source_index(split)
    if rows is not None:
        ids = ids[np.asarray(rows, dtype=np.int64)]
    face_ids = np.asarray(face_ids, dtype=np.int64)
    bary = np.asarray(bary, dtype=np.float64)
    out = np.empty((len(ids), len(face_ids), 3), dtype=np.float64)
    for a in range(0, len(ids), chunk):
        out[a:a + chunk] = gen.evaluate(ids[a:a + chunk], face_ids, bary)
    return out


def _jsonable(obj):
    """Round-trip through JSON, as the manifest stores it."""
    return json.loads(json.dumps(obj, sort_keys=True, default=mesh_io._json_default))


def save_npz_deterministic(path: Path, **arrays: np.ndarray) -> None:
    """Like ``np.savez`` but byte-reproducible (fixed zip timestamps, sorted keys, stored)."""
    with mesh_io.atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
            for key in sorted(arrays):
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]), allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
