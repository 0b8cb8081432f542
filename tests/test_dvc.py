"""dvc.yaml / params.yaml / .dvc/config: structure, no drift from conf/, the launcher, and a
no-change `dvc repro` on a reduced copy of the real pipeline with fake entry points."""
from __future__ import annotations

import configparser
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from benchmarks.stages import launch

REPO = Path(__file__).resolve().parents[1]
MATRIX = yaml.safe_load((REPO / "benchmarks/stages/matrix.yaml").read_text())["matrix"]
DVC = [sys.executable, "-m", "dvc"]
VALID = {
    "reconstruction": {"sis", "lsa_small", "feastnet", "tdeform"},
    "super_resolution": {"sis_local", "sis_wo_fusion", "bci"},
}


def _no_venv_env(env=None) -> dict:
    """``env`` without the venv: its bin/ off PATH, no VIRTUAL_ENV (as a shell that never activated it)."""
    env = dict(env if env is not None else os.environ)
    env.pop("VIRTUAL_ENV", None)
    venv_bins = {str(Path(sys.executable).parent), str(Path(sys.prefix) / "bin"), str(REPO / ".venv" / "bin")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and p not in venv_bins and not (Path(p) / "dvc").exists())
    return env


def _dvc(*args, cwd=REPO, env=None, check=True):
    res = subprocess.run(DVC + list(args), cwd=cwd, env=env, capture_output=True, text=True)
    if check and res.returncode != 0:
        raise AssertionError(f"dvc {' '.join(args)} failed:\n{res.stdout}\n{res.stderr}")
    return res


@pytest.fixture(scope="module")
def stage_names() -> list[str]:
    out = _dvc("stage", "list", "--name-only").stdout.split()
    assert out, "dvc stage list returned nothing"
    return out


def test_matrix_expands_to_valid_pairs_only(stage_names):
    trains = {n for n in stage_names if n.startswith("train_")}
    expected = {f"train_{task}@{ds}-{m}" for task, methods in VALID.items() for ds in ("synth_face", "synth_body")
                for m in methods}
    assert trains == expected
    assert {m for m in MATRIX["reconstruction_methods"]} == VALID["reconstruction"]
    assert {m for m in MATRIX["super_resolution_methods"]} == VALID["super_resolution"]
    for kind in ("prepare", "parameterize", "hierarchy", "count_params"):
        assert {n for n in stage_names if n.startswith(kind + "@")} == {f"{kind}@{d}" for d in MATRIX["datasets"]}
    assert "report" in stage_names


def test_stage_structure():
    spec = yaml.safe_load((REPO / "dvc.yaml").read_text())
    stages = spec["stages"]
    for name, st in stages.items():
        body = st.get("do", st)
        assert body["cmd"].startswith("sh benchmarks/stages/python -m "), name
        assert body.get("deps"), f"{name}: no deps"
        assert body.get("outs"), f"{name}: no outs"
        for dep in body["deps"]:
            if "${" not in dep and not dep.startswith(("data/", "runs/")):
                assert (REPO / dep).exists(), f"{name}: dependency {dep} does not exist"
        assert "params" in body, f"{name}: no params"
    for task in VALID:
        st = stages[f"train_{task}"]
        assert set(st["matrix"]) == {"dataset", "method"}
        (metric,) = st["metrics"]
        (path, opts), = metric.items()
        assert path.endswith("metrics.json") and opts["cache"] is False
        assert st["params"] == [{"params.yaml": None}], "train stages track all of params.yaml"
        assert f"conf/task/{task}.yaml" in st["deps"]
        # the layout of benchmarks/layout.py (a killed run resumes from the launcher's .inprogress/)
        assert st["outs"] == [f"${{paths.runs}}/${{profile_name}}/${{item.dataset}}-${{dataset.size}}/{task}/${{item.method}}"]
    rep = stages["report"]
    outs = {k: v for o in rep["outs"] for k, v in o.items()}
    plots = {k: v for o in rep["plots"] for k, v in o.items()}
    for path, opts in {**outs, **plots}.items():
        assert path.startswith("${paths.results}/") and opts["cache"] is False, path
    R = "${paths.results}"
    for stem in ("table1", "super_resolution"):
        for ext in ("csv", "md", "tex"):
            assert f"{R}/tables/{stem}.{ext}" in outs
    assert {f"{R}/tables/params.csv", f"{R}/tables/params.md"} <= set(outs)
    for fig in ("super_resolution", "ablation", "qualitative", "spherical"):
        assert f"{R}/plots/{fig}.png" in plots and f"{R}/plots/{fig}.pdf" in outs
    assert f"{R}/README.md" in outs


@pytest.mark.parametrize("profile,results", [("quick", "results"), ("test", "results/test"), ("paper", "results/paper")])
def test_results_are_scoped_by_profile(profile, results):
    """Only the quick profile (committed) writes results/; the others their own results/<profile>/."""
    assert launch.composed_params([f"profile={profile}"])["paths"]["results"] == results


def test_dvc_config_hydra():
    cp = configparser.ConfigParser()
    cp.read(REPO / ".dvc/config")
    assert cp["hydra"]["enabled"] == "true"
    assert cp["hydra"]["config_dir"] == "conf"
    assert cp["hydra"]["config_name"] == "config"


def test_params_yaml_is_the_default_composition():
    committed = yaml.safe_load((REPO / "params.yaml").read_text())
    composed = launch.composed_params()
    committed.pop("hydra", None)
    composed.pop("hydra", None)
    if committed != composed:
        flat_a, flat_b = launch._flat(committed), launch._flat(composed)
        diff = sorted(k for k in set(flat_a) | set(flat_b) if flat_a.get(k, "<absent>") != flat_b.get(k, "<absent>"))
        pytest.fail("params.yaml drifted from conf/ (regenerate: python -m benchmarks.stages.launch params): "
                    + ", ".join(f"{k}: {flat_a.get(k, '<absent>')!r} → {flat_b.get(k, '<absent>')!r}" for k in diff[:10]))


def test_dvc_compose_paper_profile(tmp_path):
    """What `dvc exp run -S profile=paper` writes (DVC's own compose function) is launchable."""
    out = launch.write_params(tmp_path / "params.yaml", ["profile=paper"])
    params = yaml.safe_load(out.read_text())
    assert params["profile_name"] == "paper" and params["dataset"]["size"] == "full"
    choices, changed = launch.user_overrides(params)
    assert choices["profile"] == "paper" and changed == {}


@pytest.mark.parametrize("profile", ["test", "quick", "paper"])
def test_data_paths_match_dvc_yaml(profile):
    """dvc.yaml's ${paths.data}/<kind>/<dataset>-${dataset.size} is what each run composes."""
    params = launch.composed_params([f"profile={profile}"])
    for ds in MATRIX["datasets"]:
        cfg = launch.compose([f"dataset={ds}", f"profile={profile}"])
        for kind in ("prepared", "sphere", "hierarchy"):
            assert str(cfg.paths[kind]) == f"{params['paths']['data']}/{kind}/{ds}-{params['dataset']['size']}"


def test_launcher_forwards_changed_leaves(tmp_path):
    params = launch.composed_params(["profile=test", "train.epochs=3", "method.fourier_scale=2pi", "dataset.size=full"])
    choices, changed = launch.user_overrides(params)
    assert choices["profile"] == "test"
    assert changed == {"train.epochs": 3, "method.fourier_scale": "2pi", "dataset.size": "full"}
    cmd, cfg = launch.build_command("train", {"dataset": "synth_body", "method": "sis", "task": "reconstruction"}, params)
    assert cmd[2:7] == ["benchmarks.train", "dataset=synth_body", "method=sis", "task=reconstruction", "profile=test"]
    assert {"train.epochs=3", "method.fourier_scale=2pi", "dataset.size=full"} <= set(cmd)
    assert cmd[-1] == "hydra.run.dir=" + str(Path("runs/test/synth_body-full/reconstruction/sis/seed2"))
    assert cfg.train.epochs == 3 and cfg.dataset.name == "synth_body" and cfg.dataset.size == "full"
    cmd, _ = launch.build_command("train", {"dataset": "synth_face", "method": "bci", "task": "super_resolution"}, params)
    assert not any(c.startswith("method.fourier_scale") for c in cmd), "BCI has no fourier_scale"
    cmd, _ = launch.build_command("hierarchy", {"dataset": "synth_face"}, params)
    assert cmd[2:] == ["data_pipelines.hierarchy", "mesh=data/prepared/synth_face-full/template.ply",
                       "out=data/hierarchy/synth_face-full"]


def test_launcher_drives_a_real_dataset(tmp_path, capsys):
    """`dvc exp run -S dataset=dfaust -S dataset.root=… -S dataset.labels=… -S 'dataset.part_names=[…]'`:
    the DFAUST items get the download keys (the base config's mandatory '???' is no obstacle); the
    other matrix datasets never get another dataset's downloads."""
    names = "[head,torso,left_arm,right_arm,left_hand,right_hand,left_leg,right_leg,left_foot,right_foot]"
    params = launch.composed_params(["dataset=dfaust", "profile=paper", "dataset.root=/d/dfaust",
                                     "dataset.labels=/d/parts.npy", f"dataset.part_names={names}"])
    choices, changed = launch.user_overrides(params)
    assert choices["dataset"] == "dfaust" and changed["dataset.root"] == "/d/dfaust"
    cmd, cfg = launch.build_command("prepare", {"dataset": "dfaust"}, params)
    assert {"dataset.root=/d/dfaust", "dataset.labels=/d/parts.npy", f"dataset.part_names={names}"} <= set(cmd)
    assert cfg.dataset.labels == "/d/parts.npy"
    for item in ({"dataset": "coma"}, {"dataset": "synth_body"}):
        capsys.readouterr()
        cmd, _ = launch.build_command("prepare", item, params)
        assert not any(c.startswith(("dataset.root", "dataset.labels", "dataset.part_names")) for c in cmd), cmd
        if item["dataset"] == "coma":
            assert "not passed to dataset=coma: dataset.root, dataset.labels, dataset.part_names" in capsys.readouterr().out
    # the mandatory root left unset: the stage gets no root and prepare names the key
    params = launch.composed_params(["dataset=coma", "profile=paper"])
    cmd, _ = launch.build_command("prepare", {"dataset": "coma"}, params)
    assert not any(c.startswith("dataset.root") for c in cmd)
    # several real datasets in one run: downloads.<dataset>.<key> → that dataset's dataset.<key> only
    params = launch.composed_params(["profile=paper", "downloads.coma.root=/d/coma", "downloads.dfaust.root=/d/dfaust",
                                     "downloads.dfaust.labels=/d/parts.npy", f"downloads.dfaust.part_names={names}"])
    cmd, _ = launch.build_command("prepare", {"dataset": "coma"}, params)
    assert "dataset.root=/d/coma" in cmd and not any(c.startswith(("dataset.labels", "downloads")) for c in cmd)
    cmd, cfg = launch.build_command("train", {"dataset": "dfaust", "method": "sis", "task": "reconstruction"}, params)
    assert {"dataset.root=/d/dfaust", "dataset.labels=/d/parts.npy", f"dataset.part_names={names}"} <= set(cmd)
    assert not any(c.startswith("downloads") for c in cmd) and cfg.dataset.root == "/d/dfaust"
    cmd, _ = launch.build_command("prepare", {"dataset": "synth_face"}, params)
    assert not any(c.startswith(("dataset.root", "downloads")) for c in cmd)
    params = launch.composed_params(["dataset=coma", "profile=paper", "dataset.root=/a", "downloads.coma.root=/b"])
    with pytest.raises(launch.UserError, match=r"dataset.root=/a and downloads.coma.root=/b name two places"):
        launch.build_command("prepare", {"dataset": "coma"}, params)


def test_sphere_map_flows_through_the_parameterize_stage():
    """`-S sphere_map=balanced`: the parameterize stage builds the balanced map (dvc.yaml lists the
    key as its parameter) and the train runs get the key (their run data check compares it)."""
    spec = yaml.safe_load((REPO / "dvc.yaml").read_text())
    assert "sphere_map" in spec["stages"]["parameterize"]["do"]["params"]
    default = launch.composed_params(["profile=test"])
    cmd, _ = launch.build_command("parameterize", {"dataset": "synth_body"}, default)
    assert cmd[-1] == "map_method=auto"
    params = launch.composed_params(["profile=test", "sphere_map=balanced"])
    cmd, _ = launch.build_command("parameterize", {"dataset": "synth_body"}, params)
    assert cmd[2] == "data_pipelines.parameterize" and cmd[-1] == "map_method=balanced"
    cmd, cfg = launch.build_command("train", {"dataset": "synth_body", "method": "sis", "task": "reconstruction"}, params)
    assert "sphere_map=balanced" in cmd and cfg.sphere_map == "balanced"


def test_launcher_rejects_inconsistent_params():
    params = launch.composed_params()
    params["paths"]["prepared"] = "somewhere/else"
    with pytest.raises(launch.UserError, match="paths.prepared"):
        launch.user_overrides(params)


@pytest.mark.parametrize("value", ["plain", "2pi", "1e3", "true", "null", "with space", "it's", "a=b", "10", ""])
def test_format_value_roundtrip(value):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_override(f"k={launch.format_value(value)}").value()
    assert parsed == value


# --------------------------------------------------------------------------------------------
# no-change repro on a reduced copy of the real pipeline
# --------------------------------------------------------------------------------------------
FAKE_PREPARE = '''
import json, sys
from pathlib import Path
import hydra
import numpy as np
from data_pipelines.mesh_io import write_ply

@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg):
    out = Path(cfg.paths.prepared)
    out.mkdir(parents=True, exist_ok=True)
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float) * 0.1
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    write_ply(out / "template.ply", V, F)
    (out / "manifest.json").write_text(json.dumps({"size": cfg.dataset.size, "seed": cfg.dataset.seed}))

if __name__ == "__main__":
    sys.argv += ["hydra.output_subdir=null", "hydra.run.dir=.", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled"]
    main()
'''
FAKE_PARAMETERIZE = '''
import json, sys
from pathlib import Path
import numpy as np
from data_pipelines.mesh_io import read_mesh
args = dict(a.split("=", 1) for a in sys.argv[1:])
V, F = read_mesh(args["mesh"])
out = Path(args["out"])
out.mkdir(parents=True, exist_ok=True)
np.savez(out / "sphere.npz", part=np.zeros(len(V), np.int64), sphere=V / np.linalg.norm(V, axis=1, keepdims=True),
         theta_phi=np.zeros((len(V), 2)))
(out / "quality.json").write_text(json.dumps([{"part": 0, "name": "component0", "vertices": len(V), "flips": 0}]))
'''
FAKE_HIERARCHY = '''
import json, sys
from pathlib import Path
args = dict(a.split("=", 1) for a in sys.argv[1:])
out = Path(args["out"])
out.mkdir(parents=True, exist_ok=True)
(out / "levels.json").write_text(json.dumps({"vertices": [6]}))
'''
FAKE_PARAMS = '''
import json
from pathlib import Path
import hydra

@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg):
    rows = [{"method": "sis", "decoder_params": 1000, "total_params": 2000, "target": 1000, "continuous": True,
             "count": cfg.params.count, "within_tolerance": True, "widths": {"width": 8}}]
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "params.json").write_text(json.dumps(rows))
    print(out / "params.json")

if __name__ == "__main__":
    main()
'''
FAKE_TRAIN = '''
import json, sys
from pathlib import Path
import hydra
from hydra.core.hydra_config import HydraConfig

@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg):
    out = Path(HydraConfig.get().runtime.output_dir)
    if cfg.train.lr >= 0.5:
        sys.exit("error: training diverged")
    per_mesh = [0.5, 0.7, 0.6]
    m = {"dataset": cfg.dataset.name, "size": cfg.dataset.size, "method": HydraConfig.get().runtime.choices.method,
         "task": cfg.task.name, "seed": cfg.seed, "l2_mm_mean": 0.6 + cfg.train.lr, "l2_mm_median": 0.6, "l2_mm_std": 0.08, "l2_mm_per_mesh": per_mesh,
         "decoder_params": 1000, "total_params": 2000, "continuous": True, "test_set_inference_s": 0.1,
         "profile": cfg.profile_name, "data": "procedural", "epochs": cfg.train.epochs}
    if cfg.task.name == "super_resolution":
        m["l2_mm_by_points"] = {"500": 0.9, "1000": 0.6, "1500": 0.5}
    (out / "metrics.json").write_text(json.dumps(m))
    (out / "checkpoints").mkdir(exist_ok=True)
    (out / "checkpoints" / "last.pt").write_bytes(b"fake")

if __name__ == "__main__":
    main()
'''


@pytest.fixture(scope="module")
def fake_pipeline(tmp_path_factory):
    """A copy of the real dvc.yaml, params.yaml, conf/, launcher and report with fake entry points
    and a reduced matrix (1 dataset, 1 method per task): 8 stages."""
    root = tmp_path_factory.mktemp("pipeline")
    for rel in ("dvc.yaml", ".dvcignore", ".dvc/config", ".dvc/.gitignore", "conf",
                "benchmarks/__init__.py", "benchmarks/report.py", "benchmarks/tables.py", "benchmarks/plots.py",
                "benchmarks/paper.py", "benchmarks/layout.py", "benchmarks/sweep_guard.py", "benchmarks/stages/__init__.py", "benchmarks/stages/launch.py",
                "benchmarks/stages/python", "benchmarks/stages/dvc", "benchmarks/stages/queue.py",
                "benchmarks/comparisons.py", "benchmarks/claims.py", "benchmarks/curves.py", "benchmarks/plots_compare.py",
                "data_pipelines/__init__.py", "data_pipelines/errors.py", "data_pipelines/mesh_io.py",
                "data_pipelines/sampling.py", "data_pipelines/sources/__init__.py"):
        src, dst = REPO / rel, root / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, dst)
    matrix = {"matrix": {**MATRIX, "datasets": ["synth_face"], "reconstruction_methods": ["sis"],
                         "super_resolution_methods": ["sis_local"]}}
    (root / "benchmarks/stages/matrix.yaml").write_text(yaml.safe_dump(matrix))
    # params.yaml freshly composed from conf/ (drift of the committed one is the drift test's job)
    launch.write_params(root / "params.yaml")
    for rel, text in (("data_pipelines/prepare.py", FAKE_PREPARE), ("data_pipelines/parameterize.py", FAKE_PARAMETERIZE),
                      ("data_pipelines/hierarchy.py", FAKE_HIERARCHY), ("benchmarks/train.py", FAKE_TRAIN),
                      ("benchmarks/params.py", FAKE_PARAMS)):
        (root / rel).write_text(text)
    spec = yaml.safe_load((root / "dvc.yaml").read_text())
    for st in spec["stages"].values():  # other code dependencies: empty stand-ins
        for dep in st.get("do", st)["deps"]:
            if "${" in dep or dep.startswith(("data/", "runs/")) or (root / dep).exists():
                continue
            if Path(dep).suffix:
                (root / dep).parent.mkdir(parents=True, exist_ok=True)
                (root / dep).write_text("")
            else:
                (root / dep).mkdir(parents=True)
                (root / dep / "__init__.py").write_text("")
    (root / ".venv").symlink_to(Path(sys.prefix))   # a fresh clone after `make install`
    (root / ".gitignore").write_text(".venv\n/runs/\n/data/\n")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "DVC_NO_ANALYTICS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    git = ["git", "-c", "user.email=test@example.invalid", "-c", "user.name=test"]
    subprocess.run(git + ["init", "-q"], cwd=root, check=True)
    subprocess.run(git + ["add", "-A"], cwd=root, check=True)
    subprocess.run(git + ["commit", "-qm", "fake pipeline"], cwd=root, check=True)
    first = _dvc("repro", cwd=root, env=env)
    return root, env, first


@pytest.mark.slow
def test_fake_pipeline_runs_end_to_end(fake_pipeline):
    root, env, first = fake_pipeline
    assert "Running stage 'report'" in first.stdout
    for rel in ("results/tables/table1.csv", "results/tables/super_resolution.md", "results/plots/spherical.png",
                "results/README.md", "results/tables/params.md", "results/runs/reconstruction/synth_face/sis/metrics.json",
                "results/runs/super_resolution/synth_face/sis_local/metrics.json", "dvc.lock"):
        assert (root / rel).is_file(), rel
    metrics = json.loads((root / "results/runs/reconstruction/synth_face/sis/metrics.json").read_text())
    assert metrics["profile"] == "quick"
    # the report regenerates from what results/ holds in git (published metrics + params), not the DVC cache
    assert len(list((root / "results/runs").glob("synth_face-*/params/params.json"))) == 1
    out = root / "regenerated"
    subprocess.run([sys.executable, "-m", "benchmarks.report", "--runs", "results/runs", "--out", str(out),
                    "--data", "data"], cwd=root, env=env, check=True, capture_output=True, text=True)
    for table in ("table1", "params", "super_resolution"):
        a, b = (pd.read_csv(d / f"tables/{table}.csv") for d in (out, root / "results"))
        pd.testing.assert_frame_equal(a.drop(columns=["run_dir"], errors="ignore"),
                                      b.drop(columns=["run_dir"], errors="ignore"))     # only where the runs lie differs


@pytest.mark.slow
def test_no_change_repro_runs_nothing(fake_pipeline):
    root, env, _ = fake_pipeline
    res = _dvc("repro", cwd=root, env=env)
    # no stage runs (how long the check takes depends on the machine's load: not asserted here)
    assert "Running stage" not in res.stdout, res.stdout
    assert "up to date" in res.stdout


@pytest.mark.slow
def test_param_change_reruns_train_not_data(fake_pipeline):
    """A changed key in params.yaml (what `dvc exp run -S train.epochs=3` writes) reruns the
    train stages, reaches the entry point as an override, and leaves the data stages alone."""
    root, env, _ = fake_pipeline
    launch.write_params(root / "params.yaml", ["train.epochs=3"])
    status = _dvc("status", "--json", cwd=root, env=env).stdout
    changed = set(json.loads(status))
    assert {"train_reconstruction@synth_face-sis", "train_super_resolution@synth_face-sis_local"} <= changed
    assert not any(s.startswith(("prepare", "parameterize", "hierarchy")) for s in changed), changed
    assert "count_params@synth_face" in changed  # budgets depend on params.yaml as a whole
    res = _dvc("repro", "--single-item", "train_reconstruction@synth_face-sis", cwd=root, env=env)
    assert "train.epochs=3" in res.stdout
    metrics = json.loads((root / "results/runs/reconstruction/synth_face/sis/metrics.json").read_text())
    assert metrics["epochs"] == 3


@pytest.mark.slow
def test_queued_dvc_sweep_is_aggregated(fake_pipeline, tmp_path):
    """`dvc exp run --queue -n <name> -S 'train.lr=a,b,c' <stage>` + `dvc queue start --wait` →
    three experiments, the command returning when they end, exit 1 naming the failed one;
    `benchmarks.report --dvc-sweep <name>` turns them into sweep_<name>.csv (one row per
    experiment × run the sweep reran, the swept key as a column, the failed one as `failed`)."""
    root, env, _ = fake_pipeline
    _dvc("exp", "run", "--queue", "-n", "lrq", "-S", "train.lr=0.01,0.0001,0.5",
         "train_reconstruction@synth_face-sis", cwd=root, env=env)
    # the venv NOT on PATH (nor activated): the wrapper finds it, and the workers find `dvc`
    bare = {**_no_venv_env(env)}
    res = subprocess.run(["sh", "benchmarks/stages/dvc", "queue", "start", "-j", "1", "--wait"], cwd=root,
                         env=bare, capture_output=True, text=True, timeout=600)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "queue: 2 of 3 experiment(s) succeeded, 1 failed" in res.stdout, res.stdout
    failed = [line for line in res.stderr.splitlines() if line.startswith("error: queued experiment")]
    assert len(failed) == 1 and failed[0].startswith("error: queued experiment lrq-3 (task ") and "failed" in failed[0]
    status = _dvc("queue", "status", cwd=root, env=bare).stdout
    assert sum("Success" in line and "lrq-" in line for line in status.splitlines()) == 2, status
    assert sum("Failed" in line and "lrq-3" in line for line in status.splitlines()) == 1, status
    out = tmp_path / "results"
    res = subprocess.run([sys.executable, "-m", "benchmarks.report", "--no-runs", "--dvc-sweep", "lrq",
                          "--out", str(out)], cwd=root, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    import pandas as pd
    df = pd.read_csv(out / "tables" / "sweep_lrq.csv")
    assert sorted(df["job"].unique()) == ["lrq-1", "lrq-2", "lrq-3"]
    assert df.set_index("job")["status"].to_dict() == {"lrq-1": "ok", "lrq-2": "ok", "lrq-3": "failed"}
    df = df[df["status"] == "ok"]
    assert sorted(df["train.lr"].unique()) == [0.0001, 0.01]
    assert list(df["run"]) == ["reconstruction/synth_face/sis"] * 2  # the SR run was not a target
    assert df.set_index("train.lr")["l2_mm_mean"].to_dict() == pytest.approx({0.01: 0.61, 0.0001: 0.6001})
    assert (out / "plots" / "sweep_lrq.png").is_file()
    res = subprocess.run([sys.executable, "-m", "benchmarks.report", "--no-runs", "--dvc-sweep", "nope",
                          "--out", str(tmp_path / "other")], cwd=root, env=env, capture_output=True, text=True)
    assert res.returncode == 2 and "no DVC experiment named 'nope'" in res.stderr and "lrq-1" in res.stderr
    assert not (tmp_path / "other").exists()


METHOD_MODULES = "methods, methods.sis, methods.sis_local, methods.lsa_small, methods.feastnet, methods.tdeform, methods.bci"
# what each stage's entry point imports at import time and loads while running (lazy imports included)
# (train: what load_run_data imports while running — the source check, the sphere map and hierarchy
# readers, the synthetic generator of the dense ground truth)
RUN_DATA = ("benchmarks.rundata, data_pipelines.prepare, data_pipelines.parameterize, data_pipelines.hierarchy, "
            "data_pipelines.sources.synthetic, data_pipelines.synthetic")
STAGE_IMPORTS = {
    "train_reconstruction": f"benchmarks.train, benchmarks.batches, benchmarks.fastpath, {METHOD_MODULES}, {RUN_DATA}",
    "train_super_resolution": f"benchmarks.train, benchmarks.batches, benchmarks.fastpath, {METHOD_MODULES}, {RUN_DATA}",
    "count_params": f"benchmarks.params, methods.context, data_pipelines.prepared, data_pipelines.hierarchy, "
                    f"data_pipelines.topology, data_pipelines.parameterize, data_pipelines.synthetic, {METHOD_MODULES}",
    "report": "benchmarks.report, benchmarks.comparisons, benchmarks.claims, benchmarks.curves, benchmarks.plots_compare, "
              "benchmarks.sweep_guard, data_pipelines.sampling, methods.budget",
}


def _has_code(path: Path) -> bool:
    """A module with more than a docstring (an ``__init__.py`` that only names its package is no dependency)."""
    import ast

    body = ast.parse(path.read_text()).body
    return any(not (isinstance(n, ast.Expr) and isinstance(getattr(n, "value", None), ast.Constant)) for n in body
               if not isinstance(n, (ast.ImportFrom,)) or n.module != "__future__")


@pytest.mark.parametrize("stage", sorted(STAGE_IMPORTS))
def test_stage_deps_cover_the_code_it_runs(stage):
    """Every module of this repo that a stage imports (the entry point at import time, the
    method and data code it loads while running) is a dependency of the stage, so editing it
    reruns them."""
    code = (f"import sys, json, {STAGE_IMPORTS[stage]}; "
            "print(json.dumps(sorted({m.__file__ for m in list(sys.modules.values()) if getattr(m, '__file__', None)})))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True).stdout
    venv = REPO / ".venv"
    mine = sorted(str(Path(f).resolve().relative_to(REPO)) for f in json.loads(out) if Path(f).is_absolute()
                  and Path(f).resolve().is_relative_to(REPO) and not Path(f).resolve().is_relative_to(venv)
                  and Path(f).suffix == ".py" and (Path(f).name != "__init__.py" or _has_code(Path(f))))
    spec = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"][stage]
    deps = spec.get("do", spec)["deps"]                  # foreach stages keep theirs under `do`
    missing = [f for f in mine if not any(f == d or f.startswith(d.rstrip("/") + "/") for d in deps)]
    assert mine and not missing, missing


def test_publish_metrics_publishes_the_qualitative_input(tmp_path, monkeypatch):
    """The train stage publishes each seed's metrics/timing and, for super-resolution, the first seed's
    qualitative.npz, so `benchmarks.report --runs <results>/runs` redraws plots/qualitative from git."""
    from benchmarks.stages import launch

    run = tmp_path / "runs" / "sis_local"
    metrics = {k: 1.0 for k in launch.REQUIRED_METRICS} | {"l2_mm_by_points": {}, "seeds": [3, 5]}
    for sub in ("", "seed3", "seed5"):
        (run / sub).mkdir(parents=True, exist_ok=True)
        (run / sub / "metrics.json").write_text(json.dumps(metrics))
        (run / sub / "qualitative.npz").write_bytes(f"npz of {sub or 'run'}".encode())
    monkeypatch.setattr(launch, "run_dir", lambda item, cfg: run)
    monkeypatch.setattr(launch, "results_dir", lambda cfg: tmp_path / "results")
    for task in ("super_resolution", "reconstruction"):
        dst = launch.publish_metrics({"task": task, "dataset": "synth_face", "method": "sis_local"}, None)
        assert sorted(p.relative_to(dst.parent).as_posix() for p in dst.parent.rglob("*") if p.is_file()) == (
            ["metrics.json", "seed3/metrics.json", "seed3/qualitative.npz", "seed5/metrics.json"]
            if task == "super_resolution" else ["metrics.json", "seed3/metrics.json", "seed5/metrics.json"])
    assert (tmp_path / "results/runs/super_resolution/synth_face/sis_local/seed3/qualitative.npz").read_bytes() == b"npz of seed3"
    single = tmp_path / "runs" / "single"                   # one seed: metrics, timing and qualitative beside each other
    single.mkdir()
    for name in ("metrics.json", "timing.json", "qualitative.npz"):
        (single / name).write_text(json.dumps({k: v for k, v in metrics.items() if k != "seeds"}) if name == "metrics.json" else name)
    monkeypatch.setattr(launch, "run_dir", lambda item, cfg: single)
    dst = launch.publish_metrics({"task": "super_resolution", "dataset": "synth_body", "method": "bci"}, None)
    assert sorted(p.name for p in dst.parent.iterdir()) == ["metrics.json", "qualitative.npz", "timing.json"]
    # published again from a one-seed run: the multi-seed publication's seed<k>/ folders do not stay
    dst = launch.publish_metrics({"task": "super_resolution", "dataset": "synth_face", "method": "sis_local"}, None)
    assert sorted(p.name for p in dst.parent.iterdir()) == ["metrics.json", "qualitative.npz", "timing.json"]
