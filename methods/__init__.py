"""Learned and non-learned mesh representation methods (one module a file).

``build_method(method_cfg, context)`` = ``hydra.utils.instantiate(method_cfg, context=context,
_recursive_=False)`` that reports an unknown ``_target_`` or a ``UserError`` raised while building
(config not matching the dataset, impossible budget) as one ``UserError`` instead of Hydra's
wrapped exception.
"""
from __future__ import annotations


def build_method(method_cfg, context):
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from data_pipelines.errors import UserError

    target = method_cfg.get("_target_") if hasattr(method_cfg, "get") else None
    if not target:
        raise UserError("method: config has no _target_ (choose method=<name> from conf/method/)")
    try:
        return instantiate(method_cfg, context=context, _recursive_=False)
    except InstantiationException as exc:
        cause = exc.__cause__
        while cause is not None and not isinstance(cause, UserError) and cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, UserError):
            raise UserError(str(cause)) from None
        if "Error locating target" in str(exc) or isinstance(cause, (ImportError, AttributeError)):
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"method: unknown method target {target!r} ({first})") from None
        raise
