"""Procedural COMA-like and DFAUST-like benchmarks with continuous ground truth (SPEC §2.1).

``generate(name, size, seed)`` returns a :class:`SyntheticDataset`: a fixed-topology template
(built procedurally, independent of the seed), sequence bookkeeping, and a deformation model.
Frames are computed on demand (``frames(ids)``), so a full-size dataset can be streamed chunk by
chunk. Every deformation is a continuous function of the rest-pose position, so
``evaluate(frame_ids, face_ids, bary)`` gives the deformed position of any template surface point
``sum(bary * V_template[F[face]])`` (arbitrary-resolution ground truth, agreeing with ``frames`` at
the vertices).

Datasets: ``synth_face`` (see :mod:`.face`) and ``synth_body`` (see :mod:`.body`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from data_pipelines.errors import UserError

GENERATOR_VERSION = "5"  # 3: no duplicate frames (non-palindromic motions, stance drift); 4: no folded body faces (wider skin blend); 5: synth_face lips roll inward, flared saddle neck
NAMES = ("synth_face", "synth_body")
SIZES = ("tiny", "small", "full")


@dataclass
class SyntheticDataset:
    """A procedural dataset: template, sequences and an on-demand frame generator.

    ``frame_sequence[i]`` / ``frame_index[i]`` give, for frame id ``i``, its sequence (index into
    ``sequence_names``) and its position inside that sequence. Frame ids are ordered by sequence,
    then by time.
    """

    name: str
    template_V: np.ndarray
    F: np.ndarray
    labels: np.ndarray | None
    part_names: list[str]
    sequence_names: list[str]
    frame_sequence: np.ndarray
    frame_index: np.ndarray
    params: dict
    model: Any = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(len(self.frame_sequence))

    @property
    def n_frames(self) -> int:
        return len(self)

    def _frame_ids(self, ids) -> np.ndarray:
        ids = np.arange(len(self), dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= len(self)):
            raise UserError(f"{self.name}: frame id outside 0..{len(self) - 1}")
        return ids

    def frames(self, ids=None) -> np.ndarray:
        """Deformed template vertices of the given frame ids → (n, V, 3) float32, metres."""
        ids = self._frame_ids(ids)
        out = np.empty((len(ids), len(self.template_V), 3), dtype=np.float32)
        for k, i in enumerate(ids):
            out[k] = self.model.deform_vertices(int(i))
        return out

    def surface_points(self, face_ids, bary) -> np.ndarray:
        """Template (rest) positions of surface points given by face id + barycentric weights."""
        face_ids = np.asarray(face_ids, dtype=np.int64).reshape(-1)
        bary = np.asarray(bary, dtype=np.float64).reshape(-1, 3)
        if len(face_ids) != len(bary):
            raise UserError(f"{self.name}: face_ids ({len(face_ids)}) and bary ({len(bary)}) differ in length")
        if face_ids.size and (face_ids.min() < 0 or face_ids.max() >= len(self.F)):
            raise UserError(f"{self.name}: face id outside 0..{len(self.F) - 1}")
        tri = self.template_V[self.F[face_ids]]  # (Q,3,3)
        return np.einsum("qk,qkd->qd", bary, tri)

    def evaluate(self, frame_ids, face_ids, bary) -> np.ndarray:
        """Continuous ground truth: deformed positions of template surface points → (n, Q, 3) float64.

        A query is the rest-pose point ``sum_k bary[q,k] * V_template[F[face_ids[q], k]]``; the same
        deformation function as :meth:`frames` is applied to it (so a one-hot ``bary`` reproduces
        the vertex value).
        """
        ids = self._frame_ids(frame_ids)
        face_ids = np.asarray(face_ids, dtype=np.int64).reshape(-1)
        P = self.surface_points(face_ids, bary)
        query = self.model.prepare_points(P, face_ids)
        out = np.empty((len(ids), len(P), 3), dtype=np.float64)
        for k, i in enumerate(ids):
            out[k] = self.model.deform(query, int(i))
        return out


def sequence_layout(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (sequence index, index in sequence) for consecutive sequences of given lengths."""
    lengths = np.asarray(lengths, dtype=np.int64)
    seq = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    idx = np.arange(int(lengths.sum()), dtype=np.int64) - np.repeat(starts, lengths)
    return seq, idx


def smoothstep(t):
    """C¹ ramp 0→1 on [0, 1] (clamped): 3t² − 2t³."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def rotation_matrix(rotvec) -> np.ndarray:
    """Rodrigues: rotation vector (3,) → (3, 3) matrix."""
    r = np.asarray(rotvec, dtype=np.float64)
    theta = float(np.linalg.norm(r))
    if theta < 1e-15:
        return np.eye(3)
    k = r / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit vectors (golden-angle spiral, poles along ±z), deterministic."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def check_args(name: str, size: str, seed) -> None:
    if name not in NAMES:
        raise UserError(f"dataset.name: unknown synthetic dataset {name!r} (use one of {', '.join(NAMES)})")
    if size not in SIZES:
        raise UserError(f"dataset.size: unknown size {size!r} (use one of {', '.join(SIZES)})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserError(f"dataset.seed: must be a non-negative integer, got {seed!r}")


def check_parts(name: str, parts: int | None) -> int | None:
    """``dataset.parts`` for dataset ``name``: the face's parts are its 3 components (None or 3), the
    body has 6 (default) or 10; anything else is one UserError naming the key."""
    if name == "synth_face":
        if parts not in (None, 3):
            raise UserError(f"dataset.parts: synth_face parts are its 3 components; got {parts!r} (use null)")
        return parts
    if parts is None:
        return 6
    if parts not in (6, 10):
        raise UserError(f"dataset.parts: synth_body supports 6 or 10 parts, got {parts!r}")
    return parts


def generate(name: str, size: str, seed: int, parts: int | None = None) -> SyntheticDataset:
    """Build the procedural dataset ``name`` (synth_face | synth_body) at ``size`` from ``seed``.

    ``parts`` (body only): 6 (head, torso, arms, legs; default) or 10 (+ hands and feet). For the
    face, parts are the connected components and ``parts`` must be None (or 3).
    """
    check_args(name, size, seed)
    parts = check_parts(name, parts)
    if name == "synth_face":
        from data_pipelines.synthetic.face import make_face

        return make_face(size, int(seed))
    from data_pipelines.synthetic.body import make_body

    return make_body(size, int(seed), int(parts))


__all__ = ["SyntheticDataset", "generate", "GENERATOR_VERSION", "NAMES", "SIZES"]
