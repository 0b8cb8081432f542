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
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from data_pipelines.errors import UserError

MESH_SUFFIXES = (".ply", ".obj", ".off", ".stl")


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def parse_ply(data: bytes, where: str) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Parse a PLY (binary or ASCII) held in ``data`` → (V float64 (n, 3), F int64 (m, 3) or None).

    The vertex element must come first with scalar properties (any order, extra ones such as normals
    or colours are skipped). A triangle ``face`` element right after it (a ``list`` property, the
    usual ``vertex_indices``, plus optional scalar properties) is read too, so a file cut short in its
    face block or with other triangles is caught; F is None when there is no such element or its
    layout is not handled here (more list properties). Returns ``None`` when the vertex layout is not
    handled (the caller falls back to trimesh). Raises ``UserError`` on a malformed or truncated file
    and on non-triangular faces (never triangulated silently: face order is part of the template).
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
    # per element: (name, count, [(property, dtype code or None for a list, (count, index) codes of a list)])
    elements: list[tuple[str, int, list[tuple[str, str | None, tuple[str, str] | None]]]] = []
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
            if parts[1] == "list" and len(parts) == 5 and parts[2] in _PLY_TYPES and parts[3] in _PLY_TYPES:
                elements[-1][2].append((parts[4], None, (_PLY_TYPES[parts[2]], _PLY_TYPES[parts[3]])))
            elif parts[1] == "list":
                elements[-1][2].append((parts[-1], None, None))
            elif len(parts) == 3 and parts[1] in _PLY_TYPES:
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]], None))
            else:
                return None
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        return None
    if not elements or elements[0][0] != "vertex":
        return None
    _, n, props = elements[0]
    if any(t is None for _, t, _ in props):
        return None
    names = [p for p, _, _ in props]
    if not all(c in names for c in "xyz"):
        raise UserError(f"{where}: PLY vertex element lacks x/y/z properties")
    face = elements[1] if len(elements) > 1 and elements[1][0] == "face" else None
    lists = [lp for _, t, lp in face[2] if t is None] if face else []
    # a triangle list first, then scalars only: the layout read here
    face_ok = face is not None and len(lists) == 1 and lists[0] is not None and face[2][0][1] is None
    if fmt == "ascii":
        lines = data[body:].split(b"\n", n + (face[1] if face_ok else 0))
        try:
            table = np.array(b" ".join(lines[:n]).split(), dtype=np.float64).reshape(n, len(props))
        except ValueError:
            raise UserError(f"{where}: truncated or malformed ASCII PLY vertex block") from None
        V = np.ascontiguousarray(table[:, [names.index(c) for c in "xyz"]])
        F = None
        if face_ok:
            m = face[1]
            rows = [r.split() for r in lines[n:n + m]]
            if len(rows) < m or any(not r for r in rows):
                raise UserError(f"{where}: truncated ASCII PLY face block ({len(rows)} of {m} faces)")
            poly = next((k for k, r in enumerate(rows) if r[0] != b"3"), None)
            if poly is not None:
                _not_triangles(where, poly, rows[poly][0].decode(errors="replace"))
            try:
                F = np.array([r[1:4] for r in rows], dtype=np.int64)
            except ValueError:
                raise UserError(f"{where}: malformed ASCII PLY face block") from None
            if len(F) and F.shape[1] != 3:
                raise UserError(f"{where}: truncated or malformed ASCII PLY face block")
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(p, order + t) for p, t, _ in props])
        need = body + n * dtype.itemsize
        if len(data) < need:
            raise UserError(f"{where}: truncated PLY file ({len(data)} bytes, vertex block needs {need})")
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=body)
        V = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
        F = None
        if face_ok and face[1]:
            m = face[1]
            ct, it = lists[0]
            fdt = np.dtype([("n", order + ct), ("v", order + it, (3,))]
                           + [(f"p{k}", order + t) for k, (_, t, _) in enumerate(face[2][1:])])
            first = np.frombuffer(data, dtype=order + ct, count=1, offset=need) if len(data) > need else None
            if first is None:
                raise UserError(f"{where}: truncated PLY file ({len(data)} bytes, face block starts at {need})")
            if int(first[0]) != 3:
                _not_triangles(where, 0, int(first[0]))
            fneed = need + m * fdt.itemsize     # triangles: fixed-size records, so the length is known
            if len(data) < fneed:
                raise UserError(f"{where}: truncated PLY file ({len(data)} bytes, face block needs {fneed})")
            frec = np.frombuffer(data, dtype=fdt, count=m, offset=need)
            poly = np.flatnonzero(frec["n"] != 3)
            if len(poly):       # a later n-gon shifts every record after it: not a triangle mesh
                _not_triangles(where, int(poly[0]), int(frec["n"][poly[0]]))
            F = frec["v"].astype(np.int64)
    if F is not None and len(F) and (F.min() < 0 or F.max() >= n):
        bad = int(F.max()) if F.max() >= n else int(F.min())
        raise UserError(f"{where}: field 'face' indexes vertex {bad} outside 0..{n - 1}")
    return V, F


def _not_triangles(where: str, face: int, count) -> None:
    raise UserError(f"{where}: field 'face' is not triangular (face {face} has {count} vertices); "
                    "triangulate the mesh first (its face order defines the template)")


def same_faces(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether two face arrays hold the same triangles (in any order, any rotation or winding)."""
    if A.shape != B.shape:
        return False
    if np.array_equal(A, B):
        return True
    a = np.unique(np.sort(A, axis=1), axis=0)          # each sorted key once (was twice for A)
    return len(a) == len(A) and np.array_equal(a, np.unique(np.sort(B, axis=1), axis=0))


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
    parsed = None
    if path.suffix.lower() == ".ply":       # our reader: the same checks and messages as every COMA frame
        try:
            parsed = parse_ply(path.read_bytes(), str(path))
        except OSError as exc:
            raise UserError(f"{path}: cannot read mesh ({exc.strerror or exc})") from None
    if parsed is not None and parsed[1] is not None:
        V, F = parsed
    else:
        _reject_polygons(path)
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


def _reject_polygons(path: Path) -> None:
    """Refuse an OBJ/OFF with faces of more than 3 vertices: trimesh would triangulate them and so
    renumber the faces, which every template array is indexed by."""
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".off"):
        return
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise UserError(f"{path}: cannot read mesh ({exc.strerror or exc})") from None
    if suffix == ".obj":
        n_v = sum(1 for ln in lines if ln.startswith(("v ", "v\t")))
        faces = (ln.split() for ln in lines if ln.startswith("f ") or ln.startswith("f\t"))
        for k, tok in enumerate(faces):
            if len(tok) != 4:
                _not_triangles(str(path), k, len(tok) - 1)
            for t in tok[1:]:
                i = t.split("/")[0]
                # OBJ indices are 1-based (negative: relative to the end, left to the reader)
                if i.lstrip("-").isdigit() and (int(i) == 0 or int(i) > n_v):
                    raise UserError(f"{path}: field 'face': face {k} names vertex {i} (OBJ indices are 1-based), "
                                    f"the file has {n_v} vertices")
        return
    rows = [ln.split("#")[0].split() for ln in lines]
    rows = [r for r in rows if r]
    if not rows or not rows[0][0].upper().endswith("OFF"):
        return
    head = rows[0][1:] if len(rows[0]) > 1 else (rows[1] if len(rows) > 1 else [])
    start = 1 if len(rows[0]) > 1 else 2
    try:
        nv, nf = int(head[0]), int(head[1])
    except (IndexError, ValueError):
        return          # trimesh reports a malformed header
    for k, r in enumerate(rows[start + nv:start + nv + nf]):
        if r[0] != "3":
            _not_triangles(str(path), k, r[0])


def check_mesh_arrays(V: np.ndarray, F: np.ndarray, where: str) -> None:
    """Validate finite vertices and in-range face indices; ``where`` names the source in errors."""
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise UserError(f"{where}: field 'vertex' has non-finite (NaN/Inf) coordinates at vertices {id_list(np.flatnonzero(bad))}")
    if F.min() < 0 or F.max() >= len(V):
        off = np.flatnonzero((F < 0).any(1) | (F >= len(V)).any(1))
        raise UserError(f"{where}: field 'face' indexes vertices outside 0..{len(V) - 1} at faces {id_list(off)}")


def repeated_vertex_faces(F: np.ndarray) -> np.ndarray:
    """(#F,) bool: faces that name a vertex twice (e.g. OBJ ``f 1 1 3``): no triangle, no normal."""
    F = np.asarray(F)
    return (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])


def check_no_repeated_vertex_faces(F: np.ndarray, where: str) -> None:
    deg = np.flatnonzero(repeated_vertex_faces(F))
    if len(deg):
        raise UserError(f"{where}: field 'face' has {len(deg)} faces with a repeated vertex, first face {int(deg[0])}")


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

    On any exception the temporary file is removed and ``path`` is left untouched; one left by a
    writer that was killed (``kill -9``, SIGTERM) is removed by the next write of ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path), suffix=".tmp", dir=path.parent)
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
    is complete. On failure nothing is left behind (nor the parent folders this call made); a temporary that a killed process (SIGKILL, power
    loss) left is removed by the next build of the same ``path`` (its name holds the writer's pid).
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise UserError(f"{path}: output exists and is not a directory")
        if any(path.iterdir()) and not overwrite:
            raise UserError(f"{path}: output directory exists and is not empty (remove it or choose another)")
    made = [d for d in path.parents if not d.exists()]      # innermost first: removed again on failure
    path.parent.mkdir(parents=True, exist_ok=True)
    if not os.access(path.parent, os.W_OK):
        raise UserError(f"{path.parent}: output folder is not writable")
    _remove_stale_temporaries(path)
    tmp = Path(tempfile.mkdtemp(prefix=_temporary_prefix(path), suffix=".tmp", dir=path.parent))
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
        for d in made:          # the folders this call created, if still empty
            try:
                d.rmdir()
            except OSError:
                break
        raise


def _host() -> str:
    import socket

    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"


def _temporary_prefix(path: Path) -> str:
    """``.<name>.<pid>.<host>.``: whose temporary it is — a process of this machine (``_remove_stale_temporaries``
    tells a killed writer from a live one by its pid, and leaves other machines' alone: a run folder on a
    shared file system is written from SLURM nodes too)."""
    return f".{path.name}.{os.getpid()}.{_host()}."


def _remove_stale_temporaries(path: Path) -> None:
    """Remove ``.<name>.<pid>.<host>.*.tmp`` siblings of ``path`` (and older ``.<name>.<pid>.*.tmp``
    folders) whose writer, a process of this machine, no longer runs."""
    import glob

    host = _host()
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        fields = tmp.name[len(path.name) + 2:].split(".")
        pid = fields[0]
        if len(fields) >= 4 and fields[1] != host:
            continue        # another machine's writer: its process is not ours to look up
        if len(fields) < 4 and not tmp.is_dir():
            continue        # a file named before temporaries carried their host: whose, we cannot tell
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)
        except (PermissionError, OverflowError):
            pass            # alive under another user, or not a pid: leave it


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
