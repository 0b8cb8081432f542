"""Learned and non-learned mesh representation methods (one module a file).

``build_method(method_cfg, context)`` = ``hydra.utils.instantiate(method_cfg, context=context,
_recursive_=False)`` that reports an unknown ``_target_`` or a ``UserError`` raised while building
(config not matching the dataset, impossible budget) as one ``UserError`` instead of Hydra's
wrapped exception; any other error raised while building names the target, the method config key
it does not accept, or the exception and the line that raised it. ``min_channels`` (the harness passes ``params.min_channels``, e.g. the study
profile's 8) is checked on the built model's hidden widths (``methods.budget.check_min_channels``).
"""
from __future__ import annotations

import re
from pathlib import Path


def build_method(method_cfg, context, min_channels: int | None = None):
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from data_pipelines.errors import UserError

    target = method_cfg.get("_target_") if hasattr(method_cfg, "get") else None
    if not target:
        raise UserError("method: config has no _target_ (choose method=<name> from conf/method/)")
    try:
        model = instantiate(method_cfg, context=context, _recursive_=False)
    except InstantiationException as exc:
        cause = exc.__cause__
        while cause is not None and not isinstance(cause, UserError) and cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, UserError):
            raise UserError(str(cause)) from None
        if "Error locating target" in str(exc):
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"method: unknown method target {target!r} ({first})") from None
        raise UserError(_construction_error(target, method_cfg, exc.__cause__)) from None
    if min_channels is not None:
        from methods.budget import check_min_channels
        check_min_channels(model, int(min_channels))
    return model


def _construction_error(target: str, method_cfg, cause: BaseException | None) -> str:
    """One line for an exception raised inside a method's constructor (not while locating it)."""
    import traceback

    if cause is None:
        return f"method: building {target!r} failed"
    bad = re.search(r"unexpected keyword argument '([^']+)'", str(cause))
    if isinstance(cause, TypeError) and bad:
        keys = sorted(k for k in method_cfg.keys() if not str(k).startswith("_"))
        return (f"method.{bad.group(1)}: not a parameter of {target} (the method config's keys: "
                f"{', '.join(map(str, keys))}; remove it or add it to the constructor)")
    where = ""
    frames = traceback.extract_tb(cause.__traceback__)
    if frames:
        f = frames[-1]
        where = f" (raised at {Path(f.filename).name}:{f.lineno}, in {f.name})"
    return f"method: building {target!r} failed: {type(cause).__name__}: {cause}{where}"
