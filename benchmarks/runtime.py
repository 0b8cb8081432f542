"""Run-time plumbing shared by the train and evaluate entry points.

Device selection, seeding and determinism, the config fingerprint that ties a checkpoint to the
config that produced it, and atomic checkpoint I/O.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from benchmarks import allocator
from data_pipelines.errors import UserError
from data_pipelines.sources import ORIGIN_KEYS
from data_pipelines.mesh_io import atomic_path

# Config keys that do not change what a run computes: they may differ between a run and its resume.
# (train.epochs is excluded on purpose: StepLR does not depend on the total, so raising it continues
# the same trajectory; lowering it below the completed epochs is refused in train.)
VOLATILE_KEYS = (
    "out_dir",
    "hydra",
    "eval",
    "seeds",
    "train.epochs",
    "train.device",
    "train.progress",
    "train.stop_after_epoch",
    "train.threads",
    "train.seed_workers",
    "paths",
    # where the raw data lies, not what it is: a moved download resumes its runs; the data itself is
    # checked by content (run.json "data", data_pipelines.prepare.check_source_matches)
    *(f"dataset.{k}" for k in ORIGIN_KEYS),
    "downloads",
)

# Keys added after runs were published, elided from the fingerprint while they hold the value that
# reproduces the earlier behaviour, so checkpoints written before them still resume and evaluate.
ELIDED_AT_DEFAULT = {
    "train.lr_schedule": "exponential",
    "train.lr_min": 0.0,
}


def select_device(name: str = "auto") -> torch.device:
    """``auto`` → CUDA when available, else CPU; otherwise the named device (error if unavailable)."""
    name = str(name or "auto")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"train.device={name}: CUDA is not available on this machine (use train.device=auto or cpu)")
    return dev


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (all devices) RNGs."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def set_determinism(enabled: bool = True, threads: int | None = None) -> None:
    """Deterministic kernels (``torch.use_deterministic_algorithms``) and optional thread count."""
    if threads:
        torch.set_num_threads(int(threads))
    if enabled:
        # Needed by cuBLAS for deterministic matmuls; harmless on CPU.
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True)
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True
    else:
        torch.use_deterministic_algorithms(False)


def rng_state() -> dict[str, Any]:
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _get(d: dict, dotted: str, missing: Any = None) -> Any:
    for p in dotted.split("."):
        if not isinstance(d, dict) or p not in d:
            return missing
        d = d[p]
    return d


def _drop(d: dict, dotted: str) -> None:
    parts = dotted.split(".")
    for p in parts[:-1]:
        d = d.get(p)
        if not isinstance(d, dict):
            return
    d.pop(parts[-1], None)


def config_for_fingerprint(cfg: DictConfig | dict) -> dict:
    """The resolved config minus keys that do not change results (see ``VOLATILE_KEYS``)."""
    if isinstance(cfg, DictConfig):
        d = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    else:
        d = json.loads(json.dumps(cfg, default=str))
    for key in VOLATILE_KEYS:
        _drop(d, key)
    for key, default in ELIDED_AT_DEFAULT.items():
        if _get(d, key, default) == default:
            _drop(d, key)
    return d


def fingerprint(cfg: DictConfig | dict) -> str:
    """Stable hash of ``config_for_fingerprint(cfg)``."""
    blob = json.dumps(config_for_fingerprint(cfg), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Human-readable list of differing dotted keys between two config dicts."""
    out: list[str] = []
    for k in sorted(set(a) | set(b)):
        key = f"{prefix}{k}"
        va, vb = a.get(k, "<absent>"), b.get(k, "<absent>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, key + ".")
        elif va != vb:
            out.append(f"{key}: {va!r} (checkpoint) vs {vb!r} (now)")
    return out


def ensure_writable_dir(path: str | os.PathLike, what: str = "results folder") -> Path:
    """Create ``path`` (parents too) and prove it writable with a probe file; ``UserError`` if not.

    (A permission check such as ``os.access`` is not enough: it says yes to root on read-only mounts.)
    """
    import tempfile

    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"{path}: {what} is not writable ({exc.strerror or exc}); "
                        "choose another hydra.run.dir / out_dir (or --out)") from None
    return path


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    """``torch.save`` atomically (temporary sibling + rename). Saved through a file object: given a
    path, torch names the archive's records after the (random) temporary file, so identical
    checkpoints would differ in bytes."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        torch.save(payload, fh)


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict:
    path = Path(path)
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # corrupt or foreign file
        raise UserError(f"{path}: cannot read checkpoint ({type(exc).__name__}: {exc})") from None


def environment_info(device: torch.device) -> dict[str, Any]:
    """Device, threads and library versions (written to timing.json, never to metrics.json)."""
    info: dict[str, Any] = {
        "device": str(device),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        **allocator.describe(),
    }
    if device.type == "cuda":
        info["cuda_device"] = torch.cuda.get_device_name(device)
        info["cuda"] = torch.version.cuda
    return info


# -- Hydra's run files, written only once the run folder is accepted ---------------------------
DEFERRED_SUBDIR_ENV = "SISBENCH_HYDRA_OUTPUT_SUBDIR"


def defer_hydra_output_subdir(argv: list[str]) -> list[str]:
    """Hydra writes ``<run dir>/.hydra/`` before the task function runs, i.e. before ``train`` can
    refuse a folder that holds another run — which would overwrite that run's saved config. Turn
    Hydra's writing off (``hydra.output_subdir=null``) and remember the sub-folder in the
    environment (inherited by joblib and submitit workers) for ``save_hydra_files``; a user's
    own ``hydra.output_subdir=…`` is left alone."""
    if any(a.lstrip("+~").startswith("hydra.output_subdir") for a in argv):
        return list(argv)
    os.environ[DEFERRED_SUBDIR_ENV] = ".hydra"
    argv = list(argv)
    # beside the other overrides: argparse takes Hydra's positional overrides as one run of args
    at = next((i for i, a in enumerate(argv) if "=" in a and not a.startswith("-")), len(argv))
    return argv[:at] + ["hydra.output_subdir=null"] + argv[at:]


def save_hydra_files(cfg: DictConfig, out: Path) -> None:
    """Write Hydra's ``config.yaml``, ``hydra.yaml`` and ``overrides.yaml`` into the accepted run
    folder (what Hydra would have written; atomically), when ``defer_hydra_output_subdir`` ran."""
    from hydra.core.hydra_config import HydraConfig

    subdir = os.environ.get(DEFERRED_SUBDIR_ENV)
    if not subdir or not HydraConfig.initialized():
        return
    hc = HydraConfig.get()
    if hc.output_subdir is not None:
        return
    target = Path(out) / subdir
    target.mkdir(parents=True, exist_ok=True)
    task_cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    files = {"config.yaml": task_cfg, "hydra.yaml": OmegaConf.create({"hydra": OmegaConf.to_container(hc, resolve=False)}),
             "overrides.yaml": OmegaConf.create(list(hc.overrides.task))}
    for name, node in files.items():
        with atomic_path(target / name) as tmp:
            OmegaConf.save(node, tmp)


# -- train.precision=auto: bf16 only where the device computes it natively and it measures faster --
_PRECISION_CACHE: dict[str, dict[str, Any]] = {}
_WARNED_BF16: set[str] = set()


def cpu_flags() -> set[str]:
    """The CPU feature flags of /proc/cpuinfo (empty where there is none, e.g. macOS)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    import platform

    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bf16_native(device: torch.device | str = "cpu") -> tuple[bool, str]:
    """(native, why): does ``device`` have bf16 matrix units? CUDA: ``torch.cuda.is_bf16_supported``;
    CPU: the AMX-BF16 or AVX512-BF16 flag (without them oneDNN emulates bf16, ~100× slower than fp32
    on an AVX2-only EPYC, results/perf.md)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        ok = bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
        return ok, f"CUDA {'supports' if ok else 'does not support'} bf16"
    if dev.type != "cpu":
        return False, f"device {dev.type}: bf16 support unknown"
    flags = cpu_flags()
    have = [f for f in ("amx_bf16", "avx512_bf16") if f in flags]
    if have:
        return True, f"CPU has {' and '.join(f.upper().replace('_', '-') for f in have)}"
    return False, "CPU has neither AMX-BF16 nor AVX512-BF16"


def bf16_time_ratio(device: torch.device | str = "cpu", rows: int = 2048, k: int = 256,
                    max_bf16_s: float = 2.0) -> float:
    """Median time of a bf16 ``(rows×k) @ (k×k)`` product over the fp32 one's on ``device``
    (< 1: bf16 is faster). bf16 repeats stop once ``max_bf16_s`` is spent (slow emulated bf16)."""
    import statistics
    import time

    dev = torch.device(device)
    g = torch.Generator().manual_seed(0)
    a32 = torch.randn(rows, k, generator=g).to(dev)
    b32 = torch.randn(k, k, generator=g).to(dev)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)

    def med(a, b, n, cap):
        a @ b                                   # warm-up (oneDNN / cuBLAS kernel selection)
        sync()
        times, spent = [], 0.0
        for _ in range(n):
            t0 = time.perf_counter()
            a @ b
            sync()
            times.append(time.perf_counter() - t0)
            spent += times[-1]
            if spent > cap:
                break
        return statistics.median(times)

    t32 = med(a32, b32, 5, float("inf"))
    t16 = med(a32.bfloat16(), b32.bfloat16(), 5, max_bf16_s)
    return t16 / t32


def resolve_precision(requested: str | None, device: torch.device | str = "cpu") -> dict[str, Any]:
    """``train.precision`` → what the run uses: ``{"requested", "precision", "native_bf16",
    "bf16_over_fp32_time", "reason"}`` (written to timing.json).

    ``auto`` picks bf16 only where the device computes it natively *and* a bf16 GEMM measures faster
    than fp32 there, else fp32. An explicit ``bf16`` on a device without native bf16 is honoured but
    warns once per process, with the measured slow-down. Cached per (request, device)."""
    from benchmarks.fastpath import check_precision

    req = check_precision(requested)
    dev = torch.device(device)
    key = f"{req}:{dev}"
    if key in _PRECISION_CACHE:
        return dict(_PRECISION_CACHE[key])
    out: dict[str, Any] = {"requested": req, "precision": req, "native_bf16": None, "bf16_over_fp32_time": None}
    if req == "fp32":
        out["reason"] = "train.precision=fp32"
    else:
        native, why = bf16_native(dev)
        out["native_bf16"] = native
        if req == "auto" and not native:
            out.update(precision="fp32", reason=f"auto: {why} → fp32")
        else:
            ratio = bf16_time_ratio(dev)
            out["bf16_over_fp32_time"] = ratio
            if req == "auto":
                fast = ratio < 1.0
                out.update(precision="bf16" if fast else "fp32",
                           reason=f"auto: {why}; bf16 GEMM takes {ratio:.2f}× the fp32 time → "
                                  f"{'bf16' if fast else 'fp32'}")
            else:
                out["reason"] = f"train.precision=bf16 ({why}; bf16 GEMM takes {ratio:.2f}× the fp32 time)"
                if not native and key not in _WARNED_BF16:
                    import warnings

                    _WARNED_BF16.add(key)
                    warnings.warn(f"train.precision=bf16 on {cpu_model() if dev.type == 'cpu' else dev}: {why}, "
                                  f"so bf16 is emulated — a bf16 GEMM measured {ratio:.1f}× slower than fp32 here; "
                                  "use train.precision=auto or fp32", RuntimeWarning, stacklevel=2)
    _PRECISION_CACHE[key] = out
    return dict(out)
