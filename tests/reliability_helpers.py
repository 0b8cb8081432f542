"""Helpers for the reliability tests (determinism, resume, bad inputs, numerical safety).

``face_run_data()``: a small COMA-like ``RunData`` (3 closed parts, ~540 vertices, the methods'
``face_like`` template with its real hierarchy) whose meshes are smooth expression-like
deformations, so every real method can be trained on the ``test`` profile in about a second.
``write_run_inputs(root)`` writes the same data as the three on-disk inputs of a run
(prepared dataset, sphere map, hierarchy) under ``<root>/{prepared,sphere,hierarchy}/<name>-tiny``,
i.e. ``paths.data=<root>`` for a subprocess ``python -m benchmarks.train``.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.rundata import RunData
from methods_fixtures import deform, face_like, hierarchy

NAME = "synth_face"


@lru_cache(maxsize=None)
def _arrays(n_train: int = 64, n_val: int = 8, n_test: int = 16, seed: int = 0):
    V, F, part, S = face_like()
    rng = np.random.default_rng(seed)
    t = rng.uniform(-1, 1, n_train + n_val + n_test)
    X = np.stack([deform(V, part, ti) for ti in t]).astype(np.float32)
    tr = X[:n_train]
    mean, std = tr.mean(0), tr.std(0)
    std = np.where(std < 1e-4, 1.0, std).astype(np.float32)   # rigid eyes: tiny std → 1 (as prepare does for 0)
    splits = {"train": tr, "val": X[n_train:n_train + n_val], "test": X[n_train + n_val:]}
    return V, F, part, S, splits, mean.astype(np.float32), std


def face_run_data(**kw) -> RunData:
    V, F, part, S, splits, mean, std = _arrays(**kw)
    from data_pipelines.spherical import theta_phi

    return RunData(name=NAME, template_V=V, F=F, splits=dict(splits), mean=mean, std=std, part=part,
                   sphere=S, theta_phi=theta_phi(S), hierarchy=hierarchy(), nominal_vertices=5023,
                   synthetic=False)


def write_run_inputs(root: Path, size: str = "tiny") -> dict[str, Path]:
    """Prepared dataset + sphere map + hierarchy of ``face_run_data()`` in the documented formats."""
    from data_pipelines.hierarchy import save_hierarchy
    from data_pipelines.mesh_io import save_json, save_npy, sha256_file, write_ply
    from data_pipelines.prepared import FORMAT_VERSION, save_npz_deterministic
    from data_pipelines.spherical import theta_phi

    V, F, part, S, splits, mean, std = _arrays()
    prep = root / "prepared" / f"{NAME}-{size}"
    prep.mkdir(parents=True, exist_ok=True)
    for s, a in splits.items():
        save_npy(prep / f"{s}.npy", a)
    write_ply(prep / "template.ply", V, F)
    save_npz_deterministic(prep / "stats.npz", mean=mean, std=std)
    files = {p.name: sha256_file(p) for p in sorted(prep.iterdir())}
    save_json(prep / "manifest.json", {
        "format_version": FORMAT_VERSION, "name": NAME, "size": size, "kind": "face", "source": "fixture",
        "nominal_vertices": 5023, "vertices": int(len(V)), "faces": int(len(F)), "labelled": False,
        "sizes": {s: int(len(a)) for s, a in splits.items()}, "files": files})
    sph = root / "sphere" / f"{NAME}-{size}"
    sph.mkdir(parents=True, exist_ok=True)
    save_npz_deterministic(sph / "sphere.npz", part=part.astype(np.int64), sphere=S.astype(np.float64),
                           theta_phi=theta_phi(S))
    (sph / "quality.json").write_text(json.dumps([]))
    hier = root / "hierarchy" / f"{NAME}-{size}"
    save_hierarchy(hierarchy(), hier)
    return {"prepared": prep, "sphere": sph, "hierarchy": hier}


@pytest.fixture
def one_thread():
    """Run the test with one torch thread, then restore. Tiny models gain nothing from a second
    thread, and on a loaded machine every parallel region waits for a descheduled thread (a 1-epoch
    test run measured 3.9 s with 1 thread vs 22.5 s with 2 at load 3.5 on 2 cores)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield 1
    torch.set_num_threads(before)
