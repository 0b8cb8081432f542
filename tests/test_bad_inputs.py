"""Bad-input catalogue (tests/bad_inputs.md): every malformed input is refused with one clear line.

Each case calls an entry function in-process and asserts (1) a ``UserError`` whose message matches
the catalogue, (2) through the entry points' ``report_user_errors`` wrapper: exit status 2 and that
message as the single ``error: …`` line on stderr, no traceback, and (3) that no output was written
or changed (outputs = the files a successful call would write; a run folder's log is not an output).
Two cases run the real command line in a subprocess. ``python tests/test_bad_inputs.py`` prints the
Markdown table of tests/bad_inputs.md from the actual messages.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_helpers import REPO, compose_cfg  # noqa: E402
from data_pipelines.errors import UserError, report_user_errors  # noqa: E402
from reliability_helpers import one_thread, write_run_inputs  # noqa: E402,F401

pytestmark = pytest.mark.usefixtures("one_thread")
from test_sources import small_template, write_coma, write_dfaust, write_npy, write_ply_file  # noqa: E402


@dataclass
class Case:
    stage: str
    what: str
    setup: Callable[[Path], tuple[Callable[[], object], list[Path]]]   # tmp → (call, outputs)
    message: str                                                        # regex of the message


# ------------------------------------------------------------------------------------ inputs


def _prepare(tmp: Path, *overrides: str):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from data_pipelines.prepare import prepare

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"paths.data={tmp / 'data'}", *overrides])
    return lambda: prepare(cfg)


def _coma(tmp: Path, edit=None, *overrides: str):
    rels = write_coma(tmp / "coma", frames=3)
    if edit:
        edit(tmp / "coma" / rels[-1])
    call = _prepare(tmp, "dataset=coma", f"dataset.root={tmp / 'coma'}", *overrides)
    return call, [tmp / "data"]


def _obj_face(obj: Path, face: str) -> None:
    """Replace the first face line of an .obj file."""
    lines = obj.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("f "))
    obj.write_text("\n".join([*lines[:k], face, *lines[k + 1:]]) + "\n")

def _param(tmp: Path, V=None, F=None, raw: bytes | None = None, name="template.ply"):
    from data_pipelines.parameterize import run

    mesh = tmp / name
    if raw is not None:
        mesh.write_bytes(raw)
    elif V is not None:
        write_ply_file(mesh, V, F, vertex_type="double")
    cfg = OmegaConf.create({"mesh": str(mesh), "out": str(tmp / "sphere")})
    return (lambda: run(cfg)), [tmp / "sphere"]


def _hole_case(name):
    from data_pipelines import hole_cases

    return getattr(hole_cases, name)()


def _torus(n_major=16, n_minor=8, R=0.06, r=0.02):
    u, v = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a, b = 2 * np.pi * u / n_major, 2 * np.pi * v / n_minor
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], -1).reshape(-1, 3)
    idx = lambda i, j: (i % n_major) * n_minor + (j % n_minor)
    F = []
    for i in range(n_major):
        for j in range(n_minor):
            F += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    return V, np.asarray(F, dtype=np.int64)


def _non_manifold():
    V, F = small_template()
    a, b = F[0, 0], F[0, 1]
    V = np.vstack([V, V[[a, b]].mean(0) * 1.3])
    return V, np.vstack([F, [[b, a, len(V) - 1]]])             # edge (a, b) now in 3 faces


def _degenerate():
    V, F = small_template()
    V = V.copy()
    a, b, c = F[5]
    V[c] = 0.5 * (V[a] + V[b])                                    # face 5 has zero area
    return V, F


def _run_inputs(tmp: Path) -> Path:
    root = tmp / "data"
    write_run_inputs(root)
    return root


def _train(tmp: Path, *overrides: str, data_root: Path | None = None, out: Path | None = None):
    from benchmarks.train import train

    data_root = data_root or _run_inputs(tmp)
    out = out or tmp / "run"
    cfg = compose_cfg(["profile=test", f"paths.data={data_root}", "train.progress=false", *overrides], out_dir=out)
    return (lambda: train(cfg)), out


def _run_outputs(out: Path) -> list[Path]:
    return [out / "metrics.json", out / "timing.json", out / "run.json", out / "checkpoints"]


_TRAINED: dict[str, Path] = {}


def _trained_run(tmp_root: Path) -> tuple[Path, Path]:
    """A finished 1-epoch sis run on the fixture data (built once per session, copied per case)."""
    if "run" not in _TRAINED:
        base = tmp_root / "trained"
        call, out = _train(base, "train.epochs=1", data_root=_run_inputs(base), out=base / "run")
        call()
        _TRAINED.update(run=out, data=base / "data")
    return _TRAINED["run"], _TRAINED["data"]


def _copy_trained(tmp: Path) -> tuple[Path, Path]:
    run, data = _trained_run(tmp.parent)
    dst = tmp / "run"
    shutil.copytree(run, dst)
    return dst, data


def case_mismatched_checkpoint(tmp):
    from benchmarks.evaluate import evaluate

    run, data = _copy_trained(tmp)
    cfg = compose_cfg(["profile=test", f"paths.data={data}", "train.epochs=1", "train.lr=0.01"], out_dir=run)
    return (lambda: evaluate(cfg)), _run_outputs(run)


def case_corrupt_checkpoint(tmp):
    run, data = _copy_trained(tmp)
    last = run / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:200])
    call, _ = _train(tmp, "train.epochs=2", data_root=data, out=run)
    return call, _run_outputs(run)


def case_interrupted_before_checkpoint(tmp):
    from benchmarks.evaluate import evaluate

    run, data = _copy_trained(tmp)
    shutil.rmtree(run / "checkpoints")                 # killed during epoch 1: run.json says "running"
    (run / "metrics.json").unlink()
    cfg = compose_cfg(["profile=test", f"paths.data={data}", "train.epochs=1"], out_dir=run)
    return (lambda: evaluate(cfg)), _run_outputs(run)


def case_prepared_other_settings(tmp):
    import json

    root = _run_inputs(tmp)
    mpath = next((root / "prepared").iterdir()) / "manifest.json"
    manifest = json.loads(mpath.read_text())
    manifest["dataset"] = {"seed": 0, "root": "/where/the/downloads/were"}   # what prepare records
    mpath.write_text(json.dumps(manifest))
    call, out = _train(tmp, "dataset.seed=1", data_root=root)
    return call, _run_outputs(out)


def case_train_on_other_coma(tmp):
    """COMA prepared from one download, trained with dataset.root naming another (one more subject)."""
    from data_pipelines import hierarchy, parameterize

    write_coma(tmp / "coma", frames=3)
    base = ["dataset=coma", "dataset.size=full", f"paths.data={tmp / 'data'}"]
    _prepare(tmp, *base[:2], f"dataset.root={tmp / 'coma'}")()
    prep = tmp / "data" / "prepared" / "coma-full"
    parameterize.run(OmegaConf.create({"mesh": str(prep / "template.ply"), "out": str(tmp / "data" / "sphere" / "coma-full")}))
    hierarchy.run(str(prep / "template.ply"), str(tmp / "data" / "hierarchy" / "coma-full"))
    shutil.copytree(tmp / "coma", tmp / "other")
    shutil.copytree(tmp / "other" / "FaceTalk_170725_00137_TA", tmp / "other" / "FaceTalk_170809_00138_TA")
    call, out = _train(tmp, *base[:2], f"dataset.root={tmp / 'other'}", "method=sis", data_root=tmp / "data")
    return call, _run_outputs(out)


def case_experiment_sweep_mistyped(tmp):
    from data_pipelines.cli import override_error

    conf = tmp / "conf"
    shutil.copytree(REPO / "conf", conf)
    (conf / "experiment" / "typo.yaml").write_text(
        "# @package _global_\nhydra:\n  sweeper:\n    params:\n      train.lrr: 1e-4,1e-3\n")
    return (lambda: override_error("config", ["-m", "+experiment=typo"], conf)), []


def case_override(tmp, *overrides):
    from data_pipelines.cli import override_error

    return (lambda: override_error("config", list(overrides))), []


def _rename_frame(path: Path) -> None:
    path.rename(path.with_name(path.name.split(".")[0] + ".last.ply"))


def case_run_on_other_data(tmp):
    """The same config pointed (paths.data) at a dataset whose train split differs."""
    import json

    from data_pipelines.mesh_io import save_npy, sha256_file

    run, _ = _copy_trained(tmp)
    other = _run_inputs(tmp / "other")
    prep = next((other / "prepared").iterdir())
    save_npy(prep / "train.npy", np.load(prep / "train.npy") + np.float32(1e-3))
    manifest = json.loads((prep / "manifest.json").read_text())
    manifest["files"]["train.npy"] = sha256_file(prep / "train.npy")
    (prep / "manifest.json").write_text(json.dumps(manifest))
    call, _ = _train(tmp, "train.epochs=1", data_root=other, out=run)
    return call, _run_outputs(run)


def case_prepared_file_changed(tmp):
    """A prepared file edited in place after prepare (its manifest sha256 no longer holds)."""
    from data_pipelines.mesh_io import save_npy

    root = _run_inputs(tmp)
    prep = next((root / "prepared").iterdir())
    save_npy(prep / "test.npy", np.load(prep / "test.npy") + np.float32(1e-3))
    call, out = _train(tmp, data_root=root)
    return call, _run_outputs(out)

def case_hierarchy_changed_under_a_run(tmp):
    """A finished run re-scored after its hierarchy was rebuilt differently (one up-sampling weight)."""
    import scipy.sparse as sp

    from benchmarks.evaluate import evaluate

    run, data = _copy_trained(tmp)
    other = tmp / "data"
    shutil.copytree(data, other)
    up = next((other / "hierarchy").iterdir()) / "up_0.npz"
    M = sp.load_npz(up).tocsr()
    M.data[0] += 0.1
    sp.save_npz(up, M)
    cfg = compose_cfg(["profile=test", f"paths.data={other}", "train.epochs=1"], out_dir=run)
    return (lambda: evaluate(cfg)), _run_outputs(run)

def case_sphere_mismatch(tmp):
    from data_pipelines.prepared import save_npz_deterministic

    root = _run_inputs(tmp)
    sph = next((root / "sphere").iterdir()) / "sphere.npz"
    with np.load(sph) as z:
        d = {k: z[k][:500] for k in z.files}
    save_npz_deterministic(sph, **d)
    call, out = _train(tmp, data_root=root)
    return call, _run_outputs(out)


def _edit_sphere(tmp, **fields):
    from data_pipelines.prepared import save_npz_deterministic

    root = _run_inputs(tmp)
    sph = next((root / "sphere").iterdir()) / "sphere.npz"
    with np.load(sph) as z:
        d = {k: z[k] for k in z.files}
    d.update({k: f(d) for k, f in fields.items()})
    save_npz_deterministic(sph, **d)
    call, out = _train(tmp, data_root=root)
    return call, _run_outputs(out)


def case_sphere_of_another_template(tmp):
    from data_pipelines.mesh_io import read_mesh
    from data_pipelines.parameterize import sphere_template_checksum

    def other(d):
        V, F = read_mesh(next((tmp / "data" / "prepared").iterdir()) / "template.ply")
        return np.array(sphere_template_checksum(V + 1e-3, F))     # same counts, another template

    return _edit_sphere(tmp, template_checksum=other)


def case_sphere_of_other_parts(tmp):
    return _edit_sphere(tmp, part=lambda d: np.where(np.arange(len(d["part"])) < 40, d["part"].max() + 1, d["part"]))


def case_hierarchy_of_another_template(tmp):
    import json

    from data_pipelines.hierarchy import template_checksum
    from data_pipelines.mesh_io import read_mesh

    root = _run_inputs(tmp)
    levels = next((root / "hierarchy").iterdir()) / "levels.json"
    V, F = read_mesh(next((root / "prepared").iterdir()) / "template.ply")
    meta = json.loads(levels.read_text())
    meta["checksum"] = template_checksum(V + 1e-3, F)         # same counts, another template
    levels.write_text(json.dumps(meta))
    call, out = _train(tmp, data_root=root)
    return call, _run_outputs(out)


def case_read_only_results(tmp):
    ro = Path("/sys/sisbench-results")
    if not Path("/sys").is_dir() or os.access("/sys", os.W_OK) and _can_create(ro):
        pytest.skip("no read-only location to test with")
    call, out = _train(tmp, out=ro / "run")
    return call, [ro]


def _can_create(p: Path) -> bool:
    try:
        p.mkdir()
    except OSError:
        return False
    p.rmdir()
    return True


def case_perf_unknown_method(tmp):
    from benchmarks import perf

    out = tmp / "perf"
    return (lambda: perf.main.__wrapped__(["--methods", "sis,nope", "--out", str(out)])), [out]


def case_report_mixed_profiles(tmp):
    from benchmarks import report
    from test_report import make_fake_runs

    make_fake_runs(tmp / "runs")
    make_fake_runs(tmp / "runs", size="tiny", profile="test")
    out = tmp / "results"
    return (lambda: report.main(["--runs", str(tmp / "runs"), "--out", str(out)])), [out]


def case_evaluate_several_seeds(tmp):
    from benchmarks.evaluate import evaluate

    run, data = _copy_trained(tmp)
    cfg = compose_cfg(["profile=test", f"paths.data={data}", "train.epochs=1", "seeds=[2,3]"], out_dir=run)
    return (lambda: evaluate(cfg)), _run_outputs(run)


def case_report_data_of_other_parts(tmp):
    import json

    from benchmarks import report
    from test_report import make_fake_runs

    make_fake_runs(tmp / "runs", tmp / "data")
    m_path = next(p for p in sorted((tmp / "runs").rglob("metrics.json"))
                  if "super_resolution" in p.parts and "synth_body-small" in p.parts and "sis_local" in p.parts)
    m = json.loads(m_path.read_text())
    m.update(l2_mm_by_part={f"part{i}": 1.0 for i in range(10)}, variant="reference")
    m_path.write_text(json.dumps(m))
    out = tmp / "results"
    return (lambda: report.main(["--runs", str(tmp / "runs"), "--out", str(out), "--data", str(tmp / "data"),
                                 "--size", "small"])), [out]


def case_report_two_runs_one_row(tmp):
    import json

    from benchmarks import layout, report
    from test_report import make_fake_runs

    make_fake_runs(tmp / "runs")
    src = layout.run_dir(tmp / "runs", "quick", "synth_face", "small", "reconstruction", "sis", 2) / "metrics.json"
    dst = src.parent.parent / "seed3" / "metrics.json"
    dst.parent.mkdir()
    dst.write_text(json.dumps({**json.loads(src.read_text()), "seed": 3}))
    out = tmp / "results"
    return (lambda: report.main(["--runs", str(tmp / "runs"), "--out", str(out)])), [out]


CASES: dict[str, Case] = {
    "wrong_vertex_count": Case("prepare (COMA)", "a mesh with 40 vertices, template has 42",
        lambda t: _coma(t, lambda p: write_ply_file(p, small_template()[0][:40],
                                                    small_template()[1][(small_template()[1] < 40).all(axis=1)])),
        r"\.ply: field 'vertex' has 40 vertices, the template has 42 \(first mesh .*\); every mesh must have"),
    "other_triangles": Case("prepare (COMA)", "a mesh with the template's vertices but 4 faces fewer",
        lambda t: _coma(t, lambda p: write_ply_file(p, small_template()[0], small_template()[1][:-4])),
        r"\.ply: field 'face' holds other triangles than the template's \(76 faces, the template 80"),
    "truncated_face_block": Case("prepare (COMA)", "a binary .ply cut short in its face block",
        lambda t: _coma(t, lambda p: (write_ply_file(p, *small_template()), p.write_bytes(p.read_bytes()[:-9]))),
        r"\.ply: truncated PLY file \(\d+ bytes, face block needs \d+\)"),
    "quad_template": Case("parameterize", "an .obj template with a quad face (never triangulated silently)",
        lambda t: (_param(t, name="quad.obj"), (t / "quad.obj").write_text(
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 5\nf 1 2 3 4\n"))[0],
        r"quad\.obj: field 'face' is not triangular \(face 1 has 4 vertices\); triangulate the mesh first"),
    "nan_vertices": Case("prepare (COMA)", "a mesh with an Inf coordinate",
        lambda t: _coma(t, lambda p: write_ply_file(p, np.where(np.arange(42)[:, None] == 3, np.inf, small_template()[0]), small_template()[1])),
        r"\.ply: field 'vertex' has non-finite \(NaN/Inf\) coordinates"),
    "millimetres": Case("prepare (COMA)", "a mesh in millimetres among meshes in metres",
        lambda t: _coma(t, lambda p: write_ply_file(p, small_template()[0] * 1000, small_template()[1])),
        r"\.ply: field 'vertex' spans [\d.]+ \(bounding-box diagonal\), more than 10 m for one mesh; meshes are read "
        r"as metres .*: convert millimetres \(÷ 1000\) or centimetres \(÷ 100\) to metres"),
    "far_vertex": Case("prepare (COMA)", "a mesh with one vertex at 1e30",
        lambda t: _coma(t, lambda p: write_ply_file(p, np.where(np.arange(42)[:, None] == 3, 1e30, small_template()[0]), small_template()[1])),
        r"\.ply: field 'vertex' spans [\de+.]+ \(bounding-box diagonal\), more than 10 m"),
    "template_millimetres": Case("prepare (npy)", "a template.obj in millimetres",
        lambda t: (write_npy(t / "n"), __import__("trimesh").Trimesh(small_template()[0] * 1000, small_template()[1],
                   process=False).export(t / "n" / "template.obj"),
                   (_prepare(t, "dataset=npy", f"dataset.root={t / 'n'}", "dataset.size=full"), [t / "data"]))[2],
        r"npy: template .*template\.obj: field 'vertex' spans [\d.]+ \(bounding-box diagonal\), more than 10 m"),
    "template_repeated_vertex_face": Case("prepare (npy)", "a template.obj face naming a vertex twice (`f 1 1 3`)",
        lambda t: (write_npy(t / "n"), _obj_face(t / "n" / "template.obj", "f 1 1 3"),
                   (_prepare(t, "dataset=npy", f"dataset.root={t / 'n'}", "dataset.size=full"), [t / "data"]))[2],
        r"npy: template .*template\.obj: field 'face' has 1 faces with a repeated vertex, first face 0"),
    "obj_face_index_out_of_range": Case("parameterize", "an .obj face naming vertex 9999 of 5",
        lambda t: (_param(t, name="oob.obj"), (t / "oob.obj").write_text(
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 5\nf 1 2 9999\n"))[0],
        r"oob\.obj: field 'face': face 1 names vertex 9999 \(OBJ indices are 1-based\), the file has 5 vertices"),
    "corrupt_ply": Case("prepare (COMA)", "a .ply file of random bytes",
        lambda t: _coma(t, lambda p: p.write_bytes(np.random.default_rng(0).bytes(500))),
        r"\.ply: not a PLY file \(missing 'ply' magic or 'end_header'\)"),
    "labels_wrong_length": Case("prepare (COMA)", "dataset.labels with 41 entries for 42 vertices",
        lambda t: (np.save(t / "labels.npy", np.zeros(41, np.int64)), _coma(t, None, f"dataset.labels={t / 'labels.npy'}"))[1],
        r"labels\.npy: dataset\.labels has shape \(41,\), expected \(42,\)"),
    "truncated_hdf5": Case("prepare (DFAUST)", "registrations_f.hdf5 cut to 1,000 bytes",
        lambda t: (lambda p: (p.write_bytes(p.read_bytes()[:1000]),
                              (_prepare(t, "dataset=dfaust", f"dataset.root={t / 'df'}",
                                        "dataset.files=[registrations_f.hdf5]", "dataset.labels=null"), [t / "data"]))[1])(write_dfaust(t / "df")),
        r"registrations_f\.hdf5: cannot open HDF5 file \(truncated or corrupt\?\)"),
    "empty_split": Case("prepare (npy)", "test.npy with 0 meshes, dataset.split=given",
        lambda t: (write_npy(t / "n"), np.save(t / "n" / "test.npy", np.zeros((0, 42, 3), np.float32)),
                   (_prepare(t, "dataset=npy", f"dataset.root={t / 'n'}", "dataset.size=full"), [t / "data"]))[2],
        r"dataset\.split=given: the test split is empty"),
    "coma_name_without_frame": Case("prepare (COMA)", "a file named <expression>.last.ply (no frame number)",
        lambda t: _coma(t, _rename_frame), r"cheeks_in\.last\.ply: file name is not <expression>\.<frame number>\.ply "
                                            r"\(COMA's layout, e\.g\. cheeks_in\.000001\.ply\): its frame order is unknown"),
    "unknown_size": Case("prepare", "dataset.size=huge",
        lambda t: _coma(t, None, "dataset.size=huge"), r"dataset\.size='huge': unknown size \(use tiny, small or full\)"),
    "missing_mesh": Case("parameterize", "mesh=<a file that does not exist>",
        lambda t: _param(t, name="missing.ply"), r"missing\.ply: mesh file not found"),
    "non_manifold_template": Case("parameterize", "an edge shared by 3 faces",
        lambda t: _param(t, *_non_manifold()), r"non-manifold edges \(used by more than 2 faces\) at vertex pairs"),
    "genus_template": Case("parameterize", "a torus (genus 1) template",
        lambda t: _param(t, *_torus()), r"genus 1 \(χ = 0, 0 boundary loops\); only genus-0 parts"),
    "degenerate_faces": Case("parameterize", "a zero-area face",
        lambda t: _param(t, *_degenerate()), r"degenerate \(zero-area\) faces 5"),
    "pinched_loop": Case("parameterize", "two holes sharing one vertex (a pinched boundary loop)",
        lambda t: _param(t, *_hole_case("pinched_sphere")), r"part 0 \(component0\): boundary loop is not simple: it touches itself"),
    "self_touching_loop": Case("parameterize", "a slit whose two sides touch at one point (two vertices, one position)",
        lambda t: _param(t, *_hole_case("self_touching_slit")), r"part 0 \(component0\): boundary loop 0 is not simple: its edges"),
    "missing_prepared": Case("train", "paths.data without a prepared dataset",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, data_root=t / "empty")),
        r"prepared dataset not found \(cfg\.paths\.prepared\); build it with `python -m data_pipelines\.prepare"),
    "prepared_file_changed": Case("train", "a prepared test.npy edited in place after prepare",
        case_prepared_file_changed,
        r"test\.npy: sha256 [0-9a-f]{12}… does not match manifest field 'files' \([0-9a-f]{12}…\): the file changed "
        r"after prepare wrote it; re-run prepare"),
    "hierarchy_changed_under_a_run": Case("evaluate", "a finished run's hierarchy rebuilt with other weights",
        case_hierarchy_changed_under_a_run,
        r"run: holds a run trained on other data \(hierarchy differ from .*\); choose another hydra\.run\.dir"),
    "sphere_mismatch": Case("train", "sphere map of 500 vertices for a 540-vertex template",
        case_sphere_mismatch, r"sphere map has 500 vertices but the template in .* has 540"),
    "sphere_of_another_template": Case("train", "a sphere map whose template_checksum is another template's (same vertex count)",
        case_sphere_of_another_template,
        r"sphere\.npz: field 'template_checksum' is not the one of the template in .*; remove .* and build it with "
        r"`python -m data_pipelines\.parameterize"),
    "sphere_of_other_parts": Case("train", "a sphere map whose parts are not the template's (a stale map, built without labels)",
        case_sphere_of_other_parts,
        r"sphere\.npz: field 'part' splits the template into \d+ parts, not into the \d+ connected components of the "
        r"template in .* \(it has no labels\); remove .*sphere/synth_face-tiny and build it with `python -m data_pipelines\.parameterize"),
    "hierarchy_mismatch": Case("train", "a hierarchy whose checksum is another template's (same vertex count)",
        case_hierarchy_of_another_template,
        r"levels\.json: field 'checksum' is not the one of the template in .*; remove .*hierarchy/synth_face-tiny and build it with "
        r"`python -m data_pipelines\.hierarchy"),
    "sphere_map_mismatch": Case("train", "sphere_map=balanced on a sphere map built with map_method auto",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, "sphere_map=balanced")),
        r"sphere\.npz: field 'map_method' is 'auto' but the run's sphere_map is 'balanced'; build it with "
        r"`python -m data_pipelines\.parameterize .* map_method=balanced`"),
    "impossible_budget": Case("train", "params.budget=100 for sis",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, "params.budget=100")),
        r"params\.budget: 100 is below the smallest possible sis decoder"),
    "method_task_mismatch": Case("train", "method=bci task=reconstruction (bci reads the sparse input points)",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, "method=bci", "task=reconstruction")),
        r"method bci: does not do task=reconstruction \(its tasks: super_resolution\); use task=super_resolution"),
    "prepared_other_settings": Case("train", "data prepared with dataset.seed=0, run with dataset.seed=1",
        lambda t: case_prepared_other_settings(t),
        r"manifest\.json: prepared with other dataset settings \(dataset\.seed: 0 \(prepared\) vs 1 \(now\)\)"),
    "train_on_other_download": Case("train (COMA)", "dataset.root naming another download than the data was prepared from",
        case_train_on_other_coma, r"dataset\.root=.*other: not the data .*coma-full was prepared from \(8 sequences, "
                                  r"prepared from 6; new \['FaceTalk_170809_00138_TA/.*; build it with `python -m "
                                  r"data_pipelines\.prepare dataset=coma .*` \(or `dvc repro -f -s prepare@coma`: DVC does not hash the downloads\) into another paths\.data, "
                                  r"or point dataset\.root at the data it was prepared from"),
    "mistyped_key": Case("any entry point (CLI)", "train.epoch=1 (the key is train.epochs)",
        lambda t: case_override(t, "train.epoch=1"),
        r"train\.epoch=1: 'train\.epoch' is not a config key \(did you mean train\.epochs\?\); `--cfg job` prints every key"),
    "unknown_option": Case("any entry point (CLI)", "method=sys (no conf/method/sys.yaml)",
        lambda t: case_override(t, "method=sys"),
        r"method=sys: no method config named 'sys' \(did you mean sis\? available: bci, feastnet, .*, tdeform\)"),
    "not_a_number": Case("any entry point (CLI)", "train.lr=abc (train.lr holds a number)",
        lambda t: case_override(t, "train.lr=abc"), r"train\.lr=abc: train\.lr is a number \(its default: 0\.001\)"),
    "swept_value_not_a_number": Case("any entry point (CLI)", "-m method.latent=32,big (one value of a sweep)",
        lambda t: case_override(t, "-m", "method.latent=32,big"), r"method\.latent=big: method\.latent is a number \(its default: 64\)"),
    "swept_mistyped_key": Case("any entry point (CLI)", "-m train.lrr=1e-3,1e-2 (a sweep over a key that does not exist)",
        lambda t: case_override(t, "-m", "train.lrr=1e-3,1e-2"),
        r"train\.lrr=1e-3,1e-2: 'train\.lrr' is not a config key \(did you mean train\.lr\?\)"),
    "swept_key_of_one_method": Case("any entry point (CLI)", "-m method=sis,tdeform method.n_freqs=8 (TDeform has no n_freqs)",
        lambda t: case_override(t, "-m", "method=sis,tdeform", "method.n_freqs=8"),
        r"with method=tdeform: method\.n_freqs=8: 'method\.n_freqs' is not a config key"),
    "experiment_sweep_mistyped": Case("any entry point (CLI)", "-m +experiment=… with a mistyped key in its sweeper.params",
        case_experiment_sweep_mistyped, r"the experiment's sweeper\.params: train\.lrr=1e-4,1e-3: 'train\.lrr' is not a config key"),
    "run_on_other_data": Case("train (resume)", "a finished run's folder, same config, paths.data with another train split",
        case_run_on_other_data, r"run: holds a run trained on other data \(train\.npy differ from "),
    "unknown_precision": Case("train", "train.precision=fp8",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, "train.precision=fp8")),
        r"train\.precision='fp8': unknown value \(use one of fp32, bf16, auto\)"),
    "read_only_results": Case("train", "out_dir on a read-only file system",
        case_read_only_results, r"sisbench-results/run: results folder is not writable"),
    "corrupt_checkpoint": Case("train (resume)", "checkpoints/last.pt cut to 200 bytes",
        case_corrupt_checkpoint, r"last\.pt: cannot read checkpoint"),
    "mismatched_checkpoint": Case("evaluate", "checkpoint trained with train.lr=0.001, evaluated with 0.01",
        case_mismatched_checkpoint,
        r"best\.pt: checkpoint was written by a different config \(train\.lr: 0\.001 \(checkpoint\) vs 0\.01 \(now\)\)"),
    "interrupted_run": Case("evaluate", "run killed before its first checkpoint",
        case_interrupted_before_checkpoint, r"best\.pt: no checkpoint to evaluate; train first"),
    "evaluate_several_seeds": Case("evaluate", "seeds=[2,3] (evaluate re-scores one run folder)",
        case_evaluate_several_seeds, r"seeds=\[2, 3\]: evaluate one seed at a time \(seed=<k>, one of them\)"),
    "face_with_ten_parts": Case("train", "dataset.parts=10 on synth_face (data prepared without the key)",
        lambda t: (lambda c: (c[0], _run_outputs(c[1])))(_train(t, "dataset.parts=10")),
        r"dataset\.parts: synth_face parts are its 3 components; got 10 \(use null\)"),
    "report_data_of_other_parts": Case("report", "--data of the 6-part body for runs scored on 10 parts (the reference variant)",
        case_report_data_of_other_parts, r"--data .*data: .*synth_body-small/sphere\.npz has 2 parts and \d+ vertices, but "
                                         r".*sis_local.* was scored on 10 parts .*runs of variant=reference read their data "
                                         r"from data/reference"),
    "report_mixed_profiles": Case("report", "--runs holding quick- and test-profile runs",
        case_report_mixed_profiles, r"runs: holds runs of 2 profiles \(quick: 14 run\(s\), e\.g\. .*; test: 14 run\(s\).*\); "
                                    r"a report covers one: pass --profile <name> or --runs .*runs/<profile>"),
    "report_two_runs_one_row": Case("report", "seed2/ and seed3/ of one task/dataset/method, no multi-seed aggregate",
        case_report_two_runs_one_row, r"several runs of the same task/dataset/method \(reconstruction/synth_face/sis: "
                                      r".*seed2 \(size small, seed 2\), .*seed3 \(size small, seed 3\)\)"),
    "perf_unknown_method": Case("perf", "--methods sis,nope",
        case_perf_unknown_method, r"--methods: unknown method\(s\) nope"),
}


# ------------------------------------------------------------------------------------ checks


def snapshot(paths: list[Path]) -> dict:
    """Contents of the output paths (files: sha256; folders: every file under them; absent: None)."""
    out = {}
    for p in paths:
        if p.is_dir():   # empty folders (e.g. data/prepared/ created on the way) count as nothing
            out[str(p)] = {str(q.relative_to(p)): hashlib.sha256(q.read_bytes()).hexdigest()
                           for q in sorted(p.rglob("*")) if q.is_file() and q.name != "train.log"} or None
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = None
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_refused_with_its_message_and_no_output(name, tmp_path, capsys):
    case = CASES[name]
    call, outputs = case.setup(tmp_path)
    before = snapshot(outputs)
    with pytest.raises(UserError, match=case.message):
        call()
    assert snapshot(outputs) == before
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        report_user_errors(call)()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and re.search(case.message, err[0]), err
    assert snapshot(outputs) == before
    leftovers = [q for p in outputs for q in (p.parent.rglob(".*.tmp") if p.parent.exists() else [])]
    assert not leftovers, leftovers


# ------------------------------------------------------------------------------------ real CLI


def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=180)


def test_cli_user_error_is_one_line_exit_2(tmp_path):
    r = _cli(tmp_path, "benchmarks.train", "profile=test", f"paths.data={tmp_path / 'nowhere'}",
             f"hydra.run.dir={tmp_path / 'run'}")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert re.fullmatch(r"error: .*nowhere/prepared/synth_face-tiny: prepared dataset not found .*", last), last
    assert not (tmp_path / "run" / "metrics.json").exists() and not (tmp_path / "run" / "checkpoints").exists()
    # refused before training: no run-like folder (.hydra/ + train.log) is left for later tools to mistake
    assert not (tmp_path / "run").exists()


def test_refused_run_leaves_no_empty_folders_under_paths_runs_outside_the_cwd(tmp_path):
    """paths.runs outside the working directory: the run folder and the empty folders made for it
    (<profile>/<dataset>/<task>/<method>/) are removed up to paths.runs."""
    runs, cwd = tmp_path / "elsewhere" / "runs", tmp_path / "cwd"
    cwd.mkdir()
    r = _cli(cwd, "benchmarks.train", "profile=test", f"paths.data={tmp_path / 'nowhere'}", f"paths.runs={runs}")
    assert r.returncode == 2, r.stderr
    assert "prepared dataset not found" in r.stderr
    assert not runs.exists() or list(runs.iterdir()) == []


def test_cli_refused_run_folder_keeps_its_hydra_files(tmp_path):
    """A folder holding another config's run is refused before anything in it is rewritten —
    Hydra's .hydra/ files included (benchmarks.train writes them only once the folder is accepted)."""
    run, data = _copy_trained(tmp_path)
    hydra_dir = run / ".hydra"
    hydra_dir.mkdir()
    for name in ("config.yaml", "hydra.yaml", "overrides.yaml"):
        (hydra_dir / name).write_text(f"# the finished run's {name}\n")
    before = snapshot([run])
    r = _cli(tmp_path, "benchmarks.train", "profile=test", f"paths.data={data}", "train.epochs=1",
             "train.lr=0.01", f"hydra.run.dir={run}")
    assert r.returncode == 2, r.stderr
    assert "holds a finished run of a different config (train.lr: 0.001 (folder) vs 0.01 (now))" in r.stderr
    assert snapshot([run]) == before


@pytest.mark.parametrize("entry,args,message", [
    ("benchmarks.train", ["method=nope"], r"error: method=nope: no method config named 'nope' \(available: bci, .*\)"),
    ("benchmarks.train", ["train.epoch=1"], r"error: train\.epoch=1: 'train\.epoch' is not a config key \(did you mean "
                                            r"train\.epochs\?\)"),
    ("data_pipelines.prepare", ["dataset=coma", "dataset.roots=/x"], r"error: dataset\.roots=/x: 'dataset\.roots' is not "
                                                                     r"a config key \(did you mean dataset\.root"),
    ("data_pipelines.parameterize", ["mesh=x.ply", "out=y", "map_methd=balanced"], r"error: map_methd=balanced: .*did you "
                                                                                   r"mean map_method\?"),
])
def test_cli_mistyped_key_or_option_is_one_line_exit_2(tmp_path, entry, args, message):
    """Hydra would print its own lines, advising '+key=…' (append a key) for a typo; ours name the key."""
    r = _cli(tmp_path, entry, "profile=test", *args, f"hydra.run.dir={tmp_path / 'run'}") if entry != \
        "data_pipelines.parameterize" else _cli(tmp_path, entry, *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and re.fullmatch(message + ".*", lines[0]), r.stderr
    assert not (tmp_path / "run").exists()


def test_overrides_check_covers_hydra_keys_and_sweeps_and_leaves_hydras_flags(monkeypatch):
    import shutil

    from data_pipelines.cli import override_error

    override_error("config", ["--cfg", "job", "train.epoch=1"])          # Hydra's flags: its own handling
    override_error("config", ["hydra.run.dir=x", "+mine.key=1", "train.epochs=2", "~eval.dense"])
    slurm_sweep = ["-m", "+experiment=sweep_sis_lr_latent", "hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                   "train.lr=1e-3,1e-2", "seed=range(2,5)"]
    real_which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name: None if name == "sbatch" else real_which(name))
    with pytest.raises(UserError, match=r"hydra/launcher=slurm: no `sbatch` on PATH .* or use hydra/launcher=local_joblib"):
        override_error("config", slurm_sweep)                          # not on a cluster: before multirun.yaml is written
    monkeypatch.setattr(shutil, "which", lambda name: "/usr/bin/sbatch" if name == "sbatch" else real_which(name))
    override_error("config", slurm_sweep)                              # on a login node: goes on
    from benchmarks.rundata import check_data_present

    with pytest.raises(UserError, match=r"nodata/prepared/synth_face-full: prepared dataset not found .*build it with "
                                        r"`python -m data_pipelines\.prepare dataset=synth_face dataset\.size=full"):
        override_error("config", slurm_sweep + ["profile=paper", "paths.data=/nonexistent/nodata"], before_submit=check_data_present)
    override_error("config", ["-m", "+experiment=sweep_sis_lr_latent", "paths.data=/nonexistent/nodata"],
                   before_submit=check_data_present)                  # a local sweep: each job says it itself
    # every key, option and value of a sweep is checked before any job starts
    with pytest.raises(UserError, match=r"train\.lr=abc: train\.lr is a number"):
        override_error("config", ["-m", "train.lr=1e-3,abc"])
    with pytest.raises(UserError, match=r"eval\.dense=maybe: eval\.dense is a boolean"):
        override_error("config", ["eval.dense=maybe"])
    override_error("config", ["-m", "train.lr=1e-3,1e-2", "seed=range(2,5)", "task.noise=1.5", "task=super_resolution",
                              "eval.dense=false", "seeds=[2,3]", "train.lr_schedule=cosine", "method=sis,tdeform"])
    with pytest.raises(UserError, match=r"hydra/launcher=slurmm: no hydra/launcher config named 'slurmm' "
                                        r"\(did you mean slurm"):
        override_error("config", ["-m", "hydra/launcher=slurmm"])
    with pytest.raises(UserError, match=r"hydra\.launcher\.partitio=gpu: .*did you mean hydra\.launcher\.partition\?"):
        override_error("config", ["--multirun", "hydra/launcher=slurm", "hydra.launcher.partitio=gpu"])
    with pytest.raises(UserError, match=r"train\.epoch=1: .*did you mean train\.epochs"):    # beside a sweep
        override_error("config", ["-m", "train.lr=1e-3,1e-2", "train.epoch=1"])
    with pytest.raises(UserError, match=r"--cfg and --multirun: Hydra runs one of"):
        override_error("config", ["-m", "--cfg", "hydra"])


# ------------------------------------------------------------------------------------ table


def markdown_table(tmp: Path) -> str:
    rows = ["| # | stage | bad input | what the user sees (stderr, exit status 2) |", "|---:|---|---|---|"]
    for i, (name, case) in enumerate(CASES.items(), 1):
        d = tmp / name
        d.mkdir(parents=True)
        try:
            call, _ = case.setup(d)
            call()
            msg = "(no error!)"
        except UserError as exc:
            msg = "error: " + str(exc).replace(str(d), "<dir>").replace(str(tmp), "<dir>")
        except BaseException as exc:      # e.g. pytest.skip
            msg = f"({type(exc).__name__})"
        rows.append(f"| {i} | {case.stage} | {case.what} (`{name}`) | `` {msg.replace('|', '∣')} `` |")
    return "\n".join(rows)


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        print(markdown_table(Path(t)))
