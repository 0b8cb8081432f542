"""Entry point: build a prepared dataset (SPEC §2.3).

    python -m data_pipelines.prepare dataset=<name> [dataset.size=<size>] [dataset.root=...]

Composes ``conf/config.yaml``; writes ``cfg.paths.prepared`` (relative to the working directory)
atomically: the folder is built in a temporary sibling and renamed at the end, so an interrupted
or failed run leaves nothing half-written. Identical inputs give byte-identical files. The Hydra
run writes no outputs/, .hydra/ or log files (overrides are added in ``main``).
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import numpy as np

from data_pipelines import mesh_io
from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.prepared import FORMAT_VERSION, MANIFEST, SPLIT_NAMES, _jsonable, save_npz_deterministic
from data_pipelines.sources import MeshSource, given, has, open_source, rel_path, require
from data_pipelines.splits import NOTES, make_splits, subsample_splits

CHUNK_BYTES = 64 << 20
KINDS = ("face", "body")


class RunningStats:
    """Per-vertex, per-coordinate mean / population std, float64, merged chunk by chunk (Chan et al.)."""

    def __init__(self, shape):
        self.n = 0
        self.mean = np.zeros(shape, dtype=np.float64)
        self.m2 = np.zeros(shape, dtype=np.float64)

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        nb = len(x)
        if nb == 0:
            return
        mb = x.mean(axis=0)
        m2b = ((x - mb) ** 2).sum(axis=0)
        n = self.n + nb
        delta = mb - self.mean
        self.mean = self.mean + delta * (nb / n)
        self.m2 = self.m2 + m2b + delta ** 2 * (self.n * nb / n)
        self.n = n

    def result(self) -> tuple[np.ndarray, np.ndarray, int]:
        std = np.sqrt(self.m2 / max(self.n, 1))
        zero = std == 0
        std[zero] = 1.0
        return self.mean.astype(np.float32), std.astype(np.float32), int(zero.sum())


def _renumbered(labels: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[str]]:
    """Labels 0..P-1 in the order of their old values, and the names of the ids still used."""
    used = [int(u) for u in np.unique(labels)]
    remap = np.full(max(used) + 1, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return remap[labels].astype(np.int64), [names[i] for i in used]


def select_parts(labels, names: list[str], parts, labels_file=None,
                 warn: bool = True) -> tuple[np.ndarray | None, list[str]]:
    """Apply ``dataset.parts``: keep the labels when they already have that many parts, or merge
    hands into arms and feet into legs (10 → 6 body parts). Labels are renumbered 0..P-1 in the
    order of their old values, also without ``dataset.parts`` (real segmentations skip ids; every
    later step needs parts 0..P-1, each non-empty). ``labels_file`` (``dataset.labels``) is named in
    errors and in the warning about unused ids."""
    if parts is None:
        if labels is None:
            return labels, names
        used = [int(u) for u in np.unique(labels)]
        if warn and used != list(range(len(used))):
            unused = sorted(set(range(max(used) + 1)) - set(used))
            print(f"warning: dataset.labels{'=' + str(labels_file) if labels_file else ''}: part ids {used} are "
                  f"renumbered 0..{len(used) - 1} in that order (ids {unused} label no vertex); part names: "
                  f"{', '.join(names[i] for i in used)}", file=sys.stderr)
        return _renumbered(labels, names)
    if labels is None:
        # unlabelled templates (COMA, npy): the parts are the connected components, not a choice
        raise UserError(f"dataset.parts={parts}: this dataset's template has no part labels (its parts are "
                        "its connected components); use dataset.parts=null")
    parts = int(parts)
    used = [int(u) for u in np.unique(labels)]
    if len(used) != parts:
        target = {}
        lower = {i: names[i].lower() for i in used}
        for i in used:
            for small, big in (("hand", "arm"), ("foot", "leg")):
                if small in re.split(r"[_\-\s]+", lower[i]):
                    want = lower[i].replace(small, big)
                    hits = [j for j in used if lower[j] == want]
                    if hits:
                        target[i] = hits[0]
        merged = np.asarray(labels).copy()
        for i, j in target.items():
            merged[labels == i] = j
        used = [int(u) for u in np.unique(merged)]
        if len(used) != parts:
            raise UserError(f"dataset.parts={parts}: the labels{' in ' + str(labels_file) if labels_file else ''} define "
                            f"{len(np.unique(labels))} parts ({', '.join(names[i] for i in np.unique(labels))}) and "
                            f"cannot be merged into {parts} (only hands into arms and feet into legs are merged, by "
                            "dataset.part_names); use dataset.parts=null to keep them all, or a labels file with "
                            f"{parts} parts")
        labels = merged
    return _renumbered(labels, names)


def _config_dict(ds) -> dict:
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_container(ds, resolve=True, throw_on_missing=False)
    except Exception:
        return OmegaConf.to_container(ds, resolve=False)


def write_split(path: Path, source: MeshSource, indices: np.ndarray, stats: RunningStats | None) -> None:
    """Stream meshes ``indices`` into a float32 (n, V, 3) .npy via ``open_memmap``, chunk by chunk."""
    n_v = source.n_vertices
    chunk = max(1, CHUNK_BYTES // (n_v * 3 * 4))
    arr = np.lib.format.open_memmap(path, mode="w+", dtype="<f4", shape=(len(indices), n_v, 3))
    try:
        for a in range(0, len(indices), chunk):
            block = source.read(indices[a:a + chunk])
            arr[a:a + len(block)] = block
            if stats is not None:
                stats.update(block)
        arr.flush()
    finally:
        del arr


def prepare(cfg) -> Path:
    """Build the prepared dataset described by ``cfg`` (composed ``conf/config.yaml``) → its folder."""
    t0 = time.perf_counter()
    ds = cfg.dataset
    name, size, kind = str(require(ds, "name")), str(require(ds, "size")), str(require(ds, "kind"))
    source_kind = str(require(ds, "source"))
    if kind not in KINDS:
        raise UserError(f"dataset.kind={kind!r}: unknown kind (use face or body)")
    if size not in ("tiny", "small", "full"):
        raise UserError(f"dataset.size={size!r}: unknown size (use tiny, small or full)")
    nominal = int(require(ds, "nominal_vertices"))
    try:
        out = Path(str(cfg.paths.prepared))
    except Exception as exc:
        raise UserError(f"paths.prepared: cannot resolve ({exc})") from None

    source = open_source(ds)
    try:
        labels, part_names = select_parts(source.labels, source.part_names, ds.get("parts"),
                                          ds.get("labels") if source_kind != "synthetic" else None)
        mesh_io.check_mesh_arrays(source.template_V, source.F, f"{source.name} template")
        # the user's template file, named here: parameterize and hierarchy would name the prepared copy
        mesh_io.check_no_repeated_vertex_faces(source.F, f"{source.name}: {source.template_note or 'template'}")
        splits = make_splits(source, ds)
        subset = None
        if source_kind != "synthetic":  # real data: tiny/small = strided subsets of the full split
            splits, subset = subsample_splits(splits, size)
        with mesh_io.atomic_dir(out, overwrite=True) as tmp:
            stats = RunningStats((source.n_vertices, 3))
            for s in SPLIT_NAMES:
                write_split(tmp / f"{s}.npy", source, splits[s], stats if s == "train" else None)
            mean, std, n_zero = stats.result()
            save_npz_deterministic(tmp / "stats.npz", mean=mean, std=std)
            mesh_io.write_ply(tmp / "template.ply", source.template_V, source.F)
            if labels is not None:
                mesh_io.save_npy(tmp / "labels.npy", np.asarray(labels, dtype=np.int64))
            files = {p.name: mesh_io.sha256_file(p) for p in sorted(tmp.iterdir()) if p.is_file() and not p.name.startswith(".")}
            manifest = build_manifest(cfg, source, splits, labels, part_names, files, n_zero, out, nominal, subset)
            mesh_io.save_json(tmp / MANIFEST, manifest)
            _readable(tmp)
    finally:
        source.close()
    dt = time.perf_counter() - t0
    print(f"prepared {rel_path(out)}: train {len(splits['train'])}, val {len(splits['val'])}, "
          f"test {len(splits['test'])} meshes of {source.n_vertices} vertices ({dt:.1f} s)")
    if subset is not None:      # say it where the user looks, not only in the manifest
        full = subset["full_sizes"]
        print(f"  dataset.size={size}: 1 mesh in {subset['stride']} of the full split (train {full['train']}, "
              f"val {full['val']}, test {full['test']}); dataset.size=full (or profile=paper) prepares all of it")
    coverage = getattr(source, "coverage_warning", None)     # COMA: a tree that is not the whole release
    warning = coverage() if coverage is not None else None
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    return out


def check_source_matches(prepared, ds, prepared_dir: Path, hint: str) -> None:
    """Refuse a run whose raw data (``dataset.root``, ``files``, ``template``, ``labels``) no longer
    gives ``prepared`` — another download, subset or labels file under a path the config names.

    The paths themselves may change (moved downloads are the same data); what is compared is the
    content, cheaply: the sequence names and the mesh id at every prepared row's source index, the
    template (vertices and faces), the part labels after ``dataset.parts``, and the first and last
    mesh of every split byte for byte against the prepared arrays; labels and template only where
    the run gives them. Synthetic data, and real data whose ``dataset.root`` the run does not give,
    are not checked (training needs only the prepared folder). ``hint`` says how to rebuild."""
    from omegaconf import OmegaConf

    manifest = prepared.manifest or {}
    if str(ds.get("source")) == "synthetic" or given(ds, "root") is None or "splits" not in manifest:
        return
    built = manifest.get("dataset") or {}
    labels_given = given(ds, "labels") is not None
    # a template given at prepare time and not now: the source's default template is not the one compared
    template_checked = given(ds, "template") is not None or not built.get("template")
    probe = OmegaConf.create(OmegaConf.to_container(ds, resolve=True, throw_on_missing=False))
    if not labels_given:
        probe.labels = None
    where = f"{Path(prepared_dir) / MANIFEST}"

    def refuse(key: str, what: str) -> None:
        raise UserError(f"{key}={given(ds, key.split('.', 1)[1])}: not the data {prepared_dir} was prepared from "
                        f"({what}; recorded in {where}); {hint} into another paths.data, or point {key} at "
                        "the data it was prepared from")

    if has(ds, "files") and "files" in built and list(built["files"] or []) != list(given(ds, "files") or []):
        refuse("dataset.files", f"prepared from {list(built['files'] or [])}")
    source = open_source(probe)
    try:
        names = list(manifest.get("sequence_names") or [])
        if names and list(source.sequence_names) != names:
            extra = sorted(set(source.sequence_names) - set(names))[:3]
            gone = sorted(set(names) - set(source.sequence_names))[:3]
            refuse("dataset.root", f"{len(source.sequence_names)} sequences, prepared from {len(names)}"
                   + (f"; new {extra}" if extra else "") + (f"; missing {gone}" if gone else ""))
        for split in SPLIT_NAMES:
            for idx, sid in zip(manifest["splits"][split]["index"], manifest["splits"][split]["ids"]):
                if idx >= len(source) or source.ids[idx] != sid:
                    got = source.ids[idx] if idx < len(source) else "nothing"
                    refuse("dataset.root", f"source mesh {idx} is {got!r}, prepared as {sid!r}")
        key = "dataset.template" if given(ds, "template") is not None else "dataset.root"
        if template_checked and (source.template_V.shape != prepared.template_V.shape or source.F.shape != prepared.F.shape):
            refuse(key, f"template ({source.template_note}) of {source.n_vertices} vertices / {len(source.F)} faces, "
                   f"the prepared template.ply's {len(prepared.template_V)} / {len(prepared.F)}")
        for what, a, b in (("faces", source.F, prepared.F), ("vertex coordinates", source.template_V, prepared.template_V)):
            if template_checked and not np.array_equal(a, b):
                refuse(key, f"template ({source.template_note}): other {what} than the prepared template.ply")
        if labels_given:
            labels, _ = select_parts(source.labels, source.part_names, ds.get("parts"), ds.get("labels"), warn=False)
            if (labels is None) != (prepared.labels is None) or (labels is not None and not np.array_equal(labels, prepared.labels)):
                refuse("dataset.labels", "its part labels (after dataset.parts) differ from the prepared labels.npy")
        for split in SPLIT_NAMES:
            index = manifest["splits"][split]["index"]
            rows = sorted({0, len(index) - 1}) if index else []
            arr = prepared.split(split)
            for r in rows:
                if not np.array_equal(source.read([index[r]])[0], np.asarray(arr[r])):
                    refuse("dataset.root", f"mesh {source.ids[index[r]]!r} has other coordinates than row {r} of "
                           f"{split}.npy")
    finally:
        source.close()


def _readable(folder: Path) -> None:
    """Temporary files/dirs are created 0600/0700: give the result the usual umask permissions."""
    import os

    umask = os.umask(0)
    os.umask(umask)
    for p in folder.iterdir():
        os.chmod(p, 0o666 & ~umask)
    os.chmod(folder, 0o777 & ~umask)


def build_manifest(cfg, source, splits, labels, part_names, files, n_zero, out, nominal, subset=None) -> dict:
    ds = cfg.dataset
    method = str(ds.get("split"))
    split_info = {
        "method": method,
        "note": NOTES.get(method, ""),
        "val": str(ds.get("val")),
        "val_size": int(ds.get("val_size", 100)),
        "seed": int(ds.get("seed", 0)),
        "test_fraction": float(ds.get("test_fraction", 0.1)),
        "run_length": int(ds.get("run_length", 10)),
        "test_expression": None if ds.get("test_expression") is None else str(ds.get("test_expression")),
        "ours": method in ("runs", "sequences"),
        "subset": subset,
    }
    return _jsonable({
        "format_version": FORMAT_VERSION,
        "name": str(ds.name),
        "size": str(ds.size),
        "kind": str(ds.kind),
        "source": str(ds.source),
        "nominal_vertices": int(nominal),
        "vertices": source.n_vertices,
        "faces": int(len(source.F)),
        "labelled": labels is not None,
        "parts": ds.get("parts"),
        "part_names": list(part_names or []),  # by label value, or by component (smallest vertex id)
        "folder": rel_path(out),
        "dataset": _config_dict(ds),
        "provenance": source.provenance(),
        "template": source.template_note,
        "split": split_info,
        "sizes": {s: int(len(splits[s])) for s in SPLIT_NAMES},
        "sequence_names": list(source.sequence_names),
        "splits": {s: {"ids": [source.ids[i] for i in splits[s].tolist()],
                       "index": splits[s].tolist()} for s in SPLIT_NAMES},
        "stats": {"over": "train.npy (training split minus validation)", "dtype": "float32 (computed in float64)",
                  "std": "population (ddof=0)", "std_zero_set_to_one": int(n_zero)},
        "files": files,
    })


_HYDRA_OVERRIDES = (
    ("hydra.output_subdir", "hydra.output_subdir=null"),
    ("hydra.run.dir", "hydra.run.dir=."),
    ("hydra/job_logging", "hydra/job_logging=disabled"),
    ("hydra/hydra_logging", "hydra/hydra_logging=disabled"),
)


def _hydra_main():
    import hydra

    @hydra.main(config_path="../conf", config_name="config", version_base=None)
    def run(cfg):
        report_user_errors(prepare)(cfg)

    return run


def main(argv: list[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    check_overrides("config", args)
    for key, override in _HYDRA_OVERRIDES:
        if not any(a.lstrip("+~").startswith(key) for a in args):
            args.append(override)
    sys.argv = [sys.argv[0]] + args
    _hydra_main()()


if __name__ == "__main__":
    main()
