"""Run one dvc.yaml stage: params.yaml → the Hydra overrides of the stage's entry point.

    python -m benchmarks.stages.launch prepare      dataset=synth_face
    python -m benchmarks.stages.launch parameterize dataset=synth_body
    python -m benchmarks.stages.launch hierarchy    dataset=synth_body
    python -m benchmarks.stages.launch count_params dataset=synth_body   # parameter budgets
    python -m benchmarks.stages.launch train        dataset=synth_face method=sis task=reconstruction
    python -m benchmarks.stages.launch train ... --dry-run      # print the command only

How configuration reaches a stage
---------------------------------
``params.yaml`` is the composed ``conf/`` (DVC writes it when ``dvc exp run -S …`` is used with
Hydra composition on; ``dvc repro`` uses the committed one). The launcher recovers from it

* the group choices it can name: ``profile=<profile_name>``, ``variant=<variant_name>`` (the matrix item gives dataset,
  method and task; choosing those groups with ``-S`` has no effect on the matrix), and
* every other change the user made: the leaves of params.yaml that differ from a fresh
  composition of ``conf/`` with the same profile. Derived values (``${…}`` interpolations in
  ``conf/``) are recomputed by the entry point, not copied.

and calls the stage's entry point with ``<matrix groups> profile=<p> variant=<v> <changed leaves>``, where a
changed leaf is passed only to the runs whose composed config has that key (so
``-S method.fourier_scale=6.283`` reaches the SIS runs and not BCI). Every forwarded key is
printed. A params.yaml that cannot be explained this way (e.g. a derived key edited by hand) is
an error naming the keys. dvc.yaml lists the whole of params.yaml as a parameter of the train
stages and ``dataset``/``paths``/``profile_name`` for the data stages, so any change reruns them.

Run folders follow the one layout of ``benchmarks/layout.py``: the train stage of
``dataset=d method=m task=t`` owns ``<paths.runs>/<profile>/<d>-<size>/<t>/<m>/`` (a DVC output); the
run is its ``seed<k>/`` (or, for ``seeds=[…]``, the folder itself),
exactly where a standalone ``python -m benchmarks.train`` of the same config writes (the run is
moved there when it ends, see below). The run's
``metrics.json`` is then copied to ``<paths.results>/runs/<t>/<d>/<m>/metrics.json`` (a git-tracked
DVC metric; ``paths.results`` is ``results`` for the quick profile, ``results/<profile>`` otherwise).

Resume under DVC: ``dvc repro`` deletes a stage's outputs before running it and ``dvc exp run``
checks the workspace's outputs out first, so a killed run's checkpoints must not be in a DVC
output. The launcher trains in ``<paths.runs>/.inprogress/<profile>/<d>-<size>/<t>/<m>-<digest>/``,
where ``digest`` is a sha256 of the stage's dependencies as dvc.yaml lists them (code, conf, data:
their contents) and of the command; when the run ends the folder is renamed into the stage's output.
Rerunning a killed stage with the same inputs finds its folder, and ``benchmarks.train`` continues
from ``checkpoints/last.pt`` (its own config check still refuses a checkpoint of another config);
work folders of the same stage with other inputs are removed.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from benchmarks import layout
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.sources import ORIGIN_KEYS

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"
MATRIX_GROUPS = ("dataset", "method", "task")
# where one dataset's downloads are: passed only to the matrix items of the dataset params.yaml chooses
DOWNLOAD_KEYS = tuple(f"dataset.{k}" for k in (*ORIGIN_KEYS, "part_names"))
STAGES = ("prepare", "parameterize", "hierarchy", "count_params", "train")
DVC_YAML = REPO / "dvc.yaml"


# --------------------------------------------------------------------------------------------
# composition
# --------------------------------------------------------------------------------------------
def compose(overrides: Sequence[str] = (), config_dir: Path = CONF, config_name: str = "config"):
    """Compose ``conf/`` in-process (unresolved DictConfig, no ``hydra`` node)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(str(Path(config_dir).resolve()), version_base=None):
        return hydra_compose(config_name=config_name, overrides=list(overrides))


def composed_params(overrides: Sequence[str] = (), config_dir: Path = CONF) -> dict:
    """What DVC writes into params.yaml for ``dvc exp run -S <overrides>`` (resolved, plain)."""
    from omegaconf import OmegaConf

    cfg = compose(overrides, config_dir)
    OmegaConf.resolve(cfg)
    return OmegaConf.to_container(cfg)


def write_params(path: Path = REPO / "params.yaml", overrides: Sequence[str] = ()) -> Path:
    """Regenerate params.yaml exactly as DVC's Hydra composition does (same function)."""
    from dvc.utils.hydra import compose_and_dump

    compose_and_dump(Path(path), str(CONF), None, "config", str(REPO), list(overrides))
    return Path(path)


def load_params(path: Path = Path("params.yaml")) -> dict:
    if not Path(path).is_file():
        raise UserError(f"{path}: not found (run from the repository root, or regenerate it with "
                        "`python -m benchmarks.stages.launch params`)")
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a mapping")
    return data


def group_choices(params: Mapping[str, Any]) -> dict[str, str]:
    """Group choices recoverable from a composed config: profile (profile_name), variant
    (variant_name) and the
    dataset/method/task ``name`` keys, where a config file of that name exists."""
    out = {}
    prof = params.get("profile_name")
    if prof and (CONF / "profile" / f"{prof}.yaml").is_file():
        out["profile"] = str(prof)
    variant = params.get("variant_name")
    if variant and (CONF / "variant" / f"{variant}.yaml").is_file():
        out["variant"] = str(variant)
    for g in MATRIX_GROUPS:
        name = (params.get(g) or {}).get("name") if isinstance(params.get(g), Mapping) else None
        if name and (CONF / g / f"{name}.yaml").is_file():
            out[g] = str(name)
    return out


def _leaves(node, prefix: str = "") -> Iterable[tuple[str, Any, bool]]:
    """(dotted key, plain value, is_interpolation) for every leaf of an unresolved DictConfig."""
    from omegaconf import DictConfig, OmegaConf

    for key in node.keys():
        path = f"{prefix}{key}"
        if OmegaConf.is_interpolation(node, key):
            yield path, None, True
            continue
        value = node._get_node(key)
        if isinstance(value, DictConfig) and not value._is_none():
            if len(value) == 0:
                yield path, {}, False
            yield from _leaves(value, path + ".")
        elif OmegaConf.is_missing(node, key):     # a mandatory '???' (a real dataset's root): as params.yaml holds it
            yield path, "???", False
        else:
            yield path, _plain(node[key]), False


def _raw(cfg, dotted: str) -> str:
    """The unresolved value of a leaf (its ``${…}`` text for an interpolation)."""
    node = cfg
    for part in dotted.split("."):
        node = node._get_node(part)
    return str(node._value())


def _plain(value):
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value


def _get(d: Mapping, dotted: str, default=KeyError):
    cur: Any = d
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            if default is KeyError:
                raise KeyError(dotted)
            return default
        cur = cur[part]
    return cur


def _flat(d: Mapping, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def format_value(value: Any) -> str:
    """A Python value as a Hydra override value (strings quoted, so '3' stays a string)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return value if _bare_ok(value) else "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(format_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{format_value(v)}" for k, v in value.items()) + "}"
    raise UserError(f"params.yaml: cannot pass a {type(value).__name__} value as a Hydra override")


def _bare_ok(text: str) -> bool:
    """Whether Hydra's override parser reads ``text`` unquoted back as the same string."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if not text or any(c in text for c in " ,'\"\\[]{}()=:$%*?<>|&;#~"):
        return False
    try:
        return OverridesParser.create().parse_override(f"k={text}").value() == text
    except Exception:
        return False


def user_overrides(params: Mapping[str, Any]) -> tuple[dict[str, str], dict[str, Any]]:
    """(group choices, {dotted key: value} the user changed) that explain ``params``.

    Raises UserError when params.yaml differs from conf/ in ways overrides cannot explain.
    """
    from omegaconf import OmegaConf

    choices = group_choices(params)
    base = compose([f"{g}={c}" for g, c in choices.items()])
    changed: dict[str, Any] = {}
    for key, value, interp in _leaves(base):
        if interp:
            continue
        new = _get(params, key, default=_ABSENT)
        if new is _ABSENT:
            raise UserError(f"params.yaml: key '{key}' of conf/ is absent; regenerate params.yaml "
                            "(python -m benchmarks.stages.launch params) or use `dvc exp run -S`")
        if new != value:
            changed[key] = new
    flat_params = _flat(params)
    base_keys = {k for k, _, _ in _leaves(base)}
    added = {k: v for k, v in flat_params.items()
             if k not in base_keys and not any(k.startswith(b + ".") for b in base_keys)}
    changed.update(added)
    # leaves the variant sets (``${variant_settings.…}``): user-settable keys, unlike derived ones (paths)
    settable = {k for k, _, interp in _leaves(base) if interp and "variant_settings." in _raw(base, k)}

    def mismatches():
        # Check: base + changes, resolved, must be params.yaml exactly.
        if changed:
            check = compose([f"{g}={c}" for g, c in choices.items()] +
                            [f"{'++' if k in added else ''}{k}={format_value(v)}" for k, v in changed.items()])
        else:
            check = base.copy()
        OmegaConf.resolve(check)
        got = _flat(OmegaConf.to_container(check))
        return got, sorted(k for k in set(got) | set(flat_params) if got.get(k, _ABSENT) != flat_params.get(k, _ABSENT))

    got, bad = mismatches()
    # a leaf the variant sets (e.g. method.fourier_scale) that the user changed
    # (`-S method.fourier_scale=2pi`): an override of its own
    own = {k: flat_params[k] for k in bad if k in settable and k in flat_params}
    if own:
        changed.update(own)
        got, bad = mismatches()
    if bad:
        raise UserError("params.yaml is not a composition of conf/ (derived keys differ: "
                        + ", ".join(f"{k}={flat_params.get(k, '<absent>')!r} (conf/ gives {got.get(k, '<absent>')!r})"
                                    for k in bad[:6])
                        + "); regenerate it with `python -m benchmarks.stages.launch params` or `dvc exp run -S ...`")
    return choices, changed


class _Absent:
    def __repr__(self):
        return "<absent>"


_ABSENT = _Absent()


# --------------------------------------------------------------------------------------------
# stage commands
# --------------------------------------------------------------------------------------------
def item_overrides(item: Mapping[str, str], params: Mapping[str, Any]) -> tuple[list[str], Any]:
    """Overrides for one matrix item (groups + profile + the user's changed leaves it has)."""
    from omegaconf import OmegaConf

    choices, changed = user_overrides(params)
    groups = [f"{g}={item[g]}" for g in MATRIX_GROUPS if g in item]
    groups += [f"{g}={choices[g]}" for g in ("profile", "variant") if g in choices]
    ignored = [f"{g}={choices[g]}" for g in MATRIX_GROUPS if g in item and g in choices
               and choices[g] != item[g] and choices[g] != _default_choice(g)]
    if ignored:
        print(f"launch: note: params.yaml chooses {', '.join(ignored)}; the dvc.yaml matrix decides these groups")
    cfg0 = compose(groups)
    keys0 = {k for k, _, _ in _leaves(cfg0)}
    passed, skipped, elsewhere = [], [], []
    dataset = item.get("dataset", choices.get("dataset"))
    # downloads.<dataset>.<key> (several real datasets in one run) → this item's dataset.<key>
    own = {f"dataset.{k.rsplit('.', 1)[1]}": v for k, v in changed.items()
           if k.startswith(f"downloads.{dataset}.") and v is not None}
    for key, value in own.items():
        given = changed.get(key) if dataset == choices.get("dataset") else None
        if given is not None and given != value:
            raise UserError(f"params.yaml: {key}={format_value(given)} and downloads.{dataset}.{key.split('.', 1)[1]}="
                            f"{format_value(value)} name two places for dataset={dataset}; give one")
    for key, value in {**changed, **own}.items():
        if key.startswith("downloads."):
            continue                  # not a run setting: passed as the matching item's dataset.* above
        if key in DOWNLOAD_KEYS and key not in own and dataset != choices.get("dataset"):
            elsewhere.append(key)     # another dataset's downloads: never this item's
        elif key in keys0:
            passed.append(f"{key}={format_value(value)}")
        elif OmegaConf.select(cfg0, key, default=_ABSENT) is _ABSENT and not any(k.startswith(key + ".") for k in keys0) \
                and key.split(".")[0] not in MATRIX_GROUPS:
            passed.append(f"++{key}={format_value(value)}")
        else:
            skipped.append(key)
    if skipped:
        print(f"launch: not passed to this run (its config has no such key): {', '.join(skipped)}")
    if elsewhere:
        print(f"launch: not passed to dataset={item['dataset']}: {', '.join(elsewhere)} (params.yaml gives them for "
              f"dataset={choices.get('dataset')}; give another dataset's as downloads.{item['dataset']}.<key>)")
    cfg = compose(groups + passed) if passed else cfg0
    return groups + passed, cfg


def _default_choice(group: str) -> str | None:
    cfg = yaml.safe_load((CONF / "config.yaml").read_text())
    for entry in cfg.get("defaults", []):
        if isinstance(entry, dict) and group in entry:
            return entry[group]
    return None


def _item_layout(item: Mapping[str, str], cfg) -> tuple[str, str, str]:
    """(runs root, profile, size) of an item's composed config."""
    from omegaconf import OmegaConf

    return (str(OmegaConf.select(cfg, "paths.runs", default="runs")), str(cfg.profile_name), str(cfg.dataset.size))


def method_dir(item: Mapping[str, str], cfg) -> Path:
    """The train stage's DVC output: ``<runs>/<profile>/<dataset>-<size>/<task>/<method>``."""
    runs, profile, size = _item_layout(item, cfg)
    return layout.method_dir(runs, profile, item["dataset"], size, item["task"], item["method"])


def run_dir(item: Mapping[str, str], cfg) -> Path:
    """The run folder inside it (``seed<k>/``, or the folder itself for ``seeds=[…]``)."""
    runs, profile, size = _item_layout(item, cfg)
    return layout.run_dir(runs, profile, item["dataset"], size, item["task"], item["method"],
                          cfg.seed, cfg.get("seeds"))


def params_dir(item: Mapping[str, str], cfg) -> Path:
    runs, profile, size = _item_layout(item, cfg)
    return layout.params_dir(runs, profile, item["dataset"], size)


def results_dir(cfg) -> Path:
    from omegaconf import OmegaConf

    return Path(str(OmegaConf.select(cfg, "paths.results", default="results")))


def build_command(stage: str, item: Mapping[str, str], params: Mapping[str, Any]) -> tuple[list[str], Any]:
    """The entry-point command line for ``stage`` and ``item`` (and the composed item config)."""
    from omegaconf import OmegaConf

    overrides, cfg = item_overrides(item, params)
    py = [sys.executable, "-m"]
    if stage == "prepare":
        return py + ["data_pipelines.prepare", *overrides], cfg
    prepared = Path(str(OmegaConf.select(cfg, "paths.prepared")))
    template = prepared / "template.ply"
    if stage == "parameterize":
        cmd = py + ["data_pipelines.parameterize", f"mesh={template}", f"out={cfg.paths.sphere}"]
        # the main config's sphere_map picks the map (the train runs check that the built map has it)
        cmd.append(f"map_method={OmegaConf.select(cfg, 'sphere_map', default='auto')}")
        if (prepared / "labels.npy").is_file():
            cmd.append(f"labels={prepared / 'labels.npy'}")
        # part names (by label value, or by component in order of smallest vertex id)
        manifest = prepared / "manifest.json"
        names = json.loads(manifest.read_text()).get("part_names") if manifest.is_file() else None
        if names:
            cmd.append(f"part_names={format_value(list(map(str, names)))}")
        return cmd, cfg
    if stage == "hierarchy":
        return py + ["data_pipelines.hierarchy", f"mesh={template}", f"out={cfg.paths.hierarchy}"], cfg
    if stage == "count_params":
        out = params_dir(item, cfg)
        return py + ["benchmarks.params", *overrides, f"out_dir={out}", f"hydra.run.dir={out}"], cfg
    if stage == "train":
        missing = [g for g in MATRIX_GROUPS if g not in item]
        if missing:
            raise UserError(f"launch train: needs {', '.join(f'{g}=<name>' for g in missing)}")
        out = run_dir(item, cfg)
        return py + ["benchmarks.train", *overrides, f"hydra.run.dir={out}"], cfg
    raise UserError(f"launch: unknown stage {stage!r} (one of {', '.join(STAGES)})")


REQUIRED_METRICS = ("l2_mm_mean", "l2_mm_median", "l2_mm_std", "l2_mm_per_mesh", "decoder_params",
                    "total_params", "continuous", "test_set_inference_s")


def publish_metrics(item: Mapping[str, str], cfg) -> Path:
    """Check the run's metrics.json and copy it to <paths.results>/runs/<task>/<dataset>/<method>/ (git)."""
    from data_pipelines.mesh_io import atomic_dir

    src = run_dir(item, cfg) / "metrics.json"
    if not src.is_file():
        raise UserError(f"{src}: train finished without writing metrics.json")
    metrics = json.loads(src.read_text())
    required = REQUIRED_METRICS + (("l2_mm_by_points",) if item["task"] == "super_resolution" else ())
    absent = [k for k in required if k not in metrics]
    if absent:
        raise UserError(f"{src}: missing field(s) {', '.join(absent)}")
    dst = published_dir(item, cfg) / "metrics.json"
    # beside metrics.json, what the report needs to regenerate from results/ alone: a multi-seed run's
    # per-seed metrics.json and timing.json (the paired comparisons nest their bootstrap over seeds), a
    # single-seed run's timing.json (the time columns' repeats and device), and for super-resolution
    # the qualitative figure's input (test mesh 0; the first seed's for a multi-seed run, ~0.1 MB)
    seeds = [int(s) for s in metrics.get("seeds") or ()]
    extra = [Path(f"seed{s}") / name for s in seeds for name in ("metrics.json", "timing.json")] or [Path("timing.json")]
    if item["task"] == "super_resolution":
        extra.append(Path(f"seed{seeds[0]}") / "qualitative.npz" if seeds else Path("qualitative.npz"))
    # the folder is replaced whole: nothing of an earlier publication (another seed list's seed<k>/) stays
    with atomic_dir(dst.parent, overwrite=True) as tmp:
        for rel in extra:
            if (src.parent / rel).is_file():
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                (tmp / rel).write_bytes((src.parent / rel).read_bytes())
        (tmp / "metrics.json").write_bytes(src.read_bytes())
    return dst


def published_dir(item: Mapping[str, str], cfg) -> Path:
    """<paths.results>/runs/<task>/<dataset>/<method>/: what ``publish_metrics`` writes for the item."""
    return results_dir(cfg) / "runs" / item["task"] / item["dataset"] / item["method"]


def publish_params(item: Mapping[str, str], cfg) -> Path:
    """Copy count_params' params.json to <paths.results>/runs/<dataset>-<size>/params/ (git), where
    ``benchmarks.report --runs <paths.results>/runs`` looks for it."""
    from data_pipelines.mesh_io import atomic_path

    src = params_dir(item, cfg) / "params.json"
    if not src.is_file() or not isinstance(json.loads(src.read_text()), list):
        raise UserError(f"{src}: benchmarks.params did not write a JSON list")
    dst = results_dir(cfg) / "runs" / f"{item['dataset']}-{cfg.dataset.size}" / "params" / "params.json"
    with atomic_path(dst) as tmp:
        tmp.write_bytes(src.read_bytes())
    return dst


# --------------------------------------------------------------------------------------------
# resume under DVC: train outside the outputs, move the run in when it ends
# --------------------------------------------------------------------------------------------
def stage_deps(item: Mapping[str, str], params: Mapping[str, Any], dvc_yaml: Path = DVC_YAML) -> list[str]:
    """The dependencies dvc.yaml lists for the item's train stage, ``${…}`` filled in."""
    import re

    spec = yaml.safe_load(Path(dvc_yaml).read_text()) if Path(dvc_yaml).is_file() else {}
    deps = ((spec.get("stages") or {}).get(f"train_{item['task']}") or {}).get("deps") or []

    def value(match):
        key = match.group(1)
        if key.startswith("item."):
            return str(item[key[5:]])
        return str(_get(params, key, default=match.group(0)))

    return [re.sub(r"\$\{([^}]+)\}", value, str(d)) for d in deps]


def inputs_digest(paths: Sequence[str], command: Sequence[str]) -> str:
    """sha256 over the contents of ``paths`` (files, folders walked in sorted order) and the command."""
    import hashlib

    h = hashlib.sha256(json.dumps(list(command)).encode())
    for rel in sorted(set(paths)):
        p = Path(rel)
        files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file() and "__pycache__" not in f.parts
                                               and f.suffix != ".pyc") if p.is_dir() else []
        h.update(f"\0{rel}\0{len(files)}".encode())
        for f in files:
            h.update(f"\0{f.relative_to(p) if f != p else ''}\0".encode())
            h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


WORK = ".inprogress"


def work_dir(item: Mapping[str, str], cfg, digest: str) -> Path:
    """Where the train stage trains: ``<runs>/.inprogress/<profile>/<dataset>-<size>/<task>/<method>-<digest>``,
    outside every DVC output (``dvc repro`` deletes a stage's outputs before running it, and
    ``dvc exp run`` checks the workspace's outputs out first), keyed by the stage's inputs."""
    runs, profile, size = _item_layout(item, cfg)
    return Path(runs) / WORK / profile / f"{item['dataset']}-{size}" / item["task"] / f"{item['method']}-{digest[:16]}"


def prepare_work_dir(work: Path) -> str:
    """Keep ``work`` when it exists (an unfinished run of these very inputs: 'resume'), remove the
    work folders of this stage with other inputs (stale), and return 'fresh' or 'resume'."""
    import shutil

    work = Path(work)
    stem = work.name[: -len(work.name.rsplit("-", 1)[-1]) - 1]
    if work.parent.is_dir():
        for other in sorted(work.parent.glob(f"{stem}-*")):
            if other != work and other.is_dir():
                print(f"launch: {other}: an unfinished run of other inputs; removing it", flush=True)
                shutil.rmtree(other)
    if work.is_dir():
        print(f"launch: {work}: an unfinished run of the same inputs: resuming it", flush=True)
        return "resume"
    return "fresh"


def finish_work_dir(work: Path, out: Path) -> None:
    """Move the finished run into the stage's DVC output (one rename on the same file system)."""
    import os
    import shutil

    out = Path(out)
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    out.parent.mkdir(parents=True, exist_ok=True)
    os.replace(work, out)
    parent = Path(work).parent
    while parent.name != WORK and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def publish_curves(item: Mapping[str, str], cfg) -> Path:
    """Copy the run's DVCLive curves (``seed<k>/dvclive/plots/metrics/*.tsv``) to
    <paths.results>/curves/<task>/<dataset>/<method>/seed<k>/ (git; dvc.yaml's top-level ``plots``),
    replacing the previous copy; a run with nothing trained (BCI) has none."""
    import shutil

    from data_pipelines.mesh_io import atomic_dir

    src = method_dir(item, cfg)
    dst = results_dir(cfg) / "curves" / item["task"] / item["dataset"] / item["method"]
    found = sorted(p for p in src.rglob("dvclive/plots/metrics/*.tsv") if p.is_file())
    if not found:
        shutil.rmtree(dst, ignore_errors=True)
        return dst
    with atomic_dir(dst, overwrite=True) as tmp:
        for f in found:
            rel = f.relative_to(src).parts[:-4]          # ("seed<k>",)
            out = Path(tmp, *rel, f.name)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(f.read_bytes())
    return dst


def parse_item(tokens: Sequence[str]) -> dict[str, str]:
    item = {}
    for tok in tokens:
        key, sep, value = tok.partition("=")
        if not sep or key not in MATRIX_GROUPS or not value:
            raise UserError(f"launch: expected {'|'.join(MATRIX_GROUPS)}=<name>, got {tok!r}")
        if not (CONF / key / f"{value}.yaml").is_file():
            raise UserError(f"launch: {key}={value}: no conf/{key}/{value}.yaml")
        item[key] = value
    return item


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stages.launch", description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=STAGES + ("params",))
    ap.add_argument("item", nargs="*", help="dataset=<d> [method=<m> task=<t>]; for 'params': Hydra overrides")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--dry-run", action="store_true", help="print the command, do not run it")
    args = ap.parse_intermixed_args(argv)
    if args.stage == "params":
        print(write_params(args.params, args.item))
        return 0
    item = parse_item(args.item)
    if "dataset" not in item:
        raise UserError("launch: dataset=<name> is required")
    params = load_params(args.params)
    cmd, cfg = build_command(args.stage, item, params)
    if args.dry_run:
        print("+ " + " ".join(shlex.quote(c) for c in ["python", *cmd[1:]]), flush=True)
        return 0
    if args.stage == "train":
        out = method_dir(item, cfg)
        digest = inputs_digest(stage_deps(item, params), ["python", *cmd[1:]])
        work = work_dir(item, cfg, digest)
        prepare_work_dir(work)
        leaf = run_dir(item, cfg).relative_to(out)
        cmd = [*cmd[:-1], f"hydra.run.dir={work / leaf}"]
        # DVC removed the published metrics.json before running the stage; the files published beside
        # it (timing.json, seed<k>/) go too, so a failed run leaves no half of an old publication
        shutil.rmtree(published_dir(item, cfg), ignore_errors=True)
        print(f"launch: training in {work / leaf} (moved to {out} when it ends)", flush=True)
    print("+ " + " ".join(shlex.quote(c) for c in ["python", *cmd[1:]]), flush=True)
    with subprocess.Popen(cmd) as child:
        try:
            rc = child.wait()
        except KeyboardInterrupt:    # Ctrl-C reached the child too: its `interrupted:` line is the one
            rc = child.wait()
            return rc if rc else 130
    if rc != 0:
        return rc
    if args.stage == "train":
        finish_work_dir(work, out)
        print(f"published {publish_metrics(item, cfg)}")
        print(f"published {publish_curves(item, cfg)}")
    if args.stage == "count_params":
        print(f"published {publish_params(item, cfg)}")
    return 0


if __name__ == "__main__":
    sys.exit(report_user_errors(main)())
