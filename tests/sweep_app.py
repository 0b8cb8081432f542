"""Hydra app for the launcher tests: benchmarks.train.train on tiny in-memory data and TinyMethod.

Same config tree (conf/) and the same train() as ``python -m benchmarks.train``; only the data and
the method are swapped so a sweep runs in seconds without a prepared dataset. Its errors are
reported as the real entry point's (``report_user_errors``: a UserError is one ``error:`` line, exit 2).
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from bench_helpers import tiny_data, tiny_method  # noqa: E402
from benchmarks.train import train  # noqa: E402
from data_pipelines.errors import report_user_errors  # noqa: E402


class PlantedFailure(ValueError):
    pass


def _method_for(cfg: DictConfig):
    """TinyMethod; with ``+explode_lr=<lr>``, the job whose train.lr is that value raises a plain
    exception in its first forward (a bug in a method, not a user error)."""
    if cfg.get("explode_lr") is None or float(cfg.train.lr) != float(cfg.explode_lr):
        return tiny_method

    def build(c, data):
        model = tiny_method(c, data)

        def forward(batch):
            raise PlantedFailure("planted failure in forward")

        model.forward = forward
        return model

    return build


@hydra.main(config_path="../conf", config_name="config", version_base=None)
@report_user_errors
def main(cfg: DictConfig) -> float:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    return train(cfg, data=tiny_data(), build_method=_method_for(cfg))["l2_mm_mean"]


if __name__ == "__main__":
    main()
