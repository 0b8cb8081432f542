"""What every Hydra entry point does before Hydra runs: check the command line's overrides.

Hydra answers a mistyped key (``dataset.roots=…``, ``train.epoch=1``) with a stack of lines that
ends in advice to *add* the key with ``+`` — the wrong fix for a typo. ``check_overrides`` composes
the config once with the same overrides and, where one of them names no key or no option, prints
one line naming it with the closest existing names and exits 2, like every other bad input — the
``hydra.*`` keys and groups (``hydra/launcher=slurmm``, ``hydra.launcher.partitio=…``), the keys
and options of a ``-m`` sweep and of a ``+experiment``'s ``sweeper.params`` included. A value that
is not a number where the config holds a number (``train.lr=abc``, ``train.lr=1e-3,abc``), or not
a boolean where it holds one, is refused the same way. Anything else (Hydra's other flags such as
``--cfg``, other composition errors) is left to Hydra unchanged.
"""
from __future__ import annotations

import difflib
import re
import shutil
import sys
from pathlib import Path
from typing import Sequence

from data_pipelines.errors import UserError

CONF = Path(__file__).resolve().parents[1] / "conf"
MODES = {"-m": "--multirun", "--multirun": "--multirun", "-r": "--run", "--run": "--run", "-c": "--cfg",
         "--cfg": "--cfg", "-i": "--info", "--info": "--info"}


def check_overrides(config_name: str, argv: Sequence[str] | None = None, config_dir: Path = CONF,
                    before_submit=None, check_value=None) -> None:
    """Exit 2 with ``error: <override>: …`` when an override of ``argv`` (default ``sys.argv[1:]``)
    names a key or a config-group option that ``config_name`` does not have. ``before_submit(cfg)``
    (raising ``UserError``) runs on the composed config of a sweep bound for SLURM, before any job is
    submitted (``benchmarks.train``: is the data there?). ``check_value(key, value)`` (raising
    ``UserError``) checks each single and each swept value's range (``benchmarks.settings``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        override_error(config_name, args, config_dir, before_submit, check_value)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def override_error(config_name: str, args: Sequence[str], config_dir: Path = CONF, before_submit=None,
                   check_value=None) -> None:
    """Raise ``UserError`` for an override naming no key / no option; return otherwise."""
    modes = sorted({MODES[a] for a in args if a in MODES})
    if len(modes) > 1:     # Hydra would raise a ValueError with its traceback
        raise UserError(f"{' and '.join(modes)}: Hydra runs one of --run, --multirun, --cfg, --info at a time "
                        "(for a sweep's config: --cfg job without -m)")
    multirun = any(a in ("-m", "--multirun") for a in args)
    args = [a for a in args if a not in ("-m", "--multirun")]
    if any(a.startswith("-") for a in args):          # --cfg, --help, -c, --info …: Hydra's own modes
        return
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(list(args))
    except Exception:
        return
    # a sweep (a=1,2 / range(…)) is composed with its first value; each of its values is checked below
    overrides = [a if not o.is_sweep_override() else _with_value(o, _sweep_values(o)[0]) for a, o in zip(args, parsed)
                 if not o.is_sweep_override() or _sweep_values(o)]
    shown = {_key(a): a for a in args}
    cfg = _checked_compose(config_name, overrides, config_dir, shown=shown)
    if cfg is None:
        return
    for o in parsed:           # every option of a swept config group exists, and takes the other overrides
        if o.is_sweep_override() and _is_group(cfg, o):
            for v in _sweep_values(o)[1:]:
                _checked_compose(config_name, [x for x in overrides if _key(x) != o.key_or_group] + [_with_value(o, v)],
                                 config_dir, where=f"with {o.key_or_group}={v}: ", shown=shown)
    sweeps = list(parsed)
    if multirun:               # a +experiment's sweeper.params: the same checks as the command line's sweeps
        given = {o.key_or_group for o in parsed}
        extra = [f"{k}={v}" for k, v in (_select(cfg, "hydra.sweeper.params") or {}).items() if str(k) not in given]
        try:
            more = OverridesParser.create().parse_overrides(extra)
        except Exception:
            more = []
        firsts = [_with_value(o, _sweep_values(o)[0]) if o.is_sweep_override() else a
                  for a, o in zip(extra, more) if not o.is_sweep_override() or _sweep_values(o)]
        if firsts and _checked_compose(config_name, overrides + firsts, config_dir, where="the experiment's sweeper.params: ",
                                       shown={_key(a): a for a in extra}) is None:
            return
        sweeps += list(more)
    groups = [_with_value(o, _sweep_values(o)[0]) if o.is_sweep_override() else a for a, o in zip(args, parsed)
              if _is_group(cfg, o) and not o.is_delete() and (not o.is_sweep_override() or _sweep_values(o))]
    _check_value_types(config_name, groups, sweeps, config_dir, check_value)
    target = str(cfg.hydra.launcher.get("_target_", "")) if multirun and "launcher" in cfg.hydra else ""
    if target.endswith("SlurmLauncher") and shutil.which("sbatch") is None:
        # submitit would fail after Hydra has written the sweep's multirun.yaml
        raise UserError("hydra/launcher=slurm: no `sbatch` on PATH (submitit submits the jobs with it): run the sweep "
                        "on the cluster's login node, or use hydra/launcher=local_joblib or local_submitit here")
    if target.endswith("SlurmLauncher") and before_submit is not None:
        before_submit(cfg)     # a missing input found here, not in every array task after queueing


def _sweep_values(o) -> list[str]:
    """The values of a choice or range sweep, as override strings ([] for an interval sweep)."""
    try:
        return list(o.sweep_string_iterator())
    except Exception:
        return []


def _with_value(o, value: str) -> str:
    return f"{'+' if o.is_add() else ''}{o.key_or_group}={value}"


def _key(arg: str) -> str:
    return arg.lstrip("+~").split("=", 1)[0]


def _select(cfg, key: str):
    from omegaconf import OmegaConf

    try:
        return OmegaConf.select(cfg, key, throw_on_missing=False)
    except Exception:
        return None


def _is_group(cfg, o) -> bool:
    """A config-group choice (``method=sis``, ``hydra/launcher=…``, ``+experiment=…``), not a value."""
    from omegaconf import DictConfig

    key = o.key_or_group
    if "/" in key:
        return True
    node = _select(cfg, key) if "." not in key else 0
    return node is None or isinstance(node, DictConfig)


def _check_value_types(config_name: str, groups: Sequence[str], overrides, config_dir: Path,
                       check_value=None) -> None:
    """A number where the config holds a number, a boolean where it holds a boolean: each single
    value and each swept value of ``overrides`` (parsed), against the defaults composed with the
    command line's config-group choices ``groups`` alone; then ``check_value(key, value)``."""
    try:
        base = _compose(config_name, groups, config_dir)
    except Exception:
        return
    for o in overrides:
        key = o.key_or_group
        if o.is_delete() or key.startswith("hydra.") or _is_group(base, o):
            continue
        default = _select(base, key)
        typed = isinstance(default, (bool, int, float))
        values = list(o.sweep_iterator()) if o.is_sweep_override() and _sweep_values(o) else (
            [] if o.is_sweep_override() else [o.value()])
        for v in values:
            if isinstance(v, str) and "${" in v:     # an interpolation, resolved later
                continue
            if typed and v is not None and isinstance(default, bool) and not isinstance(v, bool):
                raise UserError(f"{key}={v}: {key} is a boolean (true or false; its default: {str(default).lower()})")
            if typed and v is not None and not isinstance(default, bool) and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise UserError(f"{key}={v if v != '' else '(empty)'}: {key} is a number (its default: {default})")
            if check_value is not None:
                check_value(key, v)


def _checked_compose(config_name: str, overrides: Sequence[str], config_dir: Path, where: str = "",
                     shown: dict[str, str] | None = None):
    """The composed config, a ``UserError`` for an override naming no key or option, None where
    composition fails otherwise (Hydra's to report). ``shown``: key → the argument as the user typed it."""
    shown = shown or {}
    from hydra.errors import ConfigCompositionException, MissingConfigException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    try:
        cfg = _compose(config_name, overrides, config_dir)
    except MissingConfigException as exc:
        missing = str(exc.missing_cfg_file or "")
        group, _, name = missing.rpartition("/")
        arg = next((a for a in overrides if a.lstrip("+~").split("=", 1)[0] == group), f"{group}={name}")
        options = sorted(exc.options or [])
        if not group or not options:
            return None
        near = difflib.get_close_matches(name, options, n=3, cutoff=0.5)
        hint = f"did you mean {' or '.join(near)}? " if near else ""
        own = ("; a config of your own: add its folder with hydra.searchpath=[file:///path/to/conf], which "
               f"holds {group}/{name}.yaml") if not near else ""
        raise UserError(f"{where}{shown.get(_key(arg), arg)}: no {group} config named {name!r} ({hint}available: {', '.join(options)}{own})") from None
    except ConfigCompositionException as exc:
        m = re.match(r"Could not override '([^']+)'", str(exc))
        if m is None or not isinstance(exc.__cause__, (ConfigKeyError, ConfigAttributeError)):
            return None
        key = m.group(1)
        arg = next((a for a in overrides if a.split("=", 1)[0] == key), key)
        parent, _, leaf = key.rpartition(".")
        raise UserError(f"{where}{shown.get(_key(arg), arg)}: {key!r} is not a config key{_nearest(config_name, overrides, arg, parent, leaf, config_dir)}; "
                        "`--cfg job` prints every key (a key of your own code's needs a leading '+')") from None
    except Exception:          # anything else is Hydra's to report, as it would without this check
        return None
    return cfg


def _compose(config_name: str, overrides: Sequence[str], config_dir: Path):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(config_dir), version_base=None):   # with the hydra node: launcher keys too
        return compose(config_name, overrides=list(overrides), return_hydra_config=True)


def _nearest(config_name: str, overrides: Sequence[str], bad: str, parent: str, leaf: str, config_dir: Path) -> str:
    """`` (did you mean dataset.root?)`` from the keys beside the mistyped one, or ``""``."""
    from omegaconf import OmegaConf

    try:
        cfg = _compose(config_name, [a for a in overrides if a != bad], config_dir)
        node = OmegaConf.select(cfg, parent) if parent else cfg
        keys = [str(k) for k in node.keys()]
    except Exception:
        return ""
    near = difflib.get_close_matches(leaf, keys, n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(f'{parent}.{k}' if parent else k for k in near)}?)" if near else ""
