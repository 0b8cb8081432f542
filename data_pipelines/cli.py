"""What every Hydra entry point does before Hydra runs: check the command line's overrides.

Hydra answers a mistyped key (``dataset.roots=…``, ``train.epoch=1``) with a stack of lines that
ends in advice to *add* the key with ``+`` — the wrong fix for a typo. ``check_overrides`` composes
the config once with the same overrides and, where one of them names no key or no option, prints
one line naming it with the closest existing names and exits 2, like every other bad input — the
``hydra.*`` keys and groups (``hydra/launcher=slurmm``, ``hydra.launcher.partitio=…``) and the single
values of a ``-m`` sweep included. Anything else (Hydra's other flags such as ``--cfg``, the swept
values themselves, other composition errors) is left to Hydra unchanged.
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


def check_overrides(config_name: str, argv: Sequence[str] | None = None, config_dir: Path = CONF) -> None:
    """Exit 2 with ``error: <override>: …`` when an override of ``argv`` (default ``sys.argv[1:]``)
    names a key or a config-group option that ``config_name`` does not have."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        override_error(config_name, args, config_dir)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def override_error(config_name: str, args: Sequence[str], config_dir: Path = CONF) -> None:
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

    try:   # a sweep (a=1,2 / range(…)) is the sweeper's to expand: only the single values are checked here
        parsed = OverridesParser.create().parse_overrides(list(args))
    except Exception:
        return
    overrides = [a for a, o in zip(args, parsed) if not o.is_sweep_override()]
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
            return
        near = difflib.get_close_matches(name, options, n=3, cutoff=0.5)
        hint = f"did you mean {' or '.join(near)}? " if near else ""
        raise UserError(f"{arg}: no {group} config named {name!r} ({hint}available: {', '.join(options)})") from None
    except ConfigCompositionException as exc:
        m = re.match(r"Could not override '([^']+)'", str(exc))
        if m is None or not isinstance(exc.__cause__, (ConfigKeyError, ConfigAttributeError)):
            return
        key = m.group(1)
        arg = next((a for a in overrides if a.split("=", 1)[0] == key), key)
        parent, _, leaf = key.rpartition(".")
        raise UserError(f"{arg}: {key!r} is not a config key{_nearest(config_name, overrides, arg, parent, leaf, config_dir)}; "
                        "`--cfg job` prints every key (a key of your own code's needs a leading '+')") from None
    except Exception:          # anything else is Hydra's to report, as it would without this check
        return
    target = str(cfg.hydra.launcher.get("_target_", "")) if multirun and "launcher" in cfg.hydra else ""
    if target.endswith("SlurmLauncher") and shutil.which("sbatch") is None:
        # submitit would fail after Hydra has written the sweep's multirun.yaml
        raise UserError("hydra/launcher=slurm: no `sbatch` on PATH (submitit submits the jobs with it): run the sweep "
                        "on the cluster's login node, or use hydra/launcher=local_joblib or local_submitit here")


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
