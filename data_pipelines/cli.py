"""What every Hydra entry point does before Hydra runs: check the command line's overrides.

Hydra answers a mistyped key (``dataset.roots=…``, ``train.epoch=1``) with a stack of lines that
ends in advice to *add* the key with ``+`` — the wrong fix for a typo. ``check_overrides`` composes
the config once with the same overrides and, where one of them names no key or no option, prints
one line naming it with the closest existing names and exits 2, like every other bad input. Anything
else (Hydra's own flags and ``hydra.*`` overrides, sweeps, other composition errors) is left to Hydra
unchanged.
"""
from __future__ import annotations

import difflib
import re
import sys
from pathlib import Path
from typing import Sequence

from data_pipelines.errors import UserError

CONF = Path(__file__).resolve().parents[1] / "conf"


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
    if any(a.startswith("-") for a in args):          # --multirun, --cfg, --help, -c …: Hydra's own modes
        return
    overrides = [a for a in args if not a.lstrip("+~").startswith("hydra")]
    from hydra.errors import ConfigCompositionException, MissingConfigException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    try:
        _compose(config_name, overrides, config_dir)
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


def _compose(config_name: str, overrides: Sequence[str], config_dir: Path):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(config_dir), version_base=None):
        return compose(config_name, overrides=list(overrides))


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
