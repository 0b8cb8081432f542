"""Training loop: determinism, exact resume, config guards, NaN handling, multi-seed (in-process)."""
from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from bench_helpers import TinyMethod, compose_cfg, strip_s, tiny_data, tiny_method
from benchmarks.train import TrainingDiverged, param_groups, train
from data_pipelines.errors import UserError

BASE = ["profile=test", "train.epochs=3", "train.steps_per_epoch=null"]


@pytest.fixture(scope="module")
def data():
    return tiny_data()


def run(tmp, data, extra=(), **kw):
    return train(compose_cfg(BASE + list(extra), out_dir=tmp), data=data, build_method=kw.get("build", tiny_method))


def test_run_folder_and_metrics_schema(tmp_path, data):
    m = run(tmp_path, data)
    for f in ("metrics.json", "timing.json", "run.json", "train.log", "checkpoints/last.pt", "checkpoints/best.pt"):
        assert (tmp_path / f).is_file(), f
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(m))
    for k in ("l2_mm_mean", "l2_mm_median", "l2_mm_std", "l2_mm_vertex_median", "l2_mm_vertex_std", "decoder_params",
              "total_params", "continuous", "test_set_inference_s", "train_s", "dense_l2_mm"):
        assert k in m, k
    assert len(m["l2_mm_per_mesh"]) == len(data.splits["test"])
    assert m["profile"] == "test" and m["data"] == "procedural" and m["epochs_trained"] == 3
    assert m["decoder_params"] == TinyMethod(data).decoder_parameters()
    assert m["dense_mode"] == "decoded"
    # nothing machine- or path-dependent outside *_s keys
    blob = json.dumps(strip_s(m))
    assert str(tmp_path) not in blob and "cpu" not in blob
    timing = json.loads((tmp_path / "timing.json").read_text())
    assert {"device", "threads", "torch"} <= set(timing["inference"])


def test_same_config_and_seed_gives_identical_metrics(tmp_path, data):
    a = run(tmp_path / "a", data)
    b = run(tmp_path / "b", data)
    assert strip_s(a) == strip_s(b)
    c = run(tmp_path / "c", data, ["seed=3"])
    assert c["l2_mm_mean"] != a["l2_mm_mean"]


def test_resume_after_interruption_matches_uninterrupted_run(tmp_path, data):
    full = run(tmp_path / "full", data)
    part = tmp_path / "part"
    stopped = run(part, data, ["train.stop_after_epoch=1"])
    assert stopped == {"stopped_after_epoch": 1}
    assert not (part / "metrics.json").exists()
    assert torch.load(part / "checkpoints/last.pt", weights_only=False)["epoch"] == 1
    resumed = run(part, data)          # same dir, same config: continues from last.pt
    assert resumed["epochs_trained"] == 3
    assert strip_s(resumed) == strip_s(full)
    assert "resuming from" in (part / "train.log").read_text()


def test_checkpoint_of_another_config_is_refused(tmp_path, data):
    run(tmp_path, data, ["train.stop_after_epoch=1"])
    with pytest.raises(UserError, match="different config.*train.lr"):
        run(tmp_path, data, ["train.lr=0.01"])
    # nothing was overwritten
    assert torch.load(tmp_path / "checkpoints/last.pt", weights_only=False)["epoch"] == 1


def test_finished_run_of_another_config_is_refused(tmp_path, data):
    run(tmp_path, data)
    (tmp_path / "checkpoints" / "last.pt").unlink()   # even without the checkpoint
    with pytest.raises(UserError, match="finished run of a different config.*seed"):
        run(tmp_path, data, ["seed=5"])


def test_fewer_epochs_than_checkpoint_is_refused(tmp_path, data):
    run(tmp_path, data)
    with pytest.raises(UserError, match="more than train.epochs"):
        run(tmp_path, data, ["train.epochs=2"])


def test_cosine_schedule_logs_its_rates_and_resumes_exactly(tmp_path, data):
    """train.lr_schedule=cosine: lr_min·lr + (lr − lr_min·lr)(1 + cos(π e / E)) / 2 per epoch e."""
    import math

    from benchmarks.curves import read_curve

    cos = ["train.lr_schedule=cosine", "train.lr_min=0.1"]
    full = run(tmp_path / "full", data, cos)
    lr = [v for _, v in read_curve(tmp_path / "full", "lr")]
    want = [1e-3 * (0.1 + 0.9 * (1 + math.cos(math.pi * e / 3)) / 2) for e in range(3)]
    assert lr == pytest.approx(want, rel=1e-6)
    assert full["l2_mm_mean"] != run(tmp_path / "exp", data)["l2_mm_mean"]
    run(tmp_path / "part", data, cos + ["train.stop_after_epoch=1"])
    assert strip_s(run(tmp_path / "part", data, cos)) == strip_s(full)
    # the cosine spans train.epochs: resuming with more epochs would jump mid-curve
    run(tmp_path / "short", data, cos + ["train.stop_after_epoch=1"])
    with pytest.raises(UserError, match="lr_schedule=cosine over 3 epochs; train.epochs=4"):
        run(tmp_path / "short", data, cos + ["train.epochs=4"])


@pytest.mark.parametrize("override, match", [("train.lr_schedule=step", "train.lr_schedule='step': unknown"),
                                             ("train.lr_min=1.5", "train.lr_min=1.5: must be a number ≥ 0 and ≤ 1")])
def test_bad_schedule_keys_are_refused_by_name(tmp_path, data, override, match):
    with pytest.raises(UserError, match=match):
        run(tmp_path, data, ["train.lr_schedule=cosine", override])
    assert not (tmp_path / "checkpoints" / "last.pt").exists()


def test_schedule_keys_at_their_defaults_keep_earlier_fingerprints():
    """Checkpoints written before train.lr_schedule existed still resume and evaluate."""
    from omegaconf import OmegaConf

    from benchmarks.runtime import fingerprint

    cfg = compose_cfg(BASE, out_dir="x")
    older = OmegaConf.to_container(cfg, resolve=True)
    for key in ("lr_schedule", "lr_min"):
        del older["train"][key]
    assert fingerprint(cfg) == fingerprint(older)
    assert fingerprint(compose_cfg(BASE + ["train.lr_schedule=cosine"], out_dir="x")) != fingerprint(cfg)


class NanMethod(TinyMethod):
    """Finite at its first step, NaN from its second on (a run that diverges)."""

    calls = 0

    def forward(self, batch):
        self.calls += 1
        return super().forward(batch) * (float("nan") if self.calls > 1 else 1.0)


class NanFromTheStart(TinyMethod):
    def forward(self, batch):
        return super().forward(batch) * float("nan")


def test_nan_loss_stops_with_a_clear_message_and_no_best(tmp_path, data):
    with pytest.raises(TrainingDiverged, match=r"loss is nan at epoch 1, step 2 \(train.lr="):
        run(tmp_path, data, build=lambda cfg, d: NanMethod(d))
    assert not (tmp_path / "checkpoints" / "best.pt").exists()
    assert not (tmp_path / "metrics.json").exists()


def test_nan_from_the_initial_weights_is_the_methods_error_not_the_learning_rates(tmp_path, data):
    with pytest.raises(UserError, match=r"method .*: forward\(batch\) returned NaN or Inf \(\d+ of \d+ values\) at "
                                        r"the first training step, before any update \(its initial weights; not train.lr\)"):
        run(tmp_path, data, build=lambda cfg, d: NanFromTheStart(d))
    assert not (tmp_path / "checkpoints" / "best.pt").exists() and not (tmp_path / "metrics.json").exists()
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "failed"


def test_failed_run_is_marked_and_replaced_by_another_config(tmp_path, data):
    """A diverged run says so in run.json; a retry with another config replaces it (its log stays)."""
    with pytest.raises(TrainingDiverged):
        run(tmp_path, data, build=lambda cfg, d: NanMethod(d))
    prev = json.loads((tmp_path / "run.json").read_text())
    assert prev["status"] == "failed" and "loss is nan" in prev["error"]
    m = run(tmp_path, data, ["train.lr=1e-4"])
    assert m["epochs_trained"] == 3
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "finished"
    log_text = (tmp_path / "train.log").read_text()
    assert "loss is nan" in log_text and "held a failed run of a different config" in log_text
    # a finished run of another config is still refused
    with pytest.raises(UserError, match="holds a finished run of a different config"):
        run(tmp_path, data, ["train.lr=1e-3"])


class Untrained(nn.Module):
    """BCI-like: no parameters, nothing to train."""

    continuous = False

    def forward(self, batch):
        return batch["x"]


def test_method_without_parameters_is_only_evaluated(tmp_path, data):
    m = run(tmp_path, data, build=lambda cfg, d: Untrained())
    assert m["epochs_trained"] == 0 and m["train_s"] == 0.0
    assert m["l2_mm_mean"] == pytest.approx(0.0, abs=1e-6)
    assert m["decoder_params"] == 0 and m["dense_mode"] == "upsampled"
    assert not (tmp_path / "checkpoints").exists()


def test_weight_decay_groups_exclude_named_parameters(data):
    groups = param_groups(TinyMethod(data), 5e-5)
    assert groups[0]["weight_decay"] == 5e-5 and groups[1]["weight_decay"] == 0.0
    assert len(groups[1]["params"]) == 1 and groups[1]["params"][0].shape == (data.n_vertices, 1)


def test_multi_seed_reports_mean_and_ci(tmp_path, data, caplog):
    m = run(tmp_path, data, ["seeds=[2,3]", "train.epochs=1"])
    assert m["seeds"] == [2, 3]
    a = json.loads((tmp_path / "seed2" / "metrics.json").read_text())
    b = json.loads((tmp_path / "seed3" / "metrics.json").read_text())
    assert m["l2_mm_mean"] == pytest.approx((a["l2_mm_mean"] + b["l2_mm_mean"]) / 2)
    assert m["l2_mm_mean_ci95"] > 0 and "test_set_inference_ci95_s" in m
    assert json.loads((tmp_path / "metrics.json").read_text())["seeds"] == [2, 3]
    assert m["n_test"] == a["n_test"] and isinstance(m["n_test"], int) and "n_test_ci95" not in m  # a shared count
    # one seed re-scored (as after a fix of the evaluation): the run's aggregate follows (it kept the old numbers)
    from benchmarks.evaluate import evaluate
    stale = {**m, "l2_mm_mean": 999.0}
    (tmp_path / "metrics.json").write_text(json.dumps(stale))
    seed3 = BASE + ["train.epochs=1", "seed=3"]
    evaluate(compose_cfg(seed3, out_dir=tmp_path / "seed3"), data=data, build_method=tiny_method)
    agg = json.loads((tmp_path / "metrics.json").read_text())
    assert agg["seeds"] == [2, 3] and agg["seed"] is None
    assert agg["l2_mm_mean"] == pytest.approx(m["l2_mm_mean"])
    # re-scored with other settings than the other seed: a mean over both would mean nothing, so it is left
    # as it is, with a warning saying which setting differs
    before = (tmp_path / "metrics.json").read_text()
    with caplog.at_level("WARNING"):
        e = evaluate(compose_cfg(seed3 + ["eval.dense_max_meshes=1"], out_dir=tmp_path / "seed3"),
                     data=data, build_method=tiny_method)
    assert e["dense_meshes"] == 1 != b["dense_meshes"]
    assert (tmp_path / "metrics.json").read_text() == before
    assert "not re-aggregated: seeds [2, 3] were last scored with different evaluation settings (eval.dense_max_meshes)" in caplog.text
    # a seed killed while being trained or scored (run.json `running`): its settings may not be its metrics'
    rec = json.loads((tmp_path / "seed2/run.json").read_text())
    (tmp_path / "seed2/run.json").write_text(json.dumps({**rec, "status": "running"}))
    with caplog.at_level("WARNING"):
        evaluate(compose_cfg(seed3 + ["eval.dense_max_meshes=1"], out_dir=tmp_path / "seed3"), data=data, build_method=tiny_method)
    assert "not re-aggregated: seed(s) [2] not finished" in caplog.text and (tmp_path / "metrics.json").read_text() == before
    (tmp_path / "seed2/run.json").write_text(json.dumps(rec))
    # the same through train (a finished seed re-scored): once both seeds are scored alike it re-aggregates
    run(tmp_path / "seed2", data, ["train.epochs=1", "seed=2", "eval.dense_max_meshes=1"])
    agg = json.loads((tmp_path / "metrics.json").read_text())
    assert agg["dense_meshes"] == 1 and agg["dense_l2_mm"] == pytest.approx(
        (json.loads((tmp_path / "seed2/metrics.json").read_text())["dense_l2_mm"] + e["dense_l2_mm"]) / 2)


def test_missing_prepared_data_names_the_build_command(tmp_path):
    cfg = compose_cfg(["profile=test", f"paths.data={tmp_path}/nowhere"], out_dir=tmp_path / "run")
    with pytest.raises(UserError, match=r"python -m data_pipelines.prepare dataset=synth_face dataset.size=tiny"):
        train(cfg, build_method=tiny_method)


def test_where_the_downloads_lie_is_not_part_of_a_runs_identity():
    """A moved download (dataset.root, labels, template, files; downloads.*) keeps the fingerprint,
    so its runs resume; what the data is, is checked by content (run.json 'data', the source check)."""
    from benchmarks.runtime import fingerprint

    base = ["dataset=dfaust", "profile=paper", "dataset.root=/a", "dataset.labels=/a/l.npy"]
    moved = ["dataset=dfaust", "profile=paper", "dataset.root=/b", "dataset.labels=/b/l.npy", "downloads.coma.root=/c"]
    assert fingerprint(compose_cfg(base)) == fingerprint(compose_cfg(moved))
    assert fingerprint(compose_cfg(base)) != fingerprint(compose_cfg(base + ["dataset.split=runs"]))


def test_build_hint_for_real_data_names_root_labels_and_part_names():
    """The rebuild command a refusal prints must run as printed: DFAUST's required labels and the
    part names that shaped the prepared data are in it."""
    from benchmarks.rundata import build_commands

    cmds = build_commands(compose_cfg(["dataset=dfaust", "profile=paper", "dataset.part_names=[head,torso]"]))
    assert cmds["prepare"].endswith("dataset=dfaust dataset.size=full dataset.root=<download folder> "
                                    "dataset.labels=<labels .npy> 'dataset.part_names=[head,torso]'")
    assert "part_names" not in cmds["parameterize"]       # its labels are the prepared (merged) ones
    cmds = build_commands(compose_cfg(["dataset=dfaust", "profile=paper", "dataset.root=/d", "dataset.labels=/d/l.npy"]))
    assert cmds["prepare"].endswith("dataset.root=/d dataset.labels=/d/l.npy")
    assert build_commands(compose_cfg(["dataset=coma", "profile=paper"]))["prepare"].endswith(
        "dataset.root=<download folder>")                  # COMA's labels are optional: not asked for
    # a renamed npy dataset is composed as dataset=npy dataset.name=<name> (its name is no config)
    assert build_commands(compose_cfg(["dataset=npy", "dataset.name=lab_ok", "dataset.root=/n"]))["prepare"] == (
        "python -m data_pipelines.prepare dataset=npy dataset.name=lab_ok dataset.size=small dataset.root=/n")


def test_rerunning_a_finished_run_only_re_evaluates(tmp_path, data, caplog):
    a = run(tmp_path, data)
    mtime = (tmp_path / "checkpoints" / "last.pt").stat().st_mtime_ns
    with caplog.at_level("WARNING", logger="benchmarks"):
        b = run(tmp_path, data)
    assert strip_s(a) == strip_s(b)
    assert (tmp_path / "checkpoints" / "last.pt").stat().st_mtime_ns == mtime   # no epoch retrained
    assert "finished run: re-evaluating it (same settings); metrics.json is rewritten" in caplog.text
    # more epochs than it finished: said as what happens (trained on, then evaluated)
    caplog.clear()
    with caplog.at_level("WARNING", logger="benchmarks"):
        c = run(tmp_path, data, ["train.epochs=4"])
    assert c["epochs_trained"] == 4
    assert ("finished run of 3 epochs: training it on to train.epochs=4 (from last.pt), then evaluating it "
            "(same settings)") in caplog.text and "re-evaluating" not in caplog.text


@pytest.fixture(scope="module")
def real_data():
    from data_pipelines.hierarchy import build_hierarchy

    d = tiny_data(level=2, n_train=40)
    d.hierarchy = build_hierarchy(d.template_V, d.F)
    return d


def test_real_method_resumes_exactly(tmp_path, real_data):
    ov = ["method=sis", "train.epochs=2", "eval.dense_max_meshes=4"]
    full = train(compose_cfg(BASE + ov, out_dir=tmp_path / "a"), data=real_data)
    train(compose_cfg(BASE + ov + ["train.stop_after_epoch=1"], out_dir=tmp_path / "c"), data=real_data)
    resumed = train(compose_cfg(BASE + ov, out_dir=tmp_path / "c"), data=real_data)
    assert strip_s(resumed) == strip_s(full)
    assert full["method"] == "sis" and full["continuous"] and full["dense_mode"] == "decoded"


def test_real_super_resolution_methods_share_subsets(tmp_path, real_data):
    ov = ["task=super_resolution", "train.epochs=1", "eval.dense_max_meshes=4"]
    bci = train(compose_cfg(BASE + ov + ["method=bci"], out_dir=tmp_path / "bci"), data=real_data)
    sis = train(compose_cfg(BASE + ov + ["method=sis_local"], out_dir=tmp_path / "sis"), data=real_data)
    assert bci["epochs_trained"] == 0 and bci["decoder_params"] == 0 and bci["dense_mode"] == "upsampled"
    assert sis["dense_mode"] == "decoded" and sis["points"] == bci["points"]
    assert set(sis["l2_mm_by_points"]) == {"500", "1000", "1500"}


def test_sr_inputs_are_paired_per_mesh_and_independent_of_batching(tmp_path, real_data):
    """Issue 10: every test mesh's SR inputs depend only on (seed, split, mesh, repeat, points): BCI
    scores the same per-mesh errors at any eval batch size, and the comparison with SIS local pairs."""
    from benchmarks.comparisons import compare_pair, load_run

    ov = ["task=super_resolution", "train.epochs=1", "eval.dense=false", "eval.sr_repeats=2"]
    a = train(compose_cfg(BASE + ov + ["method=bci", "eval.batch_size=16"], out_dir=tmp_path / "a"), data=real_data)
    b = train(compose_cfg(BASE + ov + ["method=bci", "eval.batch_size=3"], out_dir=tmp_path / "b"), data=real_data)
    assert a["l2_mm_per_mesh_by_points"] == b["l2_mm_per_mesh_by_points"]
    assert a["sr_inputs"] == {"draw": "per_mesh", "seed": 2, "repeats": 2, "noise_mm": 0.0}
    reps = a["l2_mm_by_points_repeats"]["500"]
    assert len(reps) == 2 and reps[0] != reps[1]                      # two different draws
    assert a["l2_mm_by_points"]["500"] == pytest.approx(sum(reps) / 2)
    assert a["l2_mm_vertex_median"] > 0 and a["l2_mm_vertex_std"] > 0   # the 2 draws at task.points, pooled
    c = train(compose_cfg(BASE + ov + ["method=bci", "seed=3"], out_dir=tmp_path / "c"), data=real_data)
    assert c["l2_mm_per_mesh_by_points"] != a["l2_mm_per_mesh_by_points"]   # another seed: other subsets
    s = train(compose_cfg(BASE + ov + ["method=sis_local"], out_dir=tmp_path / "s"), data=real_data)
    row = compare_pair(load_run(tmp_path / "s"), load_run(tmp_path / "a"), "l2_mm", "1000")
    assert row["n_meshes"] == len(real_data.splits["test"]) and row["n_subsets"] == 2
    with pytest.raises(UserError, match="seeds"):
        compare_pair(load_run(tmp_path / "s"), load_run(tmp_path / "c"), "l2_mm", "1000")


def test_learning_curves_and_converged(tmp_path, data):
    """DVCLive curves hold one row per epoch, also after a resume (replayed from the checkpoint)."""
    from benchmarks.curves import CURVES, converged, read_curve

    full = run(tmp_path / "full", data)
    rows = read_curve(tmp_path / "full")
    assert [e for e, _ in rows] == [1, 2, 3]
    assert full["converged"] == converged([v for _, v in rows])
    for name in CURVES:
        assert len(read_curve(tmp_path / "full", name)) == 3, name
    lr = [v for _, v in read_curve(tmp_path / "full", "lr")]
    assert lr[0] == pytest.approx(1e-3) and lr[1] == pytest.approx(1e-3 * 0.98)
    run(tmp_path / "part", data, ["train.stop_after_epoch=2"])
    resumed = run(tmp_path / "part", data)
    assert read_curve(tmp_path / "part") == rows and resumed["converged"] == full["converged"]
    loose = run(tmp_path / "loose", data, ["eval.converged.min_rel_improvement=10.0"])
    assert loose["converged"] is True


def test_published_runs_keep_their_learning_curves(tmp_path):
    """A run published into git (<results>/runs/<task>/<dataset>/<method>/seed<k>/metrics.json, its
    curves under <results>/curves/…) reads its curves from the published copy, so a report regenerated
    from `results/…/runs` draws the learning curves (it drew 'no curves' before)."""
    import shutil

    from benchmarks.curves import published_curve_dir, read_curve

    run_dir = tmp_path / "results" / "runs" / "reconstruction" / "synth_face" / "sis" / "seed2"
    run_dir.mkdir(parents=True)
    (run_dir / "metrics.json").write_text("{}")
    assert read_curve(run_dir) == []
    pub = tmp_path / "results" / "curves" / "reconstruction" / "synth_face" / "sis" / "seed2"
    assert published_curve_dir(run_dir) == pub
    pub.mkdir(parents=True)
    (pub / "val_l2_mm.tsv").write_text("timestamp\tstep\tval_l2_mm\n0\t1\t3.5\n0\t2\t2.5\n")
    assert read_curve(run_dir) == [(1, 3.5), (2, 2.5)]
    live = run_dir / "dvclive" / "plots" / "metrics"          # the run's own curves come first
    live.mkdir(parents=True)
    shutil.copy(pub / "val_l2_mm.tsv", live / "val_l2_mm.tsv")
    (pub / "val_l2_mm.tsv").write_text("timestamp\tstep\tval_l2_mm\n0\t1\t9.0\n")
    assert read_curve(run_dir) == [(1, 3.5), (2, 2.5)]
    assert published_curve_dir(tmp_path / "elsewhere") is None
    single = tmp_path / "results" / "runs" / "reconstruction" / "synth_face" / "lsa_small"   # seed folder in curves only
    single.mkdir(parents=True)
    (tmp_path / "results" / "curves" / "reconstruction" / "synth_face" / "lsa_small" / "seed2").mkdir(parents=True)
    shutil.copy(live / "val_l2_mm.tsv", tmp_path / "results/curves/reconstruction/synth_face/lsa_small/seed2/val_l2_mm.tsv")
    assert read_curve(single) == [(1, 3.5), (2, 2.5)]


def test_parallel_seed_workers_train_the_same_weights_as_one_thread_in_turn(tmp_path, caplog):
    """train.seed_workers=2 trains the seeds in two 1-thread processes (threads 2 // 2), then evaluates
    them here: the checkpoints and learning curves equal those of the seeds trained in turn with
    one thread, and the evaluation gives the same per-mesh errors."""
    from reliability_helpers import write_run_inputs

    write_run_inputs(tmp_path / "data")
    common = ["profile=test", f"paths.data={tmp_path / 'data'}", "method=lsa_small", "seeds=[2,3]"]
    before = torch.get_num_threads()
    caplog.set_level("INFO", logger="benchmarks")
    try:
        par = train(compose_cfg(common + ["train.threads=2", "train.seed_workers=2"], out_dir=tmp_path / "par"))
        seq = train(compose_cfg(common + ["train.threads=1"], out_dir=tmp_path / "seq"))
    finally:
        torch.set_num_threads(before)
    for s in (2, 3):
        a = torch.load(tmp_path / "par" / f"seed{s}" / "checkpoints" / "best.pt", weights_only=False)
        b = torch.load(tmp_path / "seq" / f"seed{s}" / "checkpoints" / "best.pt", weights_only=False)
        assert a["epoch"] == b["epoch"] and a["fingerprint"] == b["fingerprint"]
        for k in b["model"]:
            assert torch.equal(a["model"][k], b["model"][k]), (s, k)
        ha = torch.load(tmp_path / "par" / f"seed{s}" / "checkpoints" / "last.pt", weights_only=False)["state"]["history"]
        hb = torch.load(tmp_path / "seq" / f"seed{s}" / "checkpoints" / "last.pt", weights_only=False)["state"]["history"]
        assert [strip_s(h) for h in ha] == [strip_s(h) for h in hb]
        ma = json.loads((tmp_path / "par" / f"seed{s}" / "metrics.json").read_text())
        mb = json.loads((tmp_path / "seq" / f"seed{s}" / "metrics.json").read_text())
        assert ma["epochs_trained"] == mb["epochs_trained"] == 2
        assert ma["l2_mm_per_mesh"] == pytest.approx(mb["l2_mm_per_mesh"], rel=1e-5)
    assert "training seeds [2, 3] in 2 processes of 1 thread(s)" in caplog.text
    assert par["seeds"] == seq["seeds"] == [2, 3]
    assert par["l2_mm_mean"] == pytest.approx(seq["l2_mm_mean"], rel=1e-5)


def test_a_folder_another_process_trains_in_is_refused_and_left_alone(tmp_path, data):
    """The same run started twice at once: the second is refused (flock on the run folder), and
    the folder — the first one's — is not touched."""
    import fcntl
    import os

    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "train.log").write_text("the other process's log\n")
    fd = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)      # stands in for the other process (flock is per open file)
    try:
        with pytest.raises(UserError, match="another process is training in this folder"):
            run(tmp_path, data)
        assert [p.name for p in tmp_path.iterdir()] == ["train.log"]
    finally:
        os.close(fd)
    assert run(tmp_path, data)["epochs_trained"] == 3           # once it is free


class NoForward(nn.Module):
    """encode/decode only, as a plain nn.Module: no forward."""

    continuous = False

    def __init__(self, data):
        super().__init__()
        self.offset = nn.Parameter(torch.zeros(data.n_vertices, 3))

    def encode(self, batch):
        return batch["x"].shape[0]

    def decode(self, code, query=None):
        return self.offset.expand(code, -1, -1)


def test_a_method_without_forward_is_refused_by_name(tmp_path, data):
    with pytest.raises(UserError, match=r"method NoForward: test_train.NoForward has no forward\(batch\) .*subclass "
                                        r"methods.base.MeshMethod"):
        run(tmp_path, data, build=lambda cfg, d: NoForward(d))
    assert not (tmp_path / "metrics.json").exists()


def test_training_threads_are_recorded_and_a_resume_with_others_warns(tmp_path, data, caplog):
    """timing.json says which thread counts trained the run (parallel seeds train at 1 each, while the
    evaluating process has more); resuming with another count, which changes the numbers, warns."""
    before = torch.get_num_threads()
    try:
        run(tmp_path, data, ["train.threads=1", "train.epochs=2", "train.stop_after_epoch=1"])
        with caplog.at_level("WARNING"):
            run(tmp_path, data, ["train.threads=2", "train.epochs=2", "train.stop_after_epoch=1"])
        assert "resuming with 2 thread(s) a run whose epochs so far trained with [1]" in caplog.text
        assert json.loads((tmp_path / "timing.json").read_text())["train_threads"] == [1, 2]
    finally:
        torch.set_num_threads(before)
