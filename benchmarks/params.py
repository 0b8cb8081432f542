"""Parameter counts and budget-solved widths of every method for one dataset (SPEC §4.8).

    python -m benchmarks.params dataset=synth_face dataset.size=small [params.budget=378000] [method=<your method>]

Prints a table to stderr and, as the last line of stdout, the path of a JSON file holding a list of
objects, one per method (sis, sis_local, sis_wo_fusion, lsa_small, feastnet, tdeform, bci, and the
``method=`` given on the command line where it is none of these — a user's own, held to the same budget):
``method, decoder_params, total_params, target`` (the solved-for count, in ``params.count`` units;
null where no budget applies), ``continuous``, plus ``within_tolerance``, ``count`` and ``widths``.

The template, its parts and hierarchy level sizes come from the prepared data when present
(cfg.paths.prepared / sphere / hierarchy); otherwise — counts depend only on sizes — from the
template (procedural datasets: the generator's) split into parts with ``data_pipelines.topology``
and ``data_pipelines.hierarchy.level_sizes``, with placeholder neighbourhoods (count-only context).
Output: ``<out_dir>/params.json``, by default ``<paths.runs>/<profile>/<dataset>-<size>/params/`` (the
layout of ``benchmarks/layout.py``, where the report looks); Hydra's run dir is that folder too (not
``conf/``'s ``hydra.run.dir``, a training run's folder, whose recorded config must stay the run's).
"""
from __future__ import annotations

import sys
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from benchmarks.layout import cfg_params_dir
from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import save_json
from methods import build_method

METHODS = ("sis", "sis_local", "sis_wo_fusion", "sis_wo_fusion_matched", "lsa_small", "feastnet", "tdeform", "bci")
CONF = Path(__file__).resolve().parents[1] / "conf"


def _template(cfg: DictConfig):
    """(V, F, labels, part names) of the dataset's template: prepared data, else the procedural generator."""
    prep = Path(str(cfg.paths.prepared))
    if (prep / "manifest.json").is_file():
        from data_pipelines.prepared import load_prepared
        ds = load_prepared(prep)
        return (np.asarray(ds.template_V), np.asarray(ds.F), getattr(ds, "labels", None),
                (getattr(ds, "manifest", {}) or {}).get("part_names"))
    if str(cfg.dataset.get("source", "")) == "synthetic":
        from data_pipelines.synthetic import generate
        parts = cfg.dataset.get("parts")
        ds = generate(str(cfg.dataset.name), str(cfg.dataset.size), int(cfg.dataset.get("seed", 0)),
                      **({"parts": int(parts)} if parts else {}))
        return ds.template_V, ds.F, ds.labels, ds.part_names
    from benchmarks.rundata import dataset_override

    raise UserError(f"{prep}: prepared dataset not found (cfg.paths.prepared); build it with "
                    f"`python -m data_pipelines.prepare {dataset_override(cfg)} "
                    f"dataset.size={cfg.dataset.size}`")


def counting_context(V, F, labels=None, name: str = "template", family: str | None = None):
    """A ``TemplateContext`` with the real sizes (template, parts, level sizes) and placeholder
    sphere/neighbourhoods/D/U — parameter counts depend on sizes only."""
    from data_pipelines.hierarchy import level_sizes
    from data_pipelines.topology import split_parts
    from methods.context import TemplateContext

    parts = split_parts(V, F, labels)
    part = np.full(len(V), -1, dtype=np.int64)
    for i, p in enumerate(parts):
        part[np.asarray(p.vertices)] = i
    if (part < 0).any():
        raise UserError("template: some vertices belong to no part")
    return TemplateContext.from_sizes(len(V), [len(p.vertices) for p in parts], level_sizes(len(V)),
                                      name, family, V=V, F=F, part=part)


def build_context(cfg: DictConfig):
    from methods.context import TemplateContext

    family = cfg.dataset.get("kind")
    dirs = [Path(str(cfg.paths[k])) for k in ("prepared", "sphere", "hierarchy")]
    if all(d.is_dir() and any(d.iterdir()) for d in dirs):
        ctx = TemplateContext.from_config(cfg)
        if family:
            ctx.family = str(family)
        return ctx
    V, F, labels, names = _template(cfg)
    ctx = counting_context(V, F, labels, str(cfg.dataset.name), family)
    ctx.part_names = list(names or []) or None   # reference_sr_layout ignores a list of another length
    return ctx


def method_config(cfg: DictConfig, method: str) -> DictConfig:
    """cfg with ``method`` replaced by conf/method/<method>.yaml (interpolations resolve against cfg);
    a method of none of those (a user's, ``method=<name>`` on the command line): cfg as composed."""
    if method not in METHODS and str(cfg.method.get("name", "")) == method:
        return cfg
    path = CONF / "method" / f"{method}.yaml"
    if not path.is_file():
        raise UserError(f"method: unknown method {method!r} (no {path.relative_to(CONF.parent)})")
    merged = OmegaConf.merge(OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "method"]),
                             {"method": OmegaConf.load(path)})
    return merged


def count_methods(cfg: DictConfig, ctx, methods=METHODS) -> list[dict]:
    from methods.budget import TOLERANCE

    kind = str(cfg.params.get("count", "decoder"))
    rows = []
    for name in methods:
        mcfg = method_config(cfg, name)
        model = build_method(mcfg.method, ctx, OmegaConf.select(mcfg, "params.min_channels", default=None))
        dec, tot = int(model.decoder_parameters()), int(model.total_parameters())
        target = getattr(model, "budget_target", None)
        if target is not None and kind == "total":
            target = target + (tot - dec)      # report the target in params.count units
        if name not in METHODS and target is None and (dec or tot):
            from benchmarks.evaluate import budget_labels

            target = budget_labels(cfg)["budget_target"]   # a user's method: the budget it should meet
        counted = dec if kind == "decoder" else tot
        widths = {k: getattr(model, k) for k in ("depths", "widths", "channels", "depth", "width", "fusion",
                                                 "base") if hasattr(model, k)}
        rows.append({
            "method": name, "decoder_params": dec, "total_params": tot,
            "target": None if target is None else int(target),
            "continuous": bool(getattr(model, "continuous", False)),
            "count": kind,
            "within_tolerance": None if target is None else bool(abs(counted - target) <= TOLERANCE * target),
            "widths": widths,
        })
    return rows


def table(rows: list[dict]) -> str:
    head = f"{'method':<15}{'decoder':>10}{'total':>11}{'target':>10}{'Δ %':>8}  cont  widths"
    out = [head, "-" * len(head)]
    for r in rows:
        t = r["target"]
        c = r["decoder_params"] if r["count"] == "decoder" else r["total_params"]
        d = "" if t is None else f"{100 * (c - t) / t:+.2f}"
        w = ", ".join(f"{k}={v}" for k, v in r["widths"].items())
        out.append(f"{r['method']:<15}{r['decoder_params']:>10,}{r['total_params']:>11,}"
                   f"{'' if t is None else f'{t:,}':>10}{d:>8}  {'✓' if r['continuous'] else '✗':<4}  {w}")
    return "\n".join(out)


def run(cfg: DictConfig) -> Path:
    ctx = build_context(cfg)
    own = str(cfg.method.get("name", "")) if "method" in cfg else ""
    # method=<a user's method> on the command line: counted too, beside the built-in ones
    rows = count_methods(cfg, ctx, METHODS + ((own,) if own and own not in METHODS else ()))
    out_dir = Path(str(cfg.out_dir)) if cfg.get("out_dir") else cfg_params_dir(cfg)
    path = out_dir / "params.json"
    save_json(path, rows)
    src = "count-only context" if getattr(ctx, "counting_only", False) else "prepared data"
    print(f"{cfg.dataset.name}-{cfg.dataset.size}: V={ctx.n_vertices}, parts={ctx.part_sizes}, "
          f"levels={ctx.level_sizes} ({src}); count={cfg.params.get('count', 'decoder')}", file=sys.stderr)
    print(table(rows), file=sys.stderr)
    return path


#: Hydra's run dir for this app unless the user names one: the params folder, never a training run's.
PARAMS_RUN_DIR = "hydra.run.dir=${paths.runs}/${profile_name}/${dataset.name}-${dataset.size}/params"


def with_params_run_dir(argv: list[str]) -> list[str]:
    """``argv`` plus ``PARAMS_RUN_DIR`` unless it sets ``hydra.run.dir`` itself."""
    if any(a.lstrip("+~").startswith("hydra.run.dir=") for a in argv):
        return list(argv)
    # beside the other overrides (argparse reads Hydra's positional overrides as one run of args)
    at = next((i for i, a in enumerate(argv) if "=" in a and not a.startswith("-")), len(argv))
    return list(argv[:at]) + [PARAMS_RUN_DIR] + list(argv[at:])


@hydra.main(config_path="../conf", config_name="config", version_base=None)
@report_user_errors
def _hydra_main(cfg: DictConfig) -> None:
    print(run(cfg))


def main() -> None:
    check_overrides("config")
    sys.argv = [sys.argv[0]] + with_params_run_dir(sys.argv[1:])
    _hydra_main()


if __name__ == "__main__":
    main()
