"""Ranges of the numeric run settings (``train.*``, ``eval.*``, ``task.*``, ``seed``).

Hydra composes ``train.epochs=0`` or ``train.lr=-1`` without complaint; a run with them would
train nothing (and publish an untrained model as a finished result) or nonsense. Each value
here is checked by ``benchmarks.train`` and ``benchmarks.evaluate`` before anything is written,
and by the command-line check (``data_pipelines.cli.check_overrides``) for every value of a
``-m`` sweep before its first job starts: one ``error:`` line naming the key.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from data_pipelines.errors import UserError

# key → (integer?, lowest allowed, lowest excluded?, highest allowed or None, null allowed?)
SETTINGS: Mapping[str, tuple[bool, float, bool, float | None, bool]] = {
    "seed": (True, 0, False, 2**32 - 1, False),          # numpy seeds lie in [0, 2^32)
    "train.epochs": (True, 1, False, None, False),
    "train.batch_size": (True, 1, False, None, False),
    "train.lr": (False, 0, True, None, False),
    "train.lr_decay": (False, 0, True, 1, False),
    "train.lr_min": (False, 0, False, 1, False),
    "train.weight_decay": (False, 0, False, None, False),
    "train.laplacian_weight": (False, 0, False, None, False),
    "train.seed_workers": (True, 1, False, None, False),
    "train.threads": (True, 1, False, None, True),
    "train.steps_per_epoch": (True, 1, False, None, True),
    "train.max_steps": (True, 1, False, None, True),
    "train.stop_after_epoch": (True, 1, False, None, True),
    "eval.batch_size": (True, 1, False, None, False),
    "eval.timing_repeats": (True, 1, False, None, False),
    "eval.timing_warmup": (True, 0, False, None, False),
    "eval.sr_repeats": (True, 1, False, None, False),
    "eval.dense_levels": (True, 0, False, None, False),
    "eval.dense_max_meshes": (True, 1, False, None, True),     # null: every test mesh
    "eval.converged.window": (False, 0, True, 1, False),
    "eval.converged.min_rel_improvement": (False, 0, False, None, False),
    "task.points": (True, 1, False, None, False),
    "task.noise": (False, 0, False, None, True),
}
# lists whose every entry has the range of the key on the right
LIST_SETTINGS = {"seeds": "seed", "eval.sr_points": "task.points"}


def _rule(key: str) -> str:
    integer, low, open_low, high, nullable = SETTINGS[key]
    kind = "an integer" if integer else "a number"
    show = (lambda v: str(int(v))) if integer else (lambda v: f"{v:g}")
    low_s = f"{'>' if open_low else '≥'} {show(low)}"
    span = f"{low_s} and ≤ {show(high)}" if high is not None else low_s
    return f"{kind} {span}" + (" (or null)" if nullable else "")


def check_setting(key: str, value: Any) -> None:
    """``UserError`` when ``value`` lies outside the range of ``key`` (keys not listed: no check)."""
    if key in LIST_SETTINGS:
        if value is None:
            return
        values = list(value) if isinstance(value, (list, tuple)) else [value]
        for v in values:
            try:
                check_setting(LIST_SETTINGS[key], v)
            except UserError:
                raise UserError(f"{key}={_show(value)}: every entry must be {_rule(LIST_SETTINGS[key])}") from None
        if key == "seeds" and len({repr(v) for v in values}) < len(values):
            raise UserError(f"seeds={_show(value)}: a seed given twice would train into one folder twice")
        return
    if key not in SETTINGS:
        return
    integer, low, open_low, high, nullable = SETTINGS[key]
    if value is None and nullable:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ok and integer:
        ok = isinstance(value, int)
    if ok:
        ok = math.isfinite(value) and (value > low if open_low else value >= low) and (high is None or value <= high)
    if not ok:
        raise UserError(f"{key}={_show(value)}: must be {_rule(key)}")


def check_settings(cfg) -> None:
    """Every listed key of the composed config ``cfg`` that it holds."""
    from omegaconf import OmegaConf

    for key in (*SETTINGS, *LIST_SETTINGS):
        try:
            value = OmegaConf.select(cfg, key, throw_on_missing=False, default="__absent__")
        except Exception:
            continue
        if isinstance(value, str) and value == "__absent__":
            continue
        if OmegaConf.is_config(value):
            value = OmegaConf.to_container(value, resolve=True)
        check_setting(key, value)


def _show(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_show(v) for v in value) + "]"
    return str(value).lower() if isinstance(value, bool) else str(value)
