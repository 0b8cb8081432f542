"""Mesh and array I/O with fixed conventions and atomic writes.

Conventions (libigl style): ``V`` is (#V, 3) float64, ``F`` is (#F, 3) int64, 0-based.
Meshes are read without any processing: vertex order and face order are kept exactly, because
every downstream array is indexed by template vertex id.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from data_pipelines.errors import UserError

MESH_SUFFIXES = (".ply", ".obj", ".off", ".stl")


def read_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (.ply/.obj/.off/.stl) → (V float64 (n,3), F int64 (m,3)).

    Raises ``UserError`` naming the file when it is missing, unreadable, not triangular,
    empty, has out-of-range face indices, or non-finite coordinates.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: mesh file not found")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UserError(f"{path}: unsupported mesh format {path.suffix!r} (use one of {', '.join(MESH_SUFFIXES)})")
    try:
        mesh = trimesh.load(path, process=False, maintain_order=True, force="mesh")
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise UserError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    V = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64)
    F = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise UserError(f"{path}: field 'vertex' is empty or not (n, 3)")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise UserError(f"{path}: field 'face' is empty or not triangular")
    check_mesh_arrays(V, F, str(path))
    return np.ascontiguousarray(V), np.ascontiguousarray(F)


def check_mesh_arrays(V: np.ndarray, F: np.ndarray, where: str) -> None:
    """Validate finite vertices and in-range face indices; ``where`` names the source in errors."""
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise UserError(f"{where}: field 'vertex' has non-finite (NaN/Inf) coordinates at vertices {id_list(np.flatnonzero(bad))}")
    if F.min() < 0 or F.max() >= len(V):
        off = np.flatnonzero((F < 0).any(1) | (F >= len(V)).any(1))
        raise UserError(f"{where}: field 'face' indexes vertices outside 0..{len(V) - 1} at faces {id_list(off)}")


def as_mesh_arrays(V, F, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes, dtypes, finiteness and index range → contiguous (V float64, F int64)."""
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise UserError(f"{where}: field 'vertex' must be a non-empty (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise UserError(f"{where}: field 'face' must be a non-empty (m, 3) triangle array, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        raise UserError(f"{where}: field 'face' must hold integers, got dtype {F.dtype}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    check_mesh_arrays(V, F, where)
    return V, F


def id_list(ids, limit: int = 10) -> str:
    """'3, 7, 9, … (42 in all)': the first ids of a set, for error messages."""
    a = np.asarray(ids).ravel()
    s = ", ".join(str(int(x)) for x in a[:limit])
    return s + (f", … ({len(a)} in all)" if len(a) > limit else "")


def write_ply(path: str | os.PathLike, V: np.ndarray, F: np.ndarray) -> None:
    """Write a binary PLY atomically, keeping vertex and face order (float64 vertices)."""
    path = Path(path)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    faces = np.empty(len(F), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"] = 3
    faces["idx"] = np.asarray(F, dtype=np.int64)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(np.ascontiguousarray(V, dtype="<f8").tobytes())
            fh.write(faces.tobytes())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling path; on success rename it onto ``path`` (atomic on POSIX).

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        if tmp.exists():
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, allow_existing_empty: bool = True, overwrite: bool = False) -> Iterator[Path]:
    """Build a directory under a temporary sibling name, then rename it to ``path``.

    ``path`` must not exist, or be an empty directory (``allow_existing_empty``), unless
    ``overwrite`` is set, in which case an existing directory is replaced only after the new one
    is complete. On failure nothing is left behind.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise UserError(f"{path}: output exists and is not a directory")
        if any(path.iterdir()) and not overwrite:
            raise UserError(f"{path}: output directory exists and is not empty (remove it or choose another)")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not os.access(path.parent, os.W_OK):
        raise UserError(f"{path.parent}: output folder is not writable")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp creates 0700; give the usual folder mode
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def staged_files(root: str | os.PathLike) -> Iterator[Path]:
    """Write files under a temporary sibling folder, then move each into place under ``root``.

    For outputs that share ``root`` with files they do not own (a report writes some of the files
    of ``results/``, beside the runs' metrics): unlike ``atomic_dir`` it replaces only the files made
    in the folder. On any exception nothing under ``root`` has changed and the folder is removed.
    """
    root = Path(root)
    if root.exists() and not (root.is_dir() and os.access(root, os.W_OK)):
        raise UserError(f"{root}: output folder is not a writable folder")
    root.parent.mkdir(parents=True, exist_ok=True)    # root itself only once there is something to move
    stage = Path(tempfile.mkdtemp(prefix=f".{root.name}.", suffix=".tmp", dir=root.parent))
    try:
        yield stage
        mode = 0o666 & ~_umask()
        for f in sorted(p for p in stage.rglob("*") if p.is_file()):
            dest = root / f.relative_to(stage)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.chmod(f, mode)
            os.replace(f, dest)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    """``np.save`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, array)


def read_json(path: str | os.PathLike):
    """Parse a JSON file; an unreadable or invalid file is one UserError naming it."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None


def save_json(path: str | os.PathLike, obj) -> None:
    """Write JSON atomically (sorted keys, indent 2, trailing newline)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def sha256_arrays(*arrays: np.ndarray) -> str:
    """Hex SHA-256 over arrays' dtype, shape and bytes (cache keys for derived geometry)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()
