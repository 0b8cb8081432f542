"""Prepared datasets end to end: every format, split rules, stats, memmaps, manifest, bad input."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from data_pipelines import prepared as prepared_mod
from data_pipelines import splits
from data_pipelines.errors import UserError
from data_pipelines.prepare import prepare
from data_pipelines.prepared import dense_ground_truth, load_prepared

sys.path.insert(0, str(Path(__file__).parent))
from test_sources import (  # noqa: E402
    DFAUST_SEQS, EXPRESSIONS, body_labels, coma_mesh, small_template, write_coma, write_dfaust, write_npy, write_ply_file,
)

REPO = Path(__file__).resolve().parents[1]
CONF = str(REPO / "conf")
FILES = {"train.npy", "val.npy", "test.npy", "template.ply", "stats.npz", "manifest.json"}


def make_cfg(tmp_path: Path, *overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose("config", overrides=[f"paths.data={tmp_path / 'data'}", *overrides])


def run(tmp_path, *overrides):
    return prepare(make_cfg(tmp_path, *overrides))


def leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(".")) if parent.exists() else []


# ----------------------------------------------------------------------------- fake generator

@dataclass
class FakeSynthetic:
    """A stand-in with the ``data_pipelines.synthetic`` contract: 4 sequences × 30 frames."""

    name: str
    seed: int

    def __post_init__(self):
        self.template_V, self.F = small_template()
        self.labels, self.part_names = None, []
        self.sequence_names = [f"id{k}/expr{k % 2}" for k in range(4)]
        self.frame_sequence = np.repeat(np.arange(4), 30).astype(np.int64)
        self.frame_index = np.tile(np.arange(30), 4).astype(np.int64)
        self.params = {"name": self.name, "seed": self.seed, "amplitude": 0.01}

    def _deform(self, P, i):
        s, t = self.frame_sequence[i], self.frame_index[i]
        w = np.linalg.norm(P - self.template_V[0], axis=1, keepdims=True)  # vertex 0 never moves
        return P + 0.01 * w * np.sin(0.2 * t + s + 7 * P[:, [1, 2, 0]])

    def frames(self, ids=None):
        ids = np.arange(120) if ids is None else np.asarray(ids)
        return np.stack([self._deform(self.template_V, int(i)) for i in ids]).astype(np.float32)

    def evaluate(self, frame_ids, face_ids, bary):
        P = np.einsum("qk,qkd->qd", np.asarray(bary, float), self.template_V[self.F[np.asarray(face_ids)]])
        return np.stack([self._deform(P, int(i)) for i in frame_ids])


@pytest.fixture
def fake_generator(monkeypatch):
    import data_pipelines.sources.synthetic as ss

    monkeypatch.setattr(ss, "generate", lambda name, size, seed, parts=None: FakeSynthetic(name, seed))


def test_prepare_synthetic_layout_stats_manifest_rerun(tmp_path, fake_generator):
    out = run(tmp_path, "dataset=synth_face", "dataset.size=tiny")
    assert out == tmp_path / "data" / "prepared" / "synth_face-tiny"
    assert {p.name for p in out.iterdir()} == FILES  # unlabelled: no labels.npy
    assert leftovers(out.parent) == []
    p = load_prepared(out, verify=True)
    m = p.manifest
    assert m["format_version"] == 1 and m["source"] == "synthetic" and m["kind"] == "face"
    assert m["sizes"] == {"train": 99, "val": 11, "test": 10}
    assert m["provenance"]["generator"]["params"]["amplitude"] == 0.01
    for s in ("train", "val", "test"):
        x = p.split(s)
        assert isinstance(x, np.memmap) and x.dtype == np.float32 and x.shape == (m["sizes"][s], 42, 3)
        idx = p.source_index(s)
        np.testing.assert_array_equal(np.asarray(x), FakeSynthetic("synth_face", 0).frames(idx))
        assert p.ids(s) == [f"id{i // 30}/expr{(i // 30) % 2}/{i % 30:06d}" for i in idx]
    # the test split is the runs rule, the union is everything
    gen = FakeSynthetic("synth_face", 0)
    want = np.flatnonzero(splits.runs_test(gen.frame_sequence, gen.frame_index, seed=0))
    np.testing.assert_array_equal(p.source_index("test"), want)
    allidx = np.concatenate([p.source_index(s) for s in ("train", "val", "test")])
    np.testing.assert_array_equal(np.sort(allidx), np.arange(120))
    # stats over train minus val, float64, std 0 → 1 (vertex 0 is fixed)
    tr = np.asarray(p.split("train"), dtype=np.float64)
    np.testing.assert_allclose(p.mean, tr.mean(0), rtol=0, atol=1e-7)
    sd = tr.std(0)
    sd[sd == 0] = 1
    np.testing.assert_allclose(p.std, sd, rtol=1e-5, atol=1e-9)
    assert np.all(p.std[0] == 1) and m["stats"]["std_zero_set_to_one"] == 3
    np.testing.assert_array_equal(p.template_V, gen.template_V)
    # checksums
    for name, digest in m["files"].items():
        from data_pipelines.mesh_io import sha256_file

        assert sha256_file(out / name) == digest
    assert set(m["files"]) == FILES - {"manifest.json"}
    # dense ground truth from the manifest's generator parameters
    fid = np.array([0, 5, 7])
    bary = np.array([[1, 0, 0], [0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3]])
    gt = dense_ground_truth(p, "test", fid, bary)
    assert gt.shape == (10, 3, 3) and gt.dtype == np.float64
    np.testing.assert_allclose(gt[:, 0], np.asarray(p.split("test"))[:, p.F[0, 0]], atol=1e-6)
    # byte-identical rerun
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    run(tmp_path, "dataset=synth_face", "dataset.size=tiny")
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    # a different seed changes the split; validation 'last' takes the tail of train
    out2 = run(tmp_path, "dataset=synth_face", "dataset.size=tiny", "dataset.val=last", "paths.prepared=${paths.data}/v")
    q = load_prepared(out2)
    tv = np.sort(np.concatenate([q.source_index("train"), q.source_index("val")]))
    np.testing.assert_array_equal(q.source_index("val"), tv[-11:])


def test_load_prepared_errors(tmp_path, fake_generator):
    out = run(tmp_path, "dataset=synth_face", "dataset.size=tiny")
    (out / "val.npy").unlink()
    with pytest.raises(UserError, match="val.npy: prepared dataset file missing"):
        load_prepared(out)
    out = run(tmp_path, "dataset=synth_face", "dataset.size=tiny")
    np.save(out / "test.npy", np.zeros((3, 42, 3), np.float32))
    with pytest.raises(UserError, match=r"test.npy: shape \(3, 42, 3\) dtype float32, expected \(10, 42, 3\)"):
        load_prepared(out)
    out = run(tmp_path, "dataset=synth_face", "dataset.size=tiny")
    a = np.load(out / "train.npy")
    a[0, 0, 0] += 1
    np.save(out / "train.npy", a)
    load_prepared(out)  # shapes fine
    with pytest.raises(UserError, match="train.npy: sha256 .* does not match"):
        load_prepared(out, verify=True)
    with pytest.raises(UserError, match="not found"):
        load_prepared(tmp_path / "nope")


# ----------------------------------------------------------------------------------- real formats

def test_prepare_coma_interpolation_sorted_and_extrapolation(tmp_path, capsys):
    rels = write_coma(tmp_path / "coma", frames=40, seed=1)  # 240 files, created in shuffled order
    out = run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.size=full")
    p = load_prepared(out, verify=True)
    test_ids = [r for i, r in enumerate(rels) if i % 100 < 10]
    assert p.ids("test") == test_ids and len(test_ids) == 30
    assert len(p.ids("val")) == 21 and len(p.ids("train")) == 189
    assert sorted(p.ids("train") + p.ids("val") + p.ids("test")) == rels
    V, F = small_template()
    k = 13  # recompute the fixture mesh of test row k from its id
    subj, ex, fname = p.ids("test")[k].split("/")
    s, e, t = sorted({r.split("/")[0] for r in rels}).index(subj), EXPRESSIONS.index(ex), int(fname.split(".")[1])
    np.testing.assert_allclose(p.split("test")[k], coma_mesh(V, s, e, t), atol=1e-6)
    np.testing.assert_array_equal(p.F, F)
    assert p.labels is None and p.manifest["split"]["method"] == "interpolation"
    assert sorted(p.manifest["provenance"]["inputs_sha256"]) == rels
    full = p
    # size tiny on real data: strided subsets of the full-size split (cap 200 meshes)
    capsys.readouterr()
    p = load_prepared(run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.size=tiny"))
    assert p.manifest["split"]["subset"]["stride"] == 2 and p.root.name == "coma-tiny"
    assert "dataset.size=tiny: 1 mesh in 2 of the full split" in capsys.readouterr().out   # said, not only in the manifest
    assert p.ids("test") == full.ids("test")[::2] and p.ids("train") == full.ids("train")[::2]
    assert len(p.ids("val")) == 9 and set(p.ids("val")) <= set(full.ids("val"))
    out = run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.size=full",
              "dataset.split=extrapolation", "dataset.test_expression=cheeks_in")
    p = load_prepared(out)
    assert len(p.ids("test")) == 120 and all("/cheeks_in/" in i for i in p.ids("test"))
    assert not any("/cheeks_in/" in i for i in p.ids("train") + p.ids("val"))


def test_prepare_dfaust_sequences_labels(tmp_path):
    write_dfaust(tmp_path / "df")
    V, _ = small_template()
    np.save(tmp_path / "labels.npy", body_labels(V))
    args = ("dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.size=full",
            "dataset.files=[registrations_f.hdf5]", f"dataset.labels={tmp_path / 'labels.npy'}")
    out = run(tmp_path, *args)
    p = load_prepared(out, verify=True)
    assert (out / "labels.npy").is_file() and p.labels.shape == (42,) and len(np.unique(p.labels)) == 6
    m = p.manifest
    assert m["split"]["method"] == "sequences" and m["split"]["ours"] and "ours" in m["split"]["note"]
    test_seqs = {i.split("/")[0] for i in p.ids("test")}
    train_seqs = {i.split("/")[0] for i in p.ids("train") + p.ids("val")}
    assert test_seqs and not (test_seqs & train_seqs)
    assert sum(m["sizes"].values()) == sum(DFAUST_SEQS.values())
    (key, digest), = m["provenance"]["inputs_sha256"].items()
    assert key.endswith("df/registrations_f.hdf5") and len(digest) == 64
    # parts=10 cannot come from 6 labels
    with pytest.raises(UserError, match=r"dataset.parts=10: the labels in .*labels.npy define 6 parts .*"
                                         r"use dataset.parts=null"):
        run(tmp_path, *args, "dataset.parts=10")
    # runs split on DFAUST
    p = load_prepared(run(tmp_path, *args, "dataset.split=runs"))
    ids = p.ids("test")  # 47 frames: one run of 10 consecutive frames of one sequence
    assert len(ids) == 10 and len({i.split("/")[0] for i in ids}) == 1
    frames = [int(i.split("/")[1]) for i in ids]
    assert frames == list(range(frames[0], frames[0] + 10))


def test_prepare_coma_subset_warns_and_records_coverage(tmp_path, capsys):
    """A subset of the release is prepared, with one warning line on stderr naming what is missing and
    the subjects/expressions found in the manifest; an empty expression folder is one error, exit 2,
    nothing written."""
    from data_pipelines.errors import report_user_errors
    from test_sources import SUBJECTS

    rels = write_coma(tmp_path / "coma", frames=3)
    capsys.readouterr()
    p = load_prepared(run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.size=full"))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: dataset.root={tmp_path / 'coma'}: not the full COMA release "
                                               "(12 subjects x 12 expressions): missing 9 of 12 subjects ['FaceTalk_170809"), err
    assert "missing 10 of 12 expressions ['eyebrow', 'high_smile'," in err[0]
    c = p.manifest["provenance"]["coverage"]
    assert c["subjects"] == SUBJECTS and c["expressions"] == EXPRESSIONS and len(c["missing_subjects"]) == 9
    assert sorted(p.ids("train") + p.ids("val") + p.ids("test")) == rels
    for r in rels[:3]:                       # the first subject's bareteeth folder emptied
        (tmp_path / "coma" / r).unlink()
    folder = tmp_path / "coma" / SUBJECTS[0] / "bareteeth"
    with pytest.raises(SystemExit) as exc:
        report_user_errors(run)(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "paths.data=" + str(tmp_path / "d2"))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {folder}: expression folder holds no meshes"), err
    assert not (tmp_path / "d2").exists()


def test_prepare_dfaust_file_twice_is_refused(tmp_path, capsys):
    from data_pipelines.errors import report_user_errors

    write_dfaust(tmp_path / "df")
    write_dfaust(tmp_path / "df", name="registrations_m.hdf5", seqs={"50002_hips": 3})
    V, _ = small_template()
    np.save(tmp_path / "labels.npy", body_labels(V))
    args = ("dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.size=full", f"dataset.labels={tmp_path / 'labels.npy'}")
    files = "dataset.files=[registrations_f.hdf5,registrations_f.hdf5,registrations_m.hdf5]"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        report_user_errors(run)(tmp_path, *args, files)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: dataset.files: {tmp_path / 'df' / 'registrations_f.hdf5'} is listed more than once "
                   "('registrations_f.hdf5' twice, items 0 and 1); its meshes would be counted twice and land in both "
                   "train and test: list each file once"]
    assert not (tmp_path / "data").exists()
    p = load_prepared(run(tmp_path, *args, "dataset.files=[registrations_f.hdf5,registrations_m.hdf5]"))
    assert sum(p.manifest["sizes"].values()) == sum(DFAUST_SEQS.values()) + 3
    assert capsys.readouterr().err == ""      # DFAUST: no coverage warning


def test_prepare_npy_given(tmp_path):
    write_npy(tmp_path / "n")
    out = run(tmp_path, "dataset=npy", f"dataset.root={tmp_path / 'n'}", "dataset.val=last")
    p = load_prepared(out, verify=True)
    assert p.ids("test") == [f"test/{i:06d}" for i in range(6)]
    assert p.ids("val") == [f"train/{i:06d}" for i in range(27, 30)]
    np.testing.assert_allclose(p.split("train"), np.load(tmp_path / "n" / "train.npy")[:27], atol=1e-7)
    assert p.split("train").dtype == np.float32


# ------------------------------------------------------------------ the run's raw data vs the prepared

def _check_source(tmp_path, out, *overrides):
    from data_pipelines.prepare import check_source_matches

    cfg = make_cfg(tmp_path, *overrides)
    check_source_matches(load_prepared(out), cfg.dataset, out, "build it with `prepare`")


def test_source_check_moved_data_passes_other_data_is_refused(tmp_path):
    write_coma(tmp_path / "coma", frames=3)
    args = ("dataset=coma", "dataset.size=full")
    out = run(tmp_path, *args, f"dataset.root={tmp_path / 'coma'}")
    _check_source(tmp_path, out, *args, f"dataset.root={tmp_path / 'coma'}")
    shutil.copytree(tmp_path / "coma", tmp_path / "moved")            # moved downloads: the same data
    _check_source(tmp_path, out, *args, f"dataset.root={tmp_path / 'moved'}")
    _check_source(tmp_path, out, *args)                               # no root given: prepared data as is
    # one more subject: other sequences
    other = tmp_path / "other"
    shutil.copytree(tmp_path / "coma", other)
    shutil.copytree(other / "FaceTalk_170725_00137_TA", other / "FaceTalk_170809_00138_TA")
    with pytest.raises(UserError, match=r"dataset.root=.*other: not the data .*coma-full was prepared from \(8 "
                                        r"sequences, prepared from 6; new \['FaceTalk_170809_00138_TA/.*manifest.json\); "
                                        r"build it with `prepare` into another paths.data, or point dataset.root at"):
        _check_source(tmp_path, out, *args, f"dataset.root={other}")
    # same files, one mesh moved by 1 mm: the last test row differs
    shutil.rmtree(other)
    shutil.copytree(tmp_path / "coma", other)
    p = load_prepared(out)
    last, row = p.ids("test")[-1], len(p.ids("test")) - 1
    V, F = small_template()
    write_ply_file(other / last, p.split("test")[row] + 0.001, F)
    with pytest.raises(UserError, match=rf"dataset.root=.*other: .*mesh '{last}' has other coordinates than row {row} "
                                        r"of test.npy"):
        _check_source(tmp_path, out, *args, f"dataset.root={other}")
    # the first mesh (the template) changed
    write_ply_file(other / p.ids("test")[0], p.split("test")[0] + 0.001, F)
    with pytest.raises(UserError, match=r"dataset.root=.*other: .*template \(first mesh .*bareteeth.000001.ply\): "
                                        r"other vertex coordinates than the prepared template.ply"):
        _check_source(tmp_path, out, *args, f"dataset.root={other}")
    # another template file
    V2 = V.copy()
    V2[0] += 0.01
    write_ply_file(tmp_path / "template.ply", V2, F)
    with pytest.raises(UserError, match=r"dataset.template=.*template.ply: not the data .*template \(dataset.template "
                                        r".*template.ply\): other vertex coordinates"):
        _check_source(tmp_path, out, *args, f"dataset.root={tmp_path / 'coma'}", f"dataset.template={tmp_path / 'template.ply'}")


def test_source_check_labels(tmp_path):
    write_dfaust(tmp_path / "df")
    V, _ = small_template()
    np.save(tmp_path / "labels.npy", body_labels(V))
    args = ("dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.size=full", "dataset.files=[registrations_f.hdf5]")
    out = run(tmp_path, *args, f"dataset.labels={tmp_path / 'labels.npy'}")
    _check_source(tmp_path, out, *args, f"dataset.labels={tmp_path / 'labels.npy'}")
    _check_source(tmp_path, out, *args)                               # labels not given: not compared
    other = body_labels(V)
    other[:3] = (other[:3] + 1) % 6
    np.save(tmp_path / "other.npy", other)
    with pytest.raises(UserError, match=r"dataset.labels=.*other.npy: not the data .*its part labels"):
        _check_source(tmp_path, out, *args, f"dataset.labels={tmp_path / 'other.npy'}")
    with pytest.raises(UserError, match=r"dataset.files=\['registrations_f.hdf5', 'registrations_m.hdf5'\]: not the "
                                        r"data .*dfaust-full was prepared from \(prepared from \['registrations_f.hdf5'\]"):
        _check_source(tmp_path, out, "dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.size=full")
    with pytest.raises(UserError, match=r"dataset.root=.*df2: folder not found"):
        _check_source(tmp_path, out, *args[:1], f"dataset.root={tmp_path / 'df2'}", *args[2:])
    # prepared with a template file, trained without naming it: the template is not compared
    V2 = V.copy()
    write_ply_file(tmp_path / "t.ply", V2 * 1.01, small_template()[1])
    out = run(tmp_path, *args, f"dataset.labels={tmp_path / 'labels.npy'}", f"dataset.template={tmp_path / 't.ply'}",
              "paths.data=" + str(tmp_path / "d2"))
    _check_source(tmp_path, out, *args, "paths.data=" + str(tmp_path / "d2"))



def test_labels_with_unused_ids_are_renumbered(tmp_path, capsys):
    """A segmentation whose ids skip values ({0, 1, 5}: common in real label files) is prepared as
    parts 0..P-1 in the order of the old ids, their names kept, with a warning saying so (it went
    through prepare and parameterize and then failed in training, naming no file)."""
    write_dfaust(tmp_path / "df")
    V, _ = small_template()
    gapped = body_labels(V) % 3
    gapped[gapped == 2] = 5
    np.save(tmp_path / "gapped.npy", gapped)
    args = ("dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.size=full",
            "dataset.files=[registrations_f.hdf5]", f"dataset.labels={tmp_path / 'gapped.npy'}", "dataset.parts=null")
    out = run(tmp_path, *args)
    err = capsys.readouterr().err
    assert f"warning: dataset.labels={tmp_path / 'gapped.npy'}: part ids [0, 1, 5] are renumbered 0..2" in err
    assert "ids [2, 3, 4] label no vertex" in err
    p = load_prepared(out)
    want = np.searchsorted([0, 1, 5], gapped)
    assert np.array_equal(p.labels, want)
    assert p.manifest["part_names"] == ["part0", "part1", "part5"]
    _check_source(tmp_path, out, *args)                               # the train-time check agrees, silently
    assert "warning" not in capsys.readouterr().err


# -------------------------------------------------------------------------------------- bad input

def test_bad_inputs_leave_nothing(tmp_path):
    prepared_dir = tmp_path / "data" / "prepared"
    # a failure while writing the first output: not even the prepared/ folder it would have made is left
    rels = write_coma(tmp_path / "coma", frames=3)
    write_ply_file(tmp_path / "coma" / rels[-1], small_template()[0] * np.nan, small_template()[1])
    with pytest.raises(UserError, match="non-finite"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}")
    assert not (tmp_path / "data").exists()
    shutil.rmtree(tmp_path / "coma")
    with pytest.raises(UserError, match="dataset.root is required"):
        run(tmp_path, "dataset=coma")
    with pytest.raises(UserError, match="dataset.root=.*folder not found"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'nowhere'}")
    rels = write_coma(tmp_path / "coma", frames=3)
    V, F = small_template()
    good = run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}")
    before = {f.name: f.read_bytes() for f in good.iterdir()}
    # NaN in the last mesh: fails after most of the folder was written → old folder kept, no temp left
    Vn = V.copy()
    Vn[1] = [np.inf, 0, 0]
    write_ply_file(tmp_path / "coma" / rels[-1], Vn, F)
    with pytest.raises(UserError, match=f"{rels[-1].split('/')[-1]}: field 'vertex' has non-finite"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}")
    assert {f.name: f.read_bytes() for f in good.iterdir()} == before
    assert leftovers(prepared_dir) == []
    # vertex count differs from the template
    write_ply_file(tmp_path / "coma" / rels[-1], V[:40], F[(F < 40).all(axis=1)])
    with pytest.raises(UserError, match="has 40 vertices, the template has 42"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "paths.prepared=${paths.data}/x")
    assert not (tmp_path / "data" / "x").exists() and leftovers(tmp_path / "data") == []
    write_ply_file(tmp_path / "coma" / rels[-1], V, F)
    # empty split, unknown option values
    with pytest.raises(UserError, match="dataset.split=given"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.split=given")
    with pytest.raises(UserError, match="dataset.split='bogus'"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.split=bogus")
    with pytest.raises(UserError, match="dataset.size='huge'"):
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", "dataset.size=huge")
    with pytest.raises(UserError, match=r"labels.npy: dataset.labels has shape \(41,\)"):
        np.save(tmp_path / "labels.npy", np.zeros(41, np.int64))
        run(tmp_path, "dataset=coma", f"dataset.root={tmp_path / 'coma'}", f"dataset.labels={tmp_path / 'labels.npy'}")
    # unknown dataset option / dataset: Hydra's own errors
    with pytest.raises((HydraException, OmegaConfBaseException), match="bogus_option"):
        make_cfg(tmp_path, "dataset=coma", "dataset.bogus_option=1")
    with pytest.raises(HydraException, match="no_such_dataset"):
        make_cfg(tmp_path, "dataset=no_such_dataset")
    # truncated HDF5
    p = write_dfaust(tmp_path / "df")
    p.write_bytes(p.read_bytes()[:1000])
    with pytest.raises(UserError, match="registrations_f.hdf5"):
        run(tmp_path, "dataset=dfaust", f"dataset.root={tmp_path / 'df'}", "dataset.files=[registrations_f.hdf5]",
            "dataset.labels=null")
    assert sorted(q.name for q in prepared_dir.iterdir()) == [good.name]


# ------------------------------------------------------------------------------------- entry point

def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "data_pipelines.prepare", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_exit_codes_and_clean_cwd(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    write_npy(tmp_path / "n")
    r = _cli(work, "dataset=npy", f"dataset.root={tmp_path / 'n'}", "dataset.size=full")
    assert r.returncode == 0, r.stderr
    assert "prepared data/prepared/npy-full" in r.stdout
    assert sorted(p.name for p in work.iterdir()) == ["data"]  # no outputs/, .hydra/, *.log
    assert sorted(p.name for p in (work / "data" / "prepared").iterdir()) == ["npy-full"]
    load_prepared(work / "data" / "prepared" / "npy-full", verify=True)
    r = _cli(work, "dataset=coma", f"dataset.root={tmp_path / 'missing'}")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == f"error: dataset.root={tmp_path / 'missing'}: folder not found"
    assert sorted(p.name for p in (work / "data" / "prepared").iterdir()) == ["npy-full"]


# ------------------------------------------------------------------------- real procedural datasets

@pytest.mark.slow
@pytest.mark.parametrize("name", ["synth_face", "synth_body"])
def test_prepare_real_synthetic_tiny(tmp_path, name):
    pytest.importorskip("data_pipelines.synthetic.face" if name == "synth_face" else "data_pipelines.synthetic.body")
    out = run(tmp_path, f"dataset={name}", "dataset.size=tiny")
    p = load_prepared(out, verify=True)
    n = sum(p.manifest["sizes"].values())
    assert n <= 200 and len(p.template_V) <= 600
    assert abs(p.manifest["sizes"]["test"] - 0.1 * n) <= 10
    assert (p.labels is not None) == (name == "synth_body")
    if name == "synth_body":
        assert len(np.unique(p.labels)) == 6 and len(p.part_names) == 6
    fid = np.arange(4)
    bary = np.tile([[1.0, 0, 0]], (4, 1))
    gt = dense_ground_truth(p, "val", fid, bary, rows=[0, 1])
    np.testing.assert_allclose(gt, np.asarray(p.split("val")[:2])[:, p.F[fid, 0]], atol=1e-5)
    # vertex order of template.ply = the generator's (rebuilt from the manifest by dense_ground_truth)
    np.testing.assert_array_equal(p.template_V, p._generator.template_V)
    with pytest.raises(UserError, match="only for synthetic"):
        q = prepared_mod.PreparedDataset(root=out, manifest={**p.manifest, "source": "coma"}, template_V=p.template_V,
                                         F=p.F, labels=None, mean=p.mean, std=p.std)
        dense_ground_truth(q, "test", fid, bary)


def test_a_killed_builds_temporary_is_removed_by_the_next_build(tmp_path):
    """atomic_dir: a temporary left by a writer that was killed (SIGKILL: no cleanup ran) is removed
    when the same folder is built again; one whose writer still runs is left alone."""
    import os
    import subprocess
    import sys

    from data_pipelines.mesh_io import atomic_dir

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".coma-full.{dead.pid}.abc123.tmp"
    live = tmp_path / f".coma-full.{os.getppid()}.def456.tmp"
    other = tmp_path / f".coma-small.{dead.pid}.x.tmp"
    for d in (stale, live, other):
        (d / "train.npy").parent.mkdir(parents=True)
        (d / "train.npy").write_bytes(b"partial")
    with atomic_dir(tmp_path / "coma-full") as out:
        (out / "manifest.json").write_text("{}")
    assert not stale.exists() and live.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == ["coma-full"]
    # the same for single files (atomic_path: checkpoints, metrics.json) a killed writer left
    # (a temporary names its writer's pid and machine: another machine's, e.g. a SLURM node writing to the
    # same shared folder, is never taken for a dead local writer)
    from data_pipelines.mesh_io import _host, atomic_path

    here = _host()
    stale_f, live_f = (tmp_path / f".metrics.json.{dead.pid}.{here}.q1.tmp",
                       tmp_path / f".metrics.json.{os.getppid()}.{here}.q2.tmp")
    remote_f = tmp_path / f".metrics.json.{dead.pid}.{here}x.q3.tmp"
    for f in (stale_f, live_f, remote_f):
        f.write_bytes(b"{")
    with atomic_path(tmp_path / "metrics.json") as tmp:
        assert tmp.name.startswith(f".metrics.json.{os.getpid()}.{here}.")
        tmp.write_text("{}")
    assert not stale_f.exists() and live_f.exists() and remote_f.exists()
    assert (tmp_path / "metrics.json").read_text() == "{}"


@pytest.mark.parametrize("kind, nominal", [("face", 5023), ("body", 6890)])
def test_npy_kind_sets_the_nominal_vertex_count(kind, nominal):
    """dataset=npy: dataset.kind picks the paper dataset whose vertex count scales the SR point counts."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base=None):
        cfg = compose("config", overrides=["dataset=npy", f"dataset.kind={kind}"])
    assert cfg.dataset.nominal_vertices == nominal
