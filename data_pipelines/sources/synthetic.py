"""Procedural sources: a thin wrapper around ``data_pipelines.synthetic.generate(name, size, seed)``.

Global order = the generator's frame ids (``0..N-1``); ``read`` calls ``frames(ids)``. The
generator parameters (JSON) go to the manifest so that ``dense_ground_truth`` can rebuild it.
"""
from __future__ import annotations

import numpy as np

from data_pipelines.errors import UserError
from data_pipelines.sources import MeshSource, require


def sequence_group(name: str) -> str:
    """Expression / motion of a synthetic sequence name (extrapolation split).

    Names look like ``<identity>/<expression>`` (or ``<identity>_<expression>``); the group is the
    part after the first separator, or the whole name when there is none.
    """
    for sep in ("/", ":"):
        if sep in name:
            return name.split(sep, 1)[1]
    return name


def generate(name: str, size: str, seed: int, parts: int | None = None):
    try:
        from data_pipelines import synthetic
    except ImportError as exc:  # pragma: no cover - depends on the other module landing
        raise UserError(f"dataset.source=synthetic: data_pipelines.synthetic is not available ({exc})") from None
    try:
        return synthetic.generate(name, size, seed, parts=parts)
    except UserError:
        raise
    except (KeyError, ValueError) as exc:
        raise UserError(f"dataset.name={name!r} dataset.size={size!r}: generator refused ({exc})") from None


def _generator_version():
    try:
        from data_pipelines.synthetic import GENERATOR_VERSION
    except ImportError:  # pragma: no cover
        return None
    return GENERATOR_VERSION


class SyntheticSource(MeshSource):
    dataset: object
    seed: int
    size: str
    parts: int | None

    @classmethod
    def from_config(cls, ds) -> "SyntheticSource":
        name, size, seed = str(require(ds, "name")), str(require(ds, "size")), int(require(ds, "seed"))
        parts = ds.get("parts")
        parts = None if parts is None else int(parts)
        if size not in ("tiny", "small", "full"):
            raise UserError(f"dataset.size={size!r}: unknown size (use tiny, small or full)")
        return cls.from_dataset(generate(name, size, seed, parts), ds, size=size, seed=seed, parts=parts)

    @classmethod
    def from_dataset(cls, d, ds, *, size: str, seed: int, parts: int | None = None) -> "SyntheticSource":
        sequence = np.asarray(d.frame_sequence, dtype=np.int64)
        frame = np.asarray(d.frame_index, dtype=np.int64)
        names = [str(s) for s in d.sequence_names]
        ids = [f"{names[s]}/{t:06d}" for s, t in zip(sequence.tolist(), frame.tolist())]
        labels = None if d.labels is None else np.asarray(d.labels, dtype=np.int64)
        src = cls(
            name=str(d.name), kind=str(ds.kind), template_V=np.asarray(d.template_V, dtype=np.float64),
            F=np.asarray(d.F, dtype=np.int64), ids=ids, sequence=sequence, frame=frame, sequence_names=names,
            labels=labels, part_names=[str(p) for p in (d.part_names or [])],
            groups=np.array([sequence_group(names[s]) for s in sequence.tolist()], dtype=object),
            template_note="generator rest template",
        )
        src.dataset, src.seed, src.size, src.parts = d, seed, size, parts
        return src

    def _read(self, indices: np.ndarray) -> np.ndarray:
        return self.dataset.frames(indices)

    def provenance(self) -> dict:
        return {
            "format": "synthetic",
            "generator": {
                "module": "data_pipelines.synthetic",
                "name": self.name,
                "size": self.size,
                "seed": self.seed,
                "parts": self.parts,
                "version": _generator_version(),
                "params": self.dataset.params,
            },
        }
