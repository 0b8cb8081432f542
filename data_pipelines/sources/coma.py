"""COMA registered meshes: ``<root>/<subject>/<expression>/<expression>.<6-digit frame>.ply``.

Paths are globbed as ``*/*/*.ply`` (the extension in any case: ``.ply``, ``.PLY``) and **sorted** (the
peers use filesystem order, which is not portable) by subject, expression, file stem and frame number: COMA's zero-padded names sort the same
as plain strings, and a tree renamed without the padding (``bareteeth.12.ply``) keeps its frames in
time order, which the ``runs`` split and ``val=last`` rely on. A file whose name has no frame number
is refused by name, and so is one frame number twice in a sequence. Sequence = ``<subject>/<expression>``; group (for the extrapolation split) = expression.
Meshes are read with ``mesh_io.parse_ply`` (binary or ASCII; falls back to trimesh for unusual
layouts); every frame's triangles are checked against the template's (a file cut short in its face
block or of another topology is refused), and each file is hashed while it is read. Hidden files
(``._*`` written by macOS, and a ``__MACOSX`` folder) are skipped.

The interpolation split works on positions in this order, so a lost sequence shifts every later
index: an expression folder with no meshes is refused by name, and a tree that lacks some of the
release's 12 subjects or 12 expressions (``RELEASE_SUBJECTS`` / ``RELEASE_EXPRESSIONS``, peers §1.1) —
a subset, which users run on purpose — gets a warning line on stderr once prepared
(``coverage_warning``); the subjects and expressions found, and those missing, are recorded in the
manifest (``provenance``).
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, existing_dir, frames_within_sequences, load_labels, rel_path, require, has

_FRAME = re.compile(r"^(?P<stem>.+)\.(?P<frame>\d+)\.ply$", re.IGNORECASE)

#: the registered-data release (COMA's ``facemesh.py``; peers §1.1): 12 subjects × 12 expressions
RELEASE_SUBJECTS = (
    "FaceTalk_170725_00137_TA", "FaceTalk_170728_03272_TA", "FaceTalk_170731_00024_TA", "FaceTalk_170809_00138_TA",
    "FaceTalk_170811_03274_TA", "FaceTalk_170811_03275_TA", "FaceTalk_170904_00128_TA", "FaceTalk_170904_03276_TA",
    "FaceTalk_170908_03277_TA", "FaceTalk_170912_03278_TA", "FaceTalk_170913_03279_TA", "FaceTalk_170915_00223_TA",
)
RELEASE_EXPRESSIONS = (   # the same names as data_pipelines.synthetic.face.EXPRESSIONS, sorted
    "bareteeth", "cheeks_in", "eyebrow", "high_smile", "lips_back", "lips_up",
    "mouth_down", "mouth_extreme", "mouth_middle", "mouth_open", "mouth_side", "mouth_up",
)


def _skipped(name: str) -> bool:
    """Hidden entries (macOS ``._*`` resource forks, ``.git``) and macOS zip's ``__MACOSX`` folder."""
    return name.startswith(".") or name == "__MACOSX"


def _scan(root: Path) -> tuple[list[str], list[Path]]:
    """``<subject>/<expression>/<file>.ply`` paths under ``root`` (relative, POSIX; the extension in any
    case) and the expression folders that hold none."""
    rel, empty = [], []
    for subject in sorted(root.iterdir()):
        if _skipped(subject.name) or not subject.is_dir():
            continue
        for expression in sorted(subject.iterdir()):
            if _skipped(expression.name) or not expression.is_dir():
                continue
            found = [f"{subject.name}/{expression.name}/{f.name}" for f in expression.iterdir()
                     if not _skipped(f.name) and f.suffix.lower() == ".ply" and f.is_file()]
            if found:
                rel.extend(found)
            elif expression.name in RELEASE_EXPRESSIONS:
                # an emptied sequence of the release; other mesh-less folders (a peer's processed/
                # arrays, renders) are not sequences and are ignored, as the */*/*.ply glob did
                empty.append(expression)
    return rel, empty


def _missing(found, release) -> list[str]:
    return [n for n in release if n not in found]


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
    subjects: list[str]                 # sorted subject / expression folder names found
    expressions: list[str]

    @classmethod
    def from_config(cls, ds) -> "ComaSource":
        root = existing_dir(ds, "root")
        # hidden entries (macOS ``._*`` resource forks, ``.git``) are skipped, as the peers' glob.glob does
        found, empty = _scan(root)
        if not found:
            raise UserError(f"dataset.root={root}: no meshes found (expected <subject>/<expression>/<expression>.<frame>.ply)")
        if empty:
            more = f" (and {len(empty) - 1} more: {', '.join(p.relative_to(root).as_posix() for p in empty[1:4])}" \
                   f"{', ...' if len(empty) > 4 else ''})" if len(empty) > 1 else ""
            raise UserError(f"{empty[0]}: expression folder holds no meshes (expected {empty[0].name}.<frame>.ply files "
                            f"under dataset.root={root}){more}; the interpolation split counts meshes by position, so "
                            "restore its meshes or remove the folder")
        keys = sorted(_frame_key(root, r) for r in found)
        for a, b in zip(keys, keys[1:]):
            if a[:4] == b[:4]:   # e.g. bareteeth.000001.ply and bareteeth.1.ply, or .ply beside .PLY
                raise UserError(f"{root / b[4]}: frame {b[3]} of {a[0]}/{a[1]} again (also {root / a[4]}); each frame "
                                "once, or the same mesh is counted twice (dataset.root)")
        rel = [k[4] for k in keys]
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
        src.subjects = sorted({r.split("/")[0] for r in rel})
        src.expressions = sorted({r.split("/")[1] for r in rel})
        return src

    def coverage(self) -> dict:
        """Subjects and expressions found, and those of the release that are not (recorded in the manifest)."""
        have = set(self.sequence_names)
        gaps = [f"{s}/{e}" for s in self.subjects for e in self.expressions if f"{s}/{e}" not in have]
        return {
            "subjects": list(self.subjects),
            "expressions": list(self.expressions),
            "missing_subjects": _missing(self.subjects, RELEASE_SUBJECTS),
            "missing_expressions": _missing(self.expressions, RELEASE_EXPRESSIONS),
            "missing_sequences": gaps,    # <subject>/<expression> of the found names with no folder
            "not_in_release": [n for n in self.subjects if n not in RELEASE_SUBJECTS]
                              + [n for n in self.expressions if n not in RELEASE_EXPRESSIONS],
        }

    def coverage_warning(self) -> str | None:
        """One line when the tree is not the whole release (a subset is allowed, but the interpolation
        split's positions then differ from the peers'); None for the complete release."""
        c = self.coverage()
        parts = []
        if c["missing_subjects"]:
            parts.append(f"missing {len(c['missing_subjects'])} of {len(RELEASE_SUBJECTS)} subjects {c['missing_subjects']}")
        if c["missing_expressions"]:
            parts.append(f"missing {len(c['missing_expressions'])} of {len(RELEASE_EXPRESSIONS)} expressions {c['missing_expressions']}")
        if c["missing_sequences"]:
            gaps = c["missing_sequences"]
            parts.append(f"missing {len(gaps)} <subject>/<expression> folder(s) ({', '.join(gaps[:4])}"
                         + (", ...)" if len(gaps) > 4 else ")"))
        if c["not_in_release"]:
            parts.append(f"names not in the release {c['not_in_release']}")
        if not parts:
            return None
        return (f"dataset.root={rel_path(self.root)}: not the full COMA release (12 subjects x 12 expressions): "
                + "; ".join(parts) + f" ({len(c['subjects'])} subjects, {len(c['expressions'])} expressions found, "
                "recorded in manifest.json provenance.coverage); the interpolation split counts meshes by position, "
                "so its test set is not the peers'")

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
            "coverage": self.coverage(),
            "inputs_sha256": {i: self.hashes[i] for i in self.ids},
        }
