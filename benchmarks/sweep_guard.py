"""Hydra callback: a multirun into a folder that holds another sweep is refused before Hydra
rewrites that sweep's ``multirun.yaml`` (its record of what was swept).

Hydra's sweeper saves ``<hydra.sweep.dir>/multirun.yaml`` before any job starts; each job of a
different config is then refused by ``benchmarks.train`` (its folder holds another run), but the
old sweep's ``multirun.yaml`` would already be overwritten. ``on_multirun_start`` runs before the
sweeper: the same sweep again (same task overrides and sweeper params: e.g. resuming killed jobs)
goes on; another one — or the same overrides in another order, whose jobs Hydra would number
differently — is one ``error:`` line, exit status 2, nothing written. Registered in
``conf/config.yaml`` (``hydra.callbacks.refuse_other_sweep``).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf


def _sweep_identity(cfg: DictConfig) -> dict[str, Any]:
    def plain(node):
        return OmegaConf.to_container(node, resolve=False) if OmegaConf.is_config(node) else node

    return {"overrides": [str(o) for o in (plain(OmegaConf.select(cfg, "hydra.overrides.task")) or [])],
            "params": plain(OmegaConf.select(cfg, "hydra.sweeper.params")) or {}}


class RefuseOtherSweep(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        path = sweep_dir / "multirun.yaml"
        if not path.is_file():
            return
        try:
            prev = _sweep_identity(OmegaConf.load(path))
        except Exception:
            prev = None
        now = _sweep_identity(config)
        if prev == now:
            return
        was = "unreadable" if prev is None else " ".join(prev["overrides"]) or "no overrides"
        if prev is not None and prev["params"] == now["params"] and sorted(prev["overrides"]) == sorted(now["overrides"]):
            # Hydra numbers the jobs in override order: reordered, job k would be another config's folder
            print(f"error: {path}: holds this sweep with its overrides in another order; Hydra numbers the jobs in "
                  f"that order, so the job folders would not match: give them as recorded ({was}) or choose another "
                  "hydra.sweep.dir", file=sys.stderr)
            sys.exit(2)
        print(f"error: {path}: holds another sweep ({was}; now: {' '.join(now['overrides']) or 'no overrides'}); "
              "choose another hydra.sweep.dir or delete that folder", file=sys.stderr)
        sys.exit(2)
