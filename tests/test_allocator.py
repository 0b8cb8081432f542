"""benchmarks.allocator: the glibc malloc tunables of the compute entry points (issue 12)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import allocator

REPO = Path(__file__).resolve().parents[1]
GLIBC = allocator._is_glibc()
PROBE = ("from benchmarks.allocator import reexec_tuned, describe\n"
         "reexec_tuned()\n"
         "import json, os; print(json.dumps({**describe(), 'pid': os.getpid()}))")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("GLIBC_TUNABLES", allocator.OPT_OUT_ENV)}
    env["PYTHONPATH"] = str(REPO)
    env.update(extra)
    return env


def test_tuned_env_merges_and_keeps_the_users_settings():
    if not GLIBC:
        assert allocator.tuned_env({}) is None
        return
    env = allocator.tuned_env({"GLIBC_TUNABLES": "glibc.malloc.top_pad=4096:glibc.cpu.x86_shstk=off"})
    parts = env["GLIBC_TUNABLES"].split(":")
    assert parts[:2] == ["glibc.malloc.top_pad=4096", "glibc.cpu.x86_shstk=off"]   # the user's first, kept
    assert "glibc.malloc.mmap_threshold=4294967296" in parts
    assert sum(p.startswith("glibc.malloc.top_pad=") for p in parts) == 1
    assert allocator.tuned_env(env) is None                                           # nothing left to add
    assert allocator.tuned_env({allocator.OPT_OUT_ENV: "system"}) is None


@pytest.mark.skipif(not GLIBC, reason="glibc only")
def test_entry_point_reexecutes_once_with_the_tunables_and_opt_out_is_honoured():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=_env(), check=True)
    got = json.loads(out.stdout)
    assert got["allocator"] == "tuned"
    assert set(allocator.TUNABLES) <= {kv.split("=")[0] for kv in got["glibc_tunables"].split(":")}
    off = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         env=_env(**{allocator.OPT_OUT_ENV: "system"}))
    got = json.loads(off.stdout)
    assert got["allocator"].startswith("glibc defaults") and got["glibc_tunables"] is None


@pytest.mark.skipif(not GLIBC, reason="glibc only")
@pytest.mark.parametrize("method", ["lsa_small", "sis"])
def test_training_with_and_without_the_tunables_gives_identical_metrics(tmp_path, method):
    """The tunables change where blocks live, not what is computed: `python -m benchmarks.train`
    (which re-executes itself with them) and the same run with glibc's defaults agree exactly."""
    from bench_helpers import strip_s
    from reliability_helpers import write_run_inputs

    write_run_inputs(tmp_path / "data")
    runs = {}
    for name, extra in (("tuned", {}), ("system", {allocator.OPT_OUT_ENV: "system"})):
        run = tmp_path / name
        r = subprocess.run([sys.executable, "-m", "benchmarks.train", "profile=test", f"paths.data={tmp_path / 'data'}",
                            f"method={method}", "task=reconstruction", "train.threads=1", f"hydra.run.dir={run}"],
                           cwd=tmp_path, env=_env(**extra), capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        env = json.loads((run / "timing.json").read_text())["environment"]
        assert env["allocator"] == ("tuned" if name == "tuned" else f"glibc defaults ({allocator.OPT_OUT_ENV}=system)")
        runs[name] = strip_s(json.loads((run / "metrics.json").read_text()))
    assert runs["tuned"] == runs["system"]


def test_system_env_drops_only_our_tunables():
    env = allocator.system_env({"GLIBC_TUNABLES": "glibc.cpu.x86_shstk=off:glibc.malloc.top_pad=1073741824", "A": "1"})
    assert env["GLIBC_TUNABLES"] == "glibc.cpu.x86_shstk=off" and env["A"] == "1"
    assert env[allocator.OPT_OUT_ENV] == "system"
    assert "GLIBC_TUNABLES" not in allocator.system_env({"GLIBC_TUNABLES": "glibc.malloc.top_pad=1"})
