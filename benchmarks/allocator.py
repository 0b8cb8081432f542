"""glibc malloc tunables for the compute entry points (issue 12: allocation was the largest share).

A training step allocates activations of tens to hundreds of MB (LSA-small at batch 64: the K-slot
gathers of the full-resolution levels, ~370 MB each). glibc serves every block above its mmap
threshold (≤ 32 MB, dynamic) with a fresh ``mmap`` and unmaps it on ``free``, so each step pays one
page fault per 4 KiB page it touches again: 6.4 M minor faults in three LSA-Conv layer steps,
more than half of their CPU time. Raising the mmap threshold (4 GiB) and the trim threshold
(64 GiB) keeps freed blocks in the heap for the next step; the top pad (1 GiB) grows the heap in
large steps. Same numbers, fewer faults. Measured on an AMD EPYC, 2 threads, batch 64: LSA-small
step 10 → 4 s, FeaStNet 15 → 6 s; 1 thread, batch 8: SIS 1.20 → 1.02 s (results/perf.md, item 11).
Cost: the process keeps its peak heap until it exits (RSS does not fall after the largest step).

The tunables are read only at process start (``GLIBC_TUNABLES``), so ``reexec_tuned`` re-executes
the interpreter once, before the heavy imports, with them set. ``SISBENCH_ALLOCATOR=system`` opts
out; non-glibc platforms are left alone. Standard library only: it runs before torch is imported.
"""
from __future__ import annotations

import os
import platform
import sys

TUNABLES = {
    "glibc.malloc.mmap_threshold": 4 << 30,
    "glibc.malloc.trim_threshold": 64 << 30,
    "glibc.malloc.top_pad": 1 << 30,
}
OPT_OUT_ENV = "SISBENCH_ALLOCATOR"      # "system": glibc's defaults


def _entries(value: str) -> list[tuple[str, str]]:
    """``GLIBC_TUNABLES`` ("name=value:name=value") → [(name, value), …]."""
    return [tuple(kv.split("=", 1)) if "=" in kv else (kv, "") for kv in value.split(":") if kv]


def _is_glibc() -> bool:
    return sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


def tuned_env(env: dict[str, str] | None = None) -> dict[str, str] | None:
    """``env`` with this project's malloc tunables merged into GLIBC_TUNABLES (settings the user
    already gave win), or None where nothing is to change (opted out, not glibc, already set)."""
    env = dict(os.environ if env is None else env)
    if env.get(OPT_OUT_ENV, "").lower() == "system" or not _is_glibc():
        return None
    given = env.get("GLIBC_TUNABLES", "")
    names = {k for k, _ in _entries(given)}
    missing = [f"{k}={v}" for k, v in TUNABLES.items() if k not in names]
    if not missing:
        return None
    env["GLIBC_TUNABLES"] = ":".join([kv for kv in given.split(":") if kv] + missing)
    return env


def system_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` for a child that must run on glibc's defaults (a memory-bounded measurement: the
    tuned heap keeps its fragments, so peak RSS no longer shows what the computation needs)."""
    env = dict(os.environ if env is None else env)
    kept = [f"{k}={v}" if v else k for k, v in _entries(env.get("GLIBC_TUNABLES", "")) if k not in TUNABLES]
    env.pop("GLIBC_TUNABLES", None)
    if kept:
        env["GLIBC_TUNABLES"] = ":".join(kept)
    env[OPT_OUT_ENV] = "system"
    return env


def reexec_tuned() -> None:
    """Re-execute this interpreter with the tunables (once: the new process finds them set).
    Call from an entry point's ``__main__`` guard before importing torch."""
    env = tuned_env()
    if env is None or not getattr(sys, "orig_argv", None):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)


def describe() -> dict[str, object]:
    """What timing.json / perf.json record about the allocator of this process."""
    value = os.environ.get("GLIBC_TUNABLES", "")
    ours = {k for k, _ in _entries(value) if k in TUNABLES}
    if not _is_glibc():
        state = "not glibc: system allocator"
    elif os.environ.get(OPT_OUT_ENV, "").lower() == "system":
        state = f"glibc defaults ({OPT_OUT_ENV}=system)"
    else:
        state = "tuned" if len(ours) == len(TUNABLES) else "glibc defaults"
    return {"allocator": state, "glibc_tunables": value or None}
