"""The one run layout that train, evaluate, params, the DVC stages and the report agree on.

    <runs>/<profile>/<dataset>-<size>/<task>/<method>/seed<k>/   one run (seed k)
    <runs>/<profile>/<dataset>-<size>/<task>/<method>/           multi-seed run (seeds=[…]): metrics.json
                                                                   aggregated over its seed<k>/ runs
    <runs>/<profile>/<dataset>-<size>/params/params.json         parameter counts (benchmarks.params)

``<runs>`` is ``paths.runs`` (default ``runs``); ``conf/config.yaml``'s ``hydra.run.dir`` is the same
path, so a standalone ``python -m benchmarks.train`` and the DVC train stage of the same config write
the same folder. The ``seed_folder`` resolver (registered on ``import benchmarks``) gives the last
component: ``seed<k>`` for one seed, nothing for a multi-seed run.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

SEED_FOLDER_RESOLVER = "seed_folder"


def seed_folder(seed: Any, seeds: Sequence[Any] | None = None) -> str:
    """``seed<k>`` for a one-seed run, ``''`` for a multi-seed run (its folder is the method folder)."""
    return "" if seeds else f"seed{int(seed)}"


def register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver(SEED_FOLDER_RESOLVER):
        OmegaConf.register_new_resolver(SEED_FOLDER_RESOLVER, seed_folder)


def group_dir(runs: str | Path, profile: str, dataset: str, size: str) -> Path:
    """``<runs>/<profile>/<dataset>-<size>``: every run and the parameter counts of one dataset."""
    return Path(runs) / str(profile) / f"{dataset}-{size}"


def method_dir(runs: str | Path, profile: str, dataset: str, size: str, task: str, method: str) -> Path:
    """The folder DVC's train stage owns: all seeds of one (profile, dataset, size, task, method)."""
    return group_dir(runs, profile, dataset, size) / str(task) / str(method)


def run_dir(runs: str | Path, profile: str, dataset: str, size: str, task: str, method: str,
            seed: Any = 2, seeds: Sequence[Any] | None = None) -> Path:
    """The run folder (``hydra.run.dir``) of one config."""
    leaf = seed_folder(seed, seeds)
    d = method_dir(runs, profile, dataset, size, task, method)
    return d / leaf if leaf else d


def params_dir(runs: str | Path, profile: str, dataset: str, size: str) -> Path:
    """Where ``benchmarks.params`` writes ``params.json`` (never a training run's folder)."""
    return group_dir(runs, profile, dataset, size) / "params"


def cfg_run_dir(cfg) -> Path:
    """``run_dir`` of a composed config (``method`` named by ``method.name``)."""
    return run_dir(cfg.paths.get("runs", "runs"), cfg.profile_name, cfg.dataset.name, cfg.dataset.size,
                   cfg.task.name, cfg.method.name, cfg.seed, cfg.get("seeds"))


def cfg_params_dir(cfg) -> Path:
    return params_dir(cfg.paths.get("runs", "runs"), cfg.profile_name, cfg.dataset.name, cfg.dataset.size)
