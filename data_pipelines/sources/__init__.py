"""Raw mesh sources: one class per on-disk format, all behind the same small interface.

A source lists its meshes in a fixed, deterministic order (global index ``0..N-1``) and gives,
per mesh, a string id (``ids``), a sequence index (``sequence``, into ``sequence_names``), the frame's
position inside its sequence (``frame``) and, where the format has one, an expression/motion name
(``groups``, for the extrapolation split) and a given train/test assignment (``given``, npy).
``read(indices)`` returns the meshes as float32 (n, V, 3) in metres, validated (vertex count equal to
the template's, finite coordinates), reading lazily so that full-size data is streamed.

``open_source(dataset_cfg)`` builds the right source from a ``dataset`` config node.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_pipelines.errors import UserError


# Meshes are read as metres (COMA, DFAUST and Neural3DMM's .npy are): a head spans ~0.3 m, a body ~2 m.
# Data in millimetres (or centimetres) spans 1000× (100×) more and would give errors in metres × 1000.
MAX_EXTENT_M = 10.0         # bounding-box diagonal of one mesh
MAX_COORDINATE_M = 1000.0   # any coordinate (a mesh may lie away from the origin, not a kilometre away)


def _units_problem(extent: float, far: float) -> str:
    if extent > MAX_EXTENT_M:
        return (f"field 'vertex' spans {extent:.4g} (bounding-box diagonal), more than {MAX_EXTENT_M:g} m for one mesh; "
                "meshes are read as metres (COMA, DFAUST and the Neural3DMM .npy files are): convert millimetres "
                "(÷ 1000) or centimetres (÷ 100) to metres")
    return (f"field 'vertex' has a coordinate {far:.4g} from the origin, more than {MAX_COORDINATE_M:g} m; meshes "
            "are read as metres: convert the data to metres")


@dataclass
class MeshSource:
    """Base class; subclasses fill the fields and implement ``_read``."""

    name: str
    kind: str
    template_V: np.ndarray                       # (V,3) float64
    F: np.ndarray                                # (F,3) int64
    ids: list[str]                               # (N,) source ids, global order
    sequence: np.ndarray                         # (N,) int64 into sequence_names
    frame: np.ndarray                            # (N,) int64 position within the sequence
    sequence_names: list[str]
    labels: np.ndarray | None = None             # (V,) int64 part labels
    part_names: list[str] = field(default_factory=list)
    groups: np.ndarray | None = None             # (N,) str: expression / motion name
    given: np.ndarray | None = None              # (N,) str: 'train' | 'test' (npy format)
    template_note: str = ""

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def n_vertices(self) -> int:
        return int(len(self.template_V))

    def read(self, indices) -> np.ndarray:
        """Meshes ``indices`` (ascending global indices) → (n, V, 3) float32, validated."""
        indices = np.asarray(indices, dtype=np.int64)
        out = np.asarray(self._read(indices), dtype=np.float32)
        if out.shape != (len(indices), self.n_vertices, 3):
            raise UserError(f"{self.name}: source returned shape {out.shape}, expected {(len(indices), self.n_vertices, 3)}")
        bad = ~np.isfinite(out).all(axis=(1, 2))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise UserError(f"{self.describe(int(indices[k]))}: field 'vertex' has non-finite (NaN/Inf) coordinates")
        if len(out):
            extent = np.linalg.norm(out.max(axis=1).astype(np.float64) - out.min(axis=1), axis=1)
            far = np.abs(out).max(axis=(1, 2))
            bad = (extent > MAX_EXTENT_M) | (far > MAX_COORDINATE_M)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise UserError(f"{self.describe(int(indices[k]))}: {_units_problem(float(extent[k]), float(far[k]))}")
        return out

    def __post_init__(self) -> None:
        V = np.asarray(self.template_V, dtype=np.float64)
        if len(V) and np.isfinite(V).all():
            extent, far = float(np.linalg.norm(V.max(0) - V.min(0))), float(np.abs(V).max())
            if extent > MAX_EXTENT_M or far > MAX_COORDINATE_M:
                # template_note names its file: "dataset.template <path>", "first mesh <path>", "template <path>"
                raise UserError(f"{self.name}: {self.template_note or 'template'}: {_units_problem(extent, far)}")

    def describe(self, index: int) -> str:
        """Human-readable location (file / key) of mesh ``index`` for error messages."""
        return f"{self.name}: mesh {self.ids[index]}"

    def provenance(self) -> dict:
        """Generator parameters or input file hashes (call after every mesh has been read)."""
        return {}

    def close(self) -> None:
        pass

    def _read(self, indices: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


def frames_within_sequences(sequence: np.ndarray) -> np.ndarray:
    """Position of every mesh inside its sequence, given meshes grouped by sequence in order."""
    sequence = np.asarray(sequence, dtype=np.int64)
    frame = np.zeros(len(sequence), dtype=np.int64)
    counts: dict[int, int] = {}
    for i, s in enumerate(sequence.tolist()):
        frame[i] = counts.get(s, 0)
        counts[s] = frame[i] + 1
    return frame


def require(ds, key: str):
    """``ds[key]`` of a dataset config node, with a clear error naming ``dataset.<key>``."""
    from omegaconf import OmegaConf
    from omegaconf.errors import MissingMandatoryValue

    if has(ds, key) and OmegaConf.is_config(ds) and OmegaConf.is_missing(ds, key):
        raise UserError(f"dataset.{key} is required for dataset {ds.get('name', '?')!r} (set dataset.{key}=...)")
    if not has(ds, key):
        raise UserError(f"dataset.{key}: option missing from the dataset config")
    try:
        value = ds[key]
    except MissingMandatoryValue:
        raise UserError(f"dataset.{key} is required for dataset {ds.get('name', '?')!r} (set dataset.{key}=...)") from None
    if OmegaConf.is_config(value):
        value = OmegaConf.to_container(value, resolve=True)
    return value


#: ``dataset.*`` keys that say where the raw data lies, not what it is: moving the downloads changes
#: none of them meaningfully (the content is compared by data_pipelines.prepare.check_source_matches)
ORIGIN_KEYS = ("root", "files", "template", "labels")


def given(ds, key: str):
    """``ds[key]`` when it names something (not unset, ``???`` or null/empty), else None."""
    from omegaconf import OmegaConf

    if not has(ds, key) or (OmegaConf.is_config(ds) and OmegaConf.is_missing(ds, key)):
        return None
    value = ds.get(key)
    return None if value is None or str(value) in ("", "???") else value


def has(ds, key: str) -> bool:
    """Whether the config node has option ``key`` (also when its value is the mandatory ``???``)."""
    try:
        return key in ds.keys()
    except Exception:
        return key in ds


def existing_dir(ds, key: str = "root") -> Path:
    root = require(ds, key)
    if root is None or str(root) == "":
        raise UserError(f"dataset.{key} is required for dataset {ds.get('name', '?')!r} (set dataset.{key}=<folder>)")
    path = Path(str(root)).expanduser()
    if not path.is_dir():
        raise UserError(f"dataset.{key}={root}: folder not found")
    return path


def load_labels(ds, n_vertices: int) -> tuple[np.ndarray | None, list[str]]:
    """Per-vertex part labels from ``dataset.labels`` (.npy of V ints) and optional ``dataset.part_names``."""
    value = require(ds, "labels") if has(ds, "labels") else None
    if value is None or str(value) == "":
        return None, []
    path = Path(str(value)).expanduser()
    if not path.is_file():
        raise UserError(f"dataset.labels={value}: file not found")
    try:
        labels = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise UserError(f"{path}: dataset.labels is not a readable .npy file ({type(exc).__name__}: {exc})") from None
    labels = np.asarray(labels).reshape(-1) if np.asarray(labels).ndim == 2 and 1 in np.asarray(labels).shape else np.asarray(labels)
    if labels.ndim != 1 or len(labels) != n_vertices:
        raise UserError(f"{path}: dataset.labels has shape {tuple(labels.shape)}, expected ({n_vertices},) (one label per template vertex)")
    if not np.issubdtype(labels.dtype, np.integer):
        if np.issubdtype(labels.dtype, np.floating) and np.all(np.isfinite(labels)) and np.all(labels == np.round(labels)):
            labels = labels.astype(np.int64)
        else:
            raise UserError(f"{path}: dataset.labels must hold integers, got dtype {labels.dtype}")
    labels = labels.astype(np.int64)
    if labels.min() < 0:
        raise UserError(f"{path}: dataset.labels has negative values")
    names = require(ds, "part_names") if has(ds, "part_names") else None
    uniq = np.unique(labels)
    if names is None:
        names = [f"part{int(u)}" for u in range(int(uniq.max()) + 1)]
    else:
        names = [str(n) for n in names]
        if len(names) <= int(uniq.max()):
            raise UserError(f"dataset.part_names has {len(names)} names but dataset.labels uses label {int(uniq.max())}")
    return labels, names


def open_source(ds) -> MeshSource:
    """Build the source named by ``dataset.source`` (synthetic | coma | dfaust | npy)."""
    kind = require(ds, "source")
    if kind == "synthetic":
        from data_pipelines.sources.synthetic import SyntheticSource

        return SyntheticSource.from_config(ds)
    if kind == "coma":
        from data_pipelines.sources.coma import ComaSource

        return ComaSource.from_config(ds)
    if kind == "dfaust":
        from data_pipelines.sources.dfaust import DfaustSource

        return DfaustSource.from_config(ds)
    if kind == "npy":
        from data_pipelines.sources.npy import NpySource

        return NpySource.from_config(ds)
    raise UserError(f"dataset.source={kind!r}: unknown source (use synthetic, coma, dfaust or npy)")


def rel_path(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies under it, else as given (POSIX form)."""
    import os

    p = Path(path)
    try:
        return Path(os.path.relpath(p.resolve(), Path.cwd().resolve())).as_posix() if p.resolve().is_relative_to(Path.cwd().resolve()) else p.as_posix()
    except (ValueError, OSError):
        return p.as_posix()
