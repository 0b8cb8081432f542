"""COMA format end to end (issue 9 item 5): a small COMA tree written from a template with the real
structure (synth_face tiny: inward-rolled lips, flared saddle neck, two closed eyeballs) goes through
the real entry points — prepare → parameterize → hierarchy → train SIS and SIS local (test profile)
— and every stage produces finite results; the sphere map has 0 flipped faces on every closed part.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from bench_helpers import compose_cfg
from benchmarks.train import train
from data_pipelines import hierarchy, parameterize
from data_pipelines.prepare import prepare
from data_pipelines.prepared import load_prepared
from data_pipelines.spherical import face_dets
from data_pipelines.synthetic import generate
from test_sources import write_ply_file

pytestmark = pytest.mark.slow

SUBJECTS = ["FaceTalk_170725_00137_TA", "FaceTalk_170728_03272_TA", "FaceTalk_170731_00024_TA"]
EXPRESSIONS = ["high_smile", "mouth_open"]


@pytest.fixture
def single_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def write_coma_tree(root, frames: int = 8):
    """``<subject>/<expression>/<expression>.<6-digit>.ply`` from synth_face tiny sequences (binary PLY,
    float32, as COMA ships them); subject k = identity k, expression = its synth_face sequence."""
    ds = generate("synth_face", "tiny", 0)
    for s, subject in enumerate(SUBJECTS):
        for expr in EXPRESSIONS:
            seq = ds.sequence_names.index(f"id{s:02d}/{expr}")
            ids = np.flatnonzero(ds.frame_sequence == seq)[:frames]
            for t, X in enumerate(ds.frames(ids), start=1):
                write_ply_file(root / subject / expr / f"{expr}.{t:06d}.ply", X, ds.F)
    return ds


def test_coma_tree_end_to_end(tmp_path, single_thread):
    ds = write_coma_tree(tmp_path / "coma")
    data = tmp_path / "data"
    base = ["dataset=coma", f"dataset.root={tmp_path / 'coma'}", "profile=test", f"paths.data={data}"]
    cfg = compose_cfg(base)
    prepared = prepare(cfg)
    p = load_prepared(prepared)
    assert p.template_V.shape == ds.template_V.shape and np.array_equal(p.F, ds.F)
    template = prepared / "template.ply"
    sphere = Path(str(cfg.paths.sphere))
    parameterize.run({"mesh": str(template), "out": str(sphere), "labels": None, "part_names": None})
    quality = json.loads((sphere / "quality.json").read_text())
    assert [q["vertices"] for q in quality] == ds.params["component_vertices"]       # head + 2 eyes
    assert [q["boundary_loops"] for q in quality] == [2, 0, 0]                       # mouth + neck
    assert all(q["flips"] == 0 and q["euler"] == 2 for q in quality)
    with np.load(sphere / "sphere.npz") as z:
        for i in range(len(z["part_ids"])):
            assert (face_dets(z[f"p{i}_sphere"], z[f"p{i}_faces"]) > 0).all()         # fill faces included
    hierarchy.run(str(template), str(cfg.paths.hierarchy))
    for m, task in (("sis", "reconstruction"), ("sis_local", "super_resolution")):   # SIS local: SR only
        run_cfg = compose_cfg(base + [f"method={m}", f"task={task}"], out_dir=tmp_path / "runs" / m)
        metrics = train(run_cfg)
        assert math.isfinite(metrics["l2_mm_mean"]) and metrics["l2_mm_mean"] > 0, m
