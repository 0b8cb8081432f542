"""Chunked arbitrary-resolution decoding (methods/decode.py) and the dense-mesh export command."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bench_helpers import compose_cfg
from benchmarks.batches import BatchMaker
from benchmarks.evaluate import build_model
from data_pipelines.errors import UserError
from methods.decode import CHUNK_BYTES_MAX, bytes_per_query_point, chunk_length, decode_chunked, random_sphere_query
from reliability_helpers import face_run_data, one_thread  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data():
    return face_run_data()


def _model(data, method):
    task = "super_resolution" if method == "sis_local" else "reconstruction"
    cfg = compose_cfg(["profile=test", f"method={method}", f"task={task}"])
    torch.manual_seed(0)
    model, ctx = build_model(cfg, data)
    return model.eval(), ctx, BatchMaker(data, cfg, torch.device("cpu"))


def _code_and_query(data, method, n):
    model, ctx, bm = _model(data, method)
    X = np.asarray(data.splits["test"][:2])
    q = random_sphere_query(ctx, n, seed=3)
    if bm.sr:
        batch = bm.make(X, np.random.default_rng(0), 200)
        s = batch["sr"]
        np_s = type(s)(*(np.asarray(getattr(s, f).cpu()) for f in ("sample_ids", "part_offsets", "tri", "bary", "query_ids")))
        q["sr"] = bm.sampler.locate_queries(np_s, q["part"].numpy(), q["sphere"].numpy()).to_torch()
    else:
        batch = bm.make(X)
    with torch.no_grad():
        code = model.encode(batch)
    return model, code, q


@pytest.mark.parametrize("method", ["sis", "sis_local"])
def test_chunked_decode_equals_one_call(data, method):
    model, code, q = _code_and_query(data, method, 1000)
    with torch.no_grad():
        whole = decode_chunked(model, code, q, chunk=0)
        parts = decode_chunked(model, code, q, chunk=137)
    assert whole.shape == (2, 1000, 3)
    torch.testing.assert_close(parts, whole, rtol=1e-5, atol=1e-6)
    if method == "sis":     # a point's output depends on that point only: a subset gives the same rows
        with torch.no_grad():
            few = decode_chunked(model, code, {k: v[:10] for k, v in q.items()}, chunk=0)
        torch.testing.assert_close(few, whole[:, :10], rtol=1e-5, atol=1e-6)

def test_auto_chunk_follows_the_memory_limit(data):
    model, code, q = _code_and_query(data, "sis", 500)
    per = bytes_per_query_point(model, 2)
    assert per > 4 * 2 * model.decoders[0].width
    # below the speed cap the memory limit decides; above it, chunks stop growing (CHUNK_BYTES_MAX)
    assert abs(chunk_length(model, 2, memory_gib=0.02) - 2 * chunk_length(model, 2, memory_gib=0.01)) <= 1
    assert chunk_length(model, 2, memory_gib=64) == chunk_length(model, 2, memory_gib=2) == CHUNK_BYTES_MAX // per
    assert chunk_length(model, 2, memory_gib=0.01) < CHUNK_BYTES_MAX // per
    with torch.no_grad():
        tiny = decode_chunked(model, code, q, memory_gib=200 * per / 0.25 / 2**30)   # → chunks of ~200 points
        torch.testing.assert_close(tiny, decode_chunked(model, code, q, chunk=0), rtol=1e-5, atol=1e-6)


def test_decode_bad_inputs(data):
    model, code, q = _code_and_query(data, "sis", 300)
    per = bytes_per_query_point(model, 2)
    with pytest.raises(UserError, match=r"300 query points × 2 mesh\(es\) unchunked need .* above the memory limit"):
        decode_chunked(model, code, q, chunk=0, memory_gib=100 * per / 2**30)
    bad = dict(q, sphere=q["sphere"].clone())
    bad["sphere"][7, 1] = float("nan")
    with pytest.raises(UserError, match=r"query field 'sphere' has non-finite values \(1 of 300 points"):
        decode_chunked(model, code, bad)
    lsa, _, bm = _model(data, "lsa_small")
    with pytest.raises(UserError, match="method lsa_small: has no arbitrary-resolution decoding"):
        decode_chunked(lsa, lsa.encode(bm.make(np.asarray(data.splits["test"][:2]))), q)


# ------------------------------------------------------------------------ export command

def test_midpoint_subdivision_points_faces_and_orientation():
    from benchmarks.export_mesh import midpoint_subdivision
    from benchmarks.metrics import subdivision_barycentrics

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]], float)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    fid, bary, Fs = midpoint_subdivision(F, 0)
    assert (Fs == F).all() and np.allclose(bary.sum(1), 1)
    for L in (1, 2, 3):
        fid, bary, Fs = midpoint_subdivision(F, L)
        P = (bary[:, :, None] * V[F[fid]]).sum(1)
        ref_f, ref_b = subdivision_barycentrics(F, L)
        R = (ref_b[:, :, None] * V[F[ref_f]]).sum(1)
        assert len(P) == len(R) and len(Fs) == 2 * 4 ** L                  # shared edge points once
        assert np.allclose(np.sort(P.round(9), 0), np.sort(R.round(9), 0))
        assert np.allclose(P[:4], V)                                       # template vertices first
        n = np.cross(P[Fs[:, 1]] - P[Fs[:, 0]], P[Fs[:, 2]] - P[Fs[:, 0]])
        assert (n[:, 2] > 0).all() and np.allclose(np.linalg.norm(n, axis=1).sum() / 2,
                                                   0.5 + 0.5 * np.linalg.norm(np.cross(V[3] - V[1], V[2] - V[1])))


def test_export_writes_the_decoded_dense_mesh(tmp_path, data):
    from benchmarks.export_mesh import export_dense_mesh
    from benchmarks.train import train
    from data_pipelines.mesh_io import read_mesh

    ov = ["profile=test", "method=sis", "train.epochs=1", "train.steps_per_epoch=1", "eval.dense=false"]
    cfg = compose_cfg(ov, out_dir=tmp_path / "run")
    train(cfg, data=data)
    r0 = export_dense_mesh(cfg, 0, tmp_path / "l0.ply", mesh=1, data=data)
    r2 = export_dense_mesh(cfg, 2, tmp_path / "l2.ply", mesh=1, data=data, chunk=1000)
    V0, F0 = read_mesh(tmp_path / "l0.ply")
    V2, F2 = read_mesh(tmp_path / "l2.ply")
    assert len(F2) == 16 * len(data.F) == r2["faces"] and len(V2) == r2["points"] and np.isfinite(V2).all()
    assert np.allclose(V2[:len(V0)], V0, atol=1e-5)                  # level 2 keeps the template's points first
    # level 0 = the model's reconstruction of that mesh at the template vertices, in metres
    model, _, bm = _model(data, "sis")
    from benchmarks.runtime import load_checkpoint
    model.load_state_dict(load_checkpoint(tmp_path / "run" / "checkpoints" / "best.pt")["model"])
    with torch.no_grad():
        y = model(bm.make(np.asarray(data.splits["test"][[1]])))[0].double()
    ref = (y * bm.std.double() + bm.mean.double()).numpy()
    assert np.allclose(V0, ref, atol=1e-5) and len(F0) == len(data.F)
    assert 0.5 < np.abs(V2).max() / np.abs(V0).max() < 2


def test_export_bad_inputs(tmp_path, data):
    from benchmarks.export_mesh import export_dense_mesh, main
    from benchmarks.train import train

    ov = ["profile=test", "method=lsa_small", "train.epochs=1", "train.steps_per_epoch=1", "eval.dense=false"]
    cfg = compose_cfg(ov, out_dir=tmp_path / "lsa")
    train(cfg, data=data)
    with pytest.raises(UserError, match="method lsa_small: has no arbitrary-resolution decoding"):
        export_dense_mesh(cfg, 1, tmp_path / "x.ply", data=data)
    with pytest.raises(UserError, match=r"--level 9: use a subdivision level in 0\.\.6"):
        export_dense_mesh(cfg, 9, tmp_path / "x.ply", data=data)
    with pytest.raises(UserError, match=r"--out must be a \.ply file"):
        export_dense_mesh(cfg, 1, tmp_path / "x.obj", data=data)
    with pytest.raises(SystemExit) as e:
        main([str(tmp_path / "nothing"), "--level", "1", "--out", str(tmp_path / "x.ply")])
    assert e.value.code != 0 and not (tmp_path / "x.ply").exists()


def test_export_super_resolution_method(tmp_path, data):
    """sis_local: the mesh's sampled input points are encoded, the dense points located in their hulls."""
    from benchmarks.export_mesh import export_dense_mesh
    from benchmarks.train import train
    from data_pipelines.mesh_io import read_mesh

    ov = ["profile=test", "method=sis_local", "task=super_resolution", "train.epochs=1", "train.steps_per_epoch=1",
          "eval.dense=false"]
    cfg = compose_cfg(ov, out_dir=tmp_path / "run")
    train(cfg, data=data)
    r = export_dense_mesh(cfg, 1, tmp_path / "l1.ply", data=data, chunk=300)
    V, F = read_mesh(tmp_path / "l1.ply")
    assert len(F) == 4 * len(data.F) and len(V) == r["points"] and np.isfinite(V).all()
    assert np.abs(V).max() < 10 * np.abs(data.template_V).max()


def test_export_reads_a_run_of_a_method_found_through_hydra_searchpath(tmp_path):
    """A user's method config lies outside conf/ (hydra.searchpath): the exporter composes it again."""
    from omegaconf import OmegaConf

    from benchmarks.export_mesh import run_config

    (tmp_path / "conf" / "method").mkdir(parents=True)
    (tmp_path / "conf" / "method" / "mine.yaml").write_text("_target_: mypkg.Mine\nname: mine\n")
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(["method=mine", "profile=test"]), run / ".hydra" / "overrides.yaml")
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {"hydra": [f"hydra.searchpath=[file://{tmp_path / 'conf'}]"],
                                                             "task": ["method=mine", "profile=test"]}}}),
                   run / ".hydra" / "hydra.yaml")
    cfg = run_config(run)
    assert cfg.method._target_ == "mypkg.Mine" and cfg.out_dir == str(run)
