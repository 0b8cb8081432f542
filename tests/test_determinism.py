"""Same config + seed → identical metrics.json (except timing keys ``*_s``), for every method.

One short ``test``-profile training run of each method, twice, in-process (tests/test_train.py
covers the loop itself with a stand-in method; this covers the real methods' kernels: LSA-Conv
gathers, index_add pooling, FeaStConv scatter, GroupedMLP bmm, SR sampling and point location).
"""
from __future__ import annotations

import json

import pytest

from bench_helpers import compose_cfg, strip_s
from benchmarks.train import train
from reliability_helpers import face_run_data, one_thread  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")

METHODS = {  # method → task
    "sis": "reconstruction",
    "tdeform": "reconstruction",
    "lsa_small": "reconstruction",
    "feastnet": "reconstruction",
    "sis_local": "super_resolution",
    "bci": "super_resolution",
}


@pytest.fixture(scope="module")
def data():
    return face_run_data()


def run(out, data, method, extra=()):
    cfg = compose_cfg(["profile=test", f"method={method}", f"task={METHODS[method]}", *extra], out_dir=out)
    return train(cfg, data=data)


@pytest.mark.parametrize("method", list(METHODS))
def test_same_config_and_seed_give_identical_metrics(tmp_path, data, method):
    a = run(tmp_path / "a", data, method)
    b = run(tmp_path / "b", data, method)
    ja = json.loads((tmp_path / "a" / "metrics.json").read_text())
    jb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert strip_s(ja) == strip_s(jb)
    assert strip_s(a) == strip_s(b)
    assert ja["method"] == method and ja["profile"] == "test"
    assert any(k.endswith("_s") for k in ja)          # timing keys exist and were the only ones left out
    if method != "bci":
        assert ja["epochs_trained"] == 2 and ja["steps_trained"] == 4
        # best.pt holds no times: byte for byte the same file (torch named its records after the temporary file)
        assert (tmp_path / "a/checkpoints/best.pt").read_bytes() == (tmp_path / "b/checkpoints/best.pt").read_bytes()
