"""Everything a run reads: the prepared dataset, its sphere map and mesh hierarchy, as one bundle.

``load_run_data(cfg)`` reads cfg.paths.{prepared,sphere,hierarchy} through the data_pipelines
loaders and fails with a ``UserError`` naming the command that builds a missing piece. Tests build a
``RunData`` in memory instead and pass it to ``train(cfg, data=...)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from omegaconf import DictConfig

from data_pipelines.errors import UserError
from data_pipelines.sources import ORIGIN_KEYS

# Full-size vertex counts the nominal SR point counts refer to (SPEC §3.5).
NOMINAL_VERTICES = {"face": 5023, "body": 6890}


@dataclass
class RunData:
    name: str
    template_V: np.ndarray                 # (V,3) float64, metres
    F: np.ndarray                          # (F,3) int64
    splits: dict[str, np.ndarray]          # "train" / "val" / "test": (N,V,3) float32 metres (memmap ok)
    mean: np.ndarray                       # (V,3) float32
    std: np.ndarray                        # (V,3) float32
    part: np.ndarray                       # (V,) int64 part id per template vertex
    sphere: np.ndarray                     # (V,3) float64 unit vectors
    theta_phi: np.ndarray                  # (V,2) float64
    hierarchy: Any = None
    labels: np.ndarray | None = None
    nominal_vertices: int = 5023
    synthetic: bool = False
    # (split, face_ids (Q,), bary (Q,3), rows) -> (len(rows),Q,3) float64 metres; synthetic only
    dense_gt: Callable[..., np.ndarray] | None = None
    manifest: dict = field(default_factory=dict)
    prepared: Any = None                   # the PreparedDataset, when loaded from disk

    @property
    def n_vertices(self) -> int:
        return len(self.template_V)


def nominal_vertices(cfg: DictConfig) -> int:
    n = cfg.dataset.get("nominal_vertices") if "dataset" in cfg else None
    if n:
        return int(n)
    name = str(cfg.dataset.get("name", ""))
    for key, v in NOMINAL_VERTICES.items():
        if key in name:
            return v
    return NOMINAL_VERTICES["face"]


def dataset_override(cfg: DictConfig) -> str:
    """``dataset=<config> [dataset.name=<name>]`` that composes this run's dataset again: the dataset
    config group's choice (Hydra's runtime choice where there is one, else the config whose ``name``
    is the dataset's, else the one of its source: a renamed npy or COMA dataset is ``dataset=npy
    dataset.name=<name>``), with ``dataset.name`` where it differs from the config's."""
    from hydra.core.hydra_config import HydraConfig

    name = str(cfg.dataset.name)
    group = None
    if HydraConfig.initialized():
        group = HydraConfig.get().runtime.choices.get("dataset")
    if not group:
        conf = Path(__file__).resolve().parents[1] / "conf" / "dataset"
        group = name if (conf / f"{name}.yaml").is_file() else str(cfg.dataset.get("source") or name)
    return f"dataset={group}" + ("" if group == name else f" dataset.name={name}")


def build_commands(cfg: DictConfig) -> dict[str, str]:
    """The commands that build each input of a run (what DVC runs in the pipeline)."""
    prep = str(cfg.paths.prepared)
    # the prepared data's labels (a labelled dataset, or dataset.parts merging them) give the map its parts
    labelled = cfg.dataset.get("parts") or (Path(prep) / "labels.npy").is_file()
    labels = f" labels={prep}/labels.npy" if labelled else ""
    from omegaconf import OmegaConf

    from data_pipelines.sources import given

    ds = cfg.dataset
    root = ""
    if "root" in ds.keys():   # real data: prepare needs the download folder (keys(): also when ???)
        root = f" dataset.root={given(ds, 'root') or '<download folder>'}"
        if "labels" in ds.keys() and (given(ds, "labels") or OmegaConf.is_missing(ds, "labels")):
            root += f" dataset.labels={given(ds, 'labels') or '<labels .npy>'}"    # DFAUST's are required
    names = given(ds, "part_names")
    if names:
        names = "[" + ",".join(str(n) for n in names) + "]"
        root += f" 'dataset.part_names={names}'"
    smap = str(cfg.get("sphere_map", "auto") or "auto")
    smap = "" if smap == "auto" else f" map_method={smap}"
    return {
        "prepare": f"python -m data_pipelines.prepare {dataset_override(cfg)} dataset.size={cfg.dataset.size}{root}",
        "parameterize": f"python -m data_pipelines.parameterize mesh={prep}/template.ply out={cfg.paths.sphere}{labels}{smap}",
        "hierarchy": f"python -m data_pipelines.hierarchy mesh={prep}/template.ply out={cfg.paths.hierarchy}",
    }


def _build_hint(stage: str, cfg: DictConfig, dvc: str = "`dvc repro`") -> str:
    cmds = build_commands(cfg)
    order = list(cmds)
    steps = " && ".join(cmds[s] for s in order[order.index(stage):] if s == stage or stage == "prepare")
    return f"build it with `{steps}` (or {dvc})"


def _need_dir(path: str, what: str, stage: str, cfg: DictConfig) -> None:
    p = Path(path)
    if not p.is_dir() or not any(p.iterdir()):
        raise UserError(f"{p}: {what} not found (cfg.paths.{ {'prepare': 'prepared', 'parameterize': 'sphere'}.get(stage, stage)}); {_build_hint(stage, cfg)}")




def check_prepared_matches(manifest: dict, cfg: DictConfig, prepared_dir: Path) -> None:
    """Refuse prepared data built with other ``dataset.*`` values than the run's config (another
    seed, part count, split, …: same folder name, different data)."""
    from omegaconf import OmegaConf

    want = OmegaConf.to_container(cfg.dataset, resolve=True, throw_on_missing=False)
    if want.get("source") == "synthetic":
        # a key the generator refuses is that key's error, not a stale-data one (whose rebuild would fail too)
        from data_pipelines import synthetic

        synthetic.check_args(str(want.get("name")), str(want.get("size")), want.get("seed"))
        synthetic.check_parts(str(want.get("name")), want.get("parts"))
    built = manifest.get("dataset")
    if not isinstance(built, dict):
        return
    diff = [f"dataset.{k}: {built[k]!r} (prepared) vs {want[k]!r} (now)" for k in sorted(want)
            if k in built and k not in ORIGIN_KEYS and built[k] != want[k]]
    if diff:
        raise UserError(f"{Path(prepared_dir) / 'manifest.json'}: prepared with other dataset settings "
                        f"({'; '.join(diff)}); {_build_hint('prepare', cfg)} into another paths.data, "
                        "or use the settings it was prepared with")


def check_sphere_map_matches(sph: dict, cfg: DictConfig, sphere_dir: Path, V=None, F=None, labels=None,
                             prepared_dir: Path | None = None) -> None:
    """Refuse a sphere map that is not the one of this run: built with another ``sphere_map``
    (map_method), of another template (``template_checksum``; maps written before the field: by
    vertex count), or with other parts than the prepared data has (its labels, or the template's
    connected components without labels) — a stale map would otherwise train, and file the errors
    of one part under another's name, silently."""
    path = Path(sphere_dir) / "sphere.npz"
    want = str(cfg.get("sphere_map", "auto") or "auto")
    built = str(sph["map_method"]) if "map_method" in sph else "auto"   # maps built before the key: auto
    if built != want:
        raise UserError(f"{path}: field 'map_method' is {built!r} but the run's "
                        f"sphere_map is {want!r}; {_build_hint('parameterize', cfg)} into another "
                        "paths.sphere, or set sphere_map to what it was built with")
    if V is None:
        return
    rebuild = f"remove {sphere_dir} and {_build_hint('parameterize', cfg)}"     # parameterize writes only a new folder
    if len(sph["sphere"]) != len(V):
        raise UserError(f"{sphere_dir}: sphere map has {len(sph['sphere'])} vertices but the template in {prepared_dir} "
                        f"has {len(V)}; {rebuild}")
    from data_pipelines.parameterize import sphere_template_checksum

    if "template_checksum" in sph and str(sph["template_checksum"]) != sphere_template_checksum(V, F):
        raise UserError(f"{path}: field 'template_checksum' is not the one of the template in {prepared_dir} "
                        f"(a map of another template or of an earlier prepare); {rebuild}")
    part = np.asarray(sph["part"], dtype=np.int64)
    if labels is not None:
        expected, what = np.asarray(labels, dtype=np.int64), f"the {len(np.unique(labels))} labelled parts of {prepared_dir}"
    else:
        from data_pipelines.hierarchy import component_labels

        expected = component_labels(F, len(V))
        what = f"the {expected.max() + 1} connected components of the template in {prepared_dir} (it has no labels)"
    if not _same_partition(part, expected):
        raise UserError(f"{path}: field 'part' splits the template into {len(np.unique(part))} parts, not into {what}; "
                        f"{rebuild}")


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """a and b group the vertices alike (one-to-one between their values)."""
    pairs = np.unique(np.stack([a, b], 1), axis=0)
    return len(pairs) == len(np.unique(a)) == len(np.unique(b))


def check_hierarchy_matches(hier_dir: Path, checksum: str, V, F, prepared_dir: Path, cfg: DictConfig) -> None:
    """The hierarchy's ``levels.json`` checksum (``template_checksum`` of the template it was built from,
    its factors and algorithm version) must be the prepared template's: a hierarchy of another template
    with the same vertex count would otherwise be used silently outside DVC."""
    import json

    from data_pipelines.hierarchy import template_checksum

    meta = json.loads((Path(hier_dir) / "levels.json").read_text())
    want = template_checksum(V, F, meta.get("factors") or (4, 4, 4, 4), int(meta.get("min_vertices") or 16))
    if checksum and checksum != want:
        raise UserError(f"{Path(hier_dir) / 'levels.json'}: field 'checksum' is not the one of the template in "
                        f"{prepared_dir} (built from another template or algorithm version); remove {hier_dir} "
                        f"and {_build_hint('hierarchy', cfg)}")


def check_data_present(cfg: DictConfig) -> None:
    """The prepared dataset, sphere map and hierarchy of ``cfg`` exist (else the ``UserError`` that
    names the build command) — checked before a cluster sweep submits its jobs."""
    _need_dir(cfg.paths.prepared, "prepared dataset", "prepare", cfg)
    _need_dir(cfg.paths.sphere, "sphere map", "parameterize", cfg)
    _need_dir(cfg.paths.hierarchy, "mesh hierarchy", "hierarchy", cfg)


def load_run_data(cfg: DictConfig) -> RunData:
    """Load the prepared dataset, sphere map and hierarchy named by ``cfg.paths``."""
    check_data_present(cfg)
    prepared_dir, sphere_dir, hier_dir = (Path(str(p)) for p in (cfg.paths.prepared, cfg.paths.sphere, cfg.paths.hierarchy))
    from data_pipelines.hierarchy import load_hierarchy
    from data_pipelines.parameterize import load_sphere
    from data_pipelines.prepared import dense_ground_truth, load_prepared

    # every file against the manifest's sha256 (a second or so per GB): a file changed in place since
    # prepare would otherwise train and score silently, under the manifest's hashes in run.json
    prep = load_prepared(prepared_dir, verify=True)
    check_prepared_matches(getattr(prep, "manifest", {}) or {}, cfg, prepared_dir)
    from data_pipelines.prepare import check_source_matches

    # DVC does not hash the downloads: after a change in place, a plain `dvc repro` rebuilds nothing
    source_hint = _build_hint("prepare", cfg, f"`dvc repro -f -s prepare@{cfg.dataset.name}`: DVC does not hash "
                                               "the downloads")
    check_source_matches(prep, cfg.dataset, prepared_dir, source_hint)
    V = np.asarray(prep.template_V, dtype=np.float64)
    sph = load_sphere(sphere_dir)
    check_sphere_map_matches(sph, cfg, sphere_dir, V, prep.F, getattr(prep, "labels", None), prepared_dir)
    hier = load_hierarchy(hier_dir)
    check_hierarchy_matches(hier_dir, hier.checksum, V, prep.F, prepared_dir, cfg)
    manifest = dict(getattr(prep, "manifest", {}) or {})
    synthetic = bool(prep.is_synthetic)

    def gt(split, face_ids, bary, rows=None):
        return dense_ground_truth(prep, split, face_ids, bary, rows=rows)

    return RunData(
        name=str(cfg.dataset.name),
        template_V=V,
        F=np.asarray(prep.F, dtype=np.int64),
        splits={s: prep.split(s) for s in ("train", "val", "test")},
        mean=np.asarray(prep.mean, dtype=np.float32),
        std=np.asarray(prep.std, dtype=np.float32),
        part=np.asarray(sph["part"], dtype=np.int64),
        sphere=np.asarray(sph["sphere"], dtype=np.float64),
        theta_phi=np.asarray(sph["theta_phi"], dtype=np.float64),
        hierarchy=hier,
        labels=None if getattr(prep, "labels", None) is None else np.asarray(prep.labels),
        nominal_vertices=int(manifest.get("nominal_vertices") or nominal_vertices(cfg)),
        synthetic=synthetic,
        dense_gt=gt if synthetic else None,
        manifest=manifest,
        prepared=prep,
    )


def build_context(data: RunData, cfg: DictConfig):
    """The ``TemplateContext`` handed to ``instantiate(cfg.method, context=ctx)``.

    """
    from methods.context import TemplateContext

    h = data.hierarchy
    ctx = TemplateContext.from_arrays(
        data.template_V, data.F, data.part, data.sphere,
        level_sizes=h.vertices, down=h.down, up=h.up, neighbours=h.neighbours,
        mean=data.mean, std=data.std, level_faces=h.faces, name=data.name,
    )
    ctx.part_names = list(data.manifest.get("part_names") or []) or None
    return ctx
