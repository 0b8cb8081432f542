"""benchmarks.perf_gpu on a CPU (the dry run of issue 13's GPU measurements): the whole code path
on tiny sizes, the output layout and the refusals. No timing thresholds (SPEC: none in tests)."""
from __future__ import annotations

import json

import pytest
import torch

from benchmarks import perf_gpu
from data_pipelines.errors import UserError
from reliability_helpers import one_thread  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")
DRY = ["--device", "cpu", "--size", "tiny", "--steps", "1", "--infer-repeats", "3", "--infer-warmup", "1",
       "--gemm-repeats", "1", "--batch", "4", "--frames", "12", "--datasets", "synth_face"]


def test_dry_run_on_the_cpu_writes_the_tables(tmp_path):
    out = tmp_path / "res"
    perf_gpu.main(DRY + ["--methods", "sis,lsa_small,bci", "--out", str(out)])
    res = json.loads((out / "perf_gpu.json").read_text())
    assert res["environment"]["device"] == "cpu" and res["gemm_gflops"] > 0
    entry = res["datasets"]["synth_face"]
    sizes = entry["splits"]
    assert sizes["train"] > 0 and sizes["val"] > 0 and sizes["test"] > 0
    assert set(entry["methods"]) == {"sis", "lsa_small", "bci"}
    for m in ("sis", "lsa_small"):
        r = entry["methods"][m]
        assert "error" not in r, r.get("error")
        assert r["samples_per_s_fp32"] > 0 and r["epochs"] == 200                       # profile=paper
        assert r["steps_per_epoch"] == -(-sizes["train"] // 4)
        step = sorted(r["step_s"]["fp32"])[len(r["step_s"]["fp32"]) // 2]
        assert r["epoch_s_fp32"] == pytest.approx(r["steps_per_epoch"] * step + r["val_pass_s"])
        assert r["paper_profile_train_h_fp32"] == pytest.approx(200 * r["epoch_s_fp32"] / 3600)
        assert r["inference_batches"] == -(-sizes["test"] // r["eval_batch_size"])
        assert len(r["inference_repeats_s"]) == 3 and r["test_set_inference_s"] > 0
    bci = entry["methods"]["bci"]
    assert "samples_per_s_fp32" not in bci and bci["test_set_inference_s"] > 0
    md = (out / "perf_gpu.md").read_text()
    assert "## synth_face" in md and "| SIS | " in md and "5.357" in md          # the paper's COMA time beside ours
    from benchmarks.runtime import bf16_native

    if not bf16_native("cpu")[0]:
        assert res["precisions"] == ["fp32"] and "bf16_skipped" in res


def test_a_failing_method_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    real = perf_gpu.measure_inference

    def broken(method, *a, **k):
        if method == "sis":
            raise RuntimeError("index_add_cuda_ does not have a deterministic implementation")
        return real(method, *a, **k)

    monkeypatch.setattr(perf_gpu, "measure_inference", broken)
    out = tmp_path / "res"
    perf_gpu.main(DRY + ["--methods", "sis,bci", "--out", str(out)])
    res = json.loads((out / "perf_gpu.json").read_text())
    assert "deterministic implementation" in res["datasets"]["synth_face"]["methods"]["sis"]["error"]
    assert res["datasets"]["synth_face"]["methods"]["bci"]["test_set_inference_s"] > 0
    assert "error: RuntimeError" in (out / "perf_gpu.md").read_text()


@pytest.mark.parametrize("argv,match", [
    (["--methods", "sis,nope"], r"--methods: unknown method\(s\) nope"),
    (["--datasets", "coma_x"], r"--datasets: unknown dataset\(s\) coma_x"),
    (["--infer-repeats", "2"], r"--infer-repeats ≥ 3"),
    (["--precisions", "fp16"], r"--precisions: unknown precision 'fp16'"),
])
def test_bad_arguments_are_refused(argv, match):
    with pytest.raises(UserError, match=match):
        perf_gpu.parse_args(argv)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA present")
def test_cuda_requested_without_a_gpu_is_one_clear_error(tmp_path):
    with pytest.raises(UserError, match=r"--device cuda: no CUDA device here"):
        perf_gpu.run(perf_gpu.parse_args(["--out", str(tmp_path / "x")]))
    assert not (tmp_path / "x").exists()
