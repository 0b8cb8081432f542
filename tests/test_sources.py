"""Real-format loaders on tiny fixture files written in exactly the real layouts.

The writers here are also used by test_prepare.py.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from data_pipelines.errors import UserError
from data_pipelines.sources import open_source
from data_pipelines.mesh_io import parse_ply, read_mesh

SUBJECTS = ["FaceTalk_170725_00137_TA", "FaceTalk_170728_03272_TA", "FaceTalk_170731_00024_TA"]
EXPRESSIONS = ["bareteeth", "cheeks_in"]


def small_template(subdivisions: int = 1):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.09)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def write_ply_file(path: Path, V, F, vertex_type: str = "float", ascii: bool = False) -> None:
    """A PLY as COMA ships them (binary little endian; float x/y/z; uchar/int face lists)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    head = f"ply\nformat {'ascii' if ascii else 'binary_little_endian'} 1.0\ncomment fixture\n" \
           f"element vertex {len(V)}\nproperty {vertex_type} x\nproperty {vertex_type} y\nproperty {vertex_type} z\n" \
           f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    if ascii:
        body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(V, dtype=np.float64).tolist())
        body += "".join(f"3 {a} {b} {c}\n" for a, b, c in np.asarray(F).tolist())
        path.write_text(head + body)
        return
    vt = "<f4" if vertex_type == "float" else "<f8"
    faces = np.empty(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, F
    path.write_bytes(head.encode() + np.asarray(V, dtype=vt).tobytes() + faces.tobytes())


def coma_mesh(V, s: int, e: int, t: int) -> np.ndarray:
    return V * (1 + 0.02 * s) + np.array([0.001 * e, 0.0, 0.002 * t]) + 0.003 * np.sin(5 * V[:, :1] + t)


def write_coma(root: Path, frames: int = 4, seed: int = 0) -> list[str]:
    """3 subjects × 2 expressions × ``frames`` frames, files created in shuffled order."""
    V, F = small_template()
    rels = [(s, e, t) for s in range(len(SUBJECTS)) for e in range(len(EXPRESSIONS)) for t in range(1, frames + 1)]
    for k in np.random.default_rng(seed).permutation(len(rels)):
        s, e, t = rels[k]
        ex = EXPRESSIONS[e]
        write_ply_file(root / SUBJECTS[s] / ex / f"{ex}.{t:06d}.ply", coma_mesh(V, s, e, t), F)
    return sorted(f"{SUBJECTS[s]}/{EXPRESSIONS[e]}/{EXPRESSIONS[e]}.{t:06d}.ply" for s, e, t in rels)


DFAUST_SEQS = {"50004_hips": 12, "50004_knees": 9, "50020_hips": 15, "50020_punching": 11}


def body_labels(V) -> np.ndarray:
    return (np.digitize(V[:, 2], [-0.03, 0.03]) * 2 + (V[:, 0] > 0)).astype(np.int64)  # 6 labels


def dfaust_frames(V, key: str, T: int) -> np.ndarray:
    """(T, V, 3) frames of a fixture sequence."""
    k = sum(map(ord, key)) % 7
    t = np.arange(T)[:, None, None]
    return (V[None] * (1 + 0.01 * k) + 0.004 * np.sin(0.5 * t + V[None, :, :1] * 10)).astype(np.float32)


def write_dfaust(root: Path, name: str = "registrations_f.hdf5", seqs=None, faces=True) -> Path:
    import h5py

    V, F = small_template()
    root.mkdir(parents=True, exist_ok=True)
    path = root / name
    with h5py.File(path, "w") as h:
        if faces:
            h["faces"] = F.astype(np.int32)
        for key, T in (seqs or DFAUST_SEQS).items():
            h[key] = dfaust_frames(V, key, T).transpose(1, 2, 0)  # stored (V, 3, T)
    return path


def write_npy(root: Path, n_train: int = 30, n_test: int = 6) -> None:
    import trimesh

    V, F = small_template()
    root.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(V, F, process=False).export(root / "template.obj")
    rng = np.random.default_rng(0)
    np.save(root / "train.npy", (V[None] + 0.001 * rng.standard_normal((n_train, len(V), 3))).astype(np.float64))
    np.save(root / "test.npy", (V[None] + 0.001 * rng.standard_normal((n_test, len(V), 3))).astype(np.float32))


def cfg(**kw):
    base = {"name": "x", "kind": "face", "size": "full", "template": None, "labels": None, "part_names": None}
    base.update(kw)
    return OmegaConf.create(base)


# --------------------------------------------------------------------------------------------- COMA

def test_coma_sorted_order_and_values(tmp_path):
    rels = write_coma(tmp_path / "coma")
    src = open_source(cfg(source="coma", root=str(tmp_path / "coma")))
    assert src.ids == rels
    assert len(src.sequence_names) == 6 and src.frame.tolist()[:4] == [0, 1, 2, 3]
    assert set(src.groups) == set(EXPRESSIONS)
    V, F = small_template()
    x = src.read(np.arange(len(src)))
    assert x.dtype == np.float32 and x.shape == (24, len(V), 3)
    s, e, t = 1, 1, 3
    k = rels.index(f"{SUBJECTS[s]}/{EXPRESSIONS[e]}/{EXPRESSIONS[e]}.{t:06d}.ply")
    np.testing.assert_allclose(x[k], coma_mesh(V, s, e, t), atol=1e-7)
    np.testing.assert_array_equal(src.F, F)
    prov = src.provenance()
    assert sorted(prov["inputs_sha256"]) == rels


def test_ply_reader_variants(tmp_path):
    V, F = small_template()
    write_ply_file(tmp_path / "d.ply", V, F, vertex_type="double")
    Vd, Fd = parse_ply((tmp_path / "d.ply").read_bytes(), "d.ply")
    np.testing.assert_array_equal(Vd, V)
    np.testing.assert_array_equal(Fd, F)
    write_ply_file(tmp_path / "a.ply", V, F, ascii=True)
    Va, Fa = parse_ply((tmp_path / "a.ply").read_bytes(), "a.ply")
    np.testing.assert_array_equal(Va, V)
    np.testing.assert_array_equal(Fa, F)
    with pytest.raises(UserError, match="malformed ASCII"):
        parse_ply((tmp_path / "a.ply").read_bytes()[:400], "a.ply")
    # vertex element after the face element → None (trimesh fallback)
    odd = b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nelement vertex 0\nproperty float x\nend_header\n"
    assert parse_ply(odd, "odd.ply") is None
    data = (tmp_path / "d.ply").read_bytes()
    with pytest.raises(UserError, match="truncated"):
        parse_ply(data[:200], "d.ply")
    # cut short in the face block (the vertex block whole), binary and ASCII
    with pytest.raises(UserError, match=r"d.ply: truncated PLY file \(\d+ bytes, face block needs"):
        parse_ply(data[:-7], "d.ply")
    text = (tmp_path / "a.ply").read_bytes()
    with pytest.raises(UserError, match=r"a.ply: truncated ASCII PLY face block"):
        parse_ply(text[:text.rindex(b"\n3 ", 0, len(text) - 2)], "a.ply")
    # extra vertex properties (normals, uchar colours) in another order, faces with a scalar after the list
    rec = np.zeros(len(V), dtype=[("nx", "<f4"), ("z", "<f4"), ("red", "u1"), ("x", "<f4"), ("y", "<f4")])
    rec["x"], rec["y"], rec["z"] = V.T
    frec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<u4", (3,)), ("flag", "u1")])
    frec["n"], frec["i"] = 3, F
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\nproperty float nx\nproperty float z\n"
            f"property uchar red\nproperty float x\nproperty float y\nelement face {len(F)}\n"
            "property list uchar uint vertex_indices\nproperty uchar flag\nend_header\n").encode()
    Vx, Fx = parse_ply(head + rec.tobytes() + frec.tobytes(), "x.ply")
    np.testing.assert_array_equal(Vx, V.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(Fx, F)
    # quads are refused, never triangulated (face order is part of the template)
    quad = b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n" \
           b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"
    with pytest.raises(UserError, match=r"q.ply: field 'face' is not triangular \(face 0 has 4 vertices\)"):
        parse_ply(quad, "q.ply")
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4 2\n")
    with pytest.raises(UserError, match=r"q.obj: field 'face' is not triangular \(face 1 has 4 vertices\)"):
        read_mesh(tmp_path / "q.obj")
    (tmp_path / "q.off").write_text("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    with pytest.raises(UserError, match=r"q.off: field 'face' is not triangular"):
        read_mesh(tmp_path / "q.off")


def test_coma_ascii_file_and_template_file(tmp_path):
    write_coma(tmp_path / "c", frames=1)
    V, F = small_template()
    one = tmp_path / "c" / SUBJECTS[0] / "bareteeth" / "bareteeth.000001.ply"
    write_ply_file(one, V + 0.5, F, ascii=True)
    write_ply_file(tmp_path / "tmpl.ply", V, F, vertex_type="double")
    src = open_source(cfg(source="coma", root=str(tmp_path / "c"), template=str(tmp_path / "tmpl.ply")))
    np.testing.assert_array_equal(src.template_V, V)
    np.testing.assert_allclose(src.read([0])[0], V + 0.5, atol=1e-6)


def test_coma_bad_inputs(tmp_path):
    with pytest.raises(UserError, match="dataset.root=.*folder not found"):
        open_source(cfg(source="coma", root=str(tmp_path / "missing")))
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="no meshes found"):
        open_source(cfg(source="coma", root=str(tmp_path / "empty")))
    rels = write_coma(tmp_path / "c", frames=2)
    V, F = small_template()
    bad = tmp_path / "c" / rels[5]
    write_ply_file(bad, V[:-2], F[(F < len(V) - 2).all(axis=1)])
    src = open_source(cfg(source="coma", root=str(tmp_path / "c")))
    with pytest.raises(UserError, match=f"{bad.name}: field 'vertex' has {len(V) - 2} vertices, the template has {len(V)}"):
        src.read(np.arange(len(src)))
    Vn = V.copy()
    Vn[3, 1] = np.nan
    write_ply_file(bad, Vn, F)
    with pytest.raises(UserError, match=f"{bad.name}: .*non-finite"):
        src.read(np.arange(len(src)))
    # a later frame cut short in its face block, or with other triangles: refused, naming it
    write_ply_file(bad, V, F)
    bad.write_bytes(bad.read_bytes()[:-5])
    with pytest.raises(UserError, match=f"{bad.name}: truncated PLY file .*face block needs"):
        src.read(np.arange(len(src)))
    write_ply_file(bad, V, F[:-4])
    with pytest.raises(UserError, match=f"{bad.name}: field 'face' holds other triangles than the template's"):
        src.read(np.arange(len(src)))
    write_ply_file(bad, V, np.roll(F[::-1], 1, axis=1))     # the same triangles, reordered and rotated: fine
    assert src.read(np.arange(len(src))).shape[0] == len(src)
    # the first file is read by the same reader: the same message for the same fault
    first = tmp_path / "c" / rels[0]
    write_ply_file(first, V, F)
    first.write_bytes(first.read_bytes()[:-5])
    with pytest.raises(UserError, match=f"{first.name}: truncated PLY file .*face block needs"):
        open_source(cfg(source="coma", root=str(tmp_path / "c")))
    write_ply_file(first, V, F)
    # macOS resource forks (._*.ply) are not meshes: skipped, as the peers' glob skips them
    (first.parent / ("._" + first.name)).write_bytes(b"\x00\x05\x16\x07")
    assert open_source(cfg(source="coma", root=str(tmp_path / "c"))).ids == rels
    # a name without a frame number: its place in time is unknown, refused by name
    odd = first.parent / f"{first.parent.name}.final.ply"
    write_ply_file(odd, V, F)
    with pytest.raises(UserError, match=rf"{odd}: file name is not <expression>.<frame number>.ply \(COMA's layout, "
                                        rf"e.g. {first.parent.name}.000001.ply\)"):
        open_source(cfg(source="coma", root=str(tmp_path / "c")))


def test_coma_frames_sort_by_number(tmp_path):
    """Unpadded frame numbers (a renamed tree) sort in time order, not as strings (1, 10, 11, 2, …);
    COMA's zero-padded names sort as before."""
    V, F = small_template()
    for t in (1, 2, 10, 11):
        write_ply_file(tmp_path / "c" / SUBJECTS[0] / "smile" / f"smile.{t}.ply", coma_mesh(V, 0, 0, t), F)
    src = open_source(cfg(source="coma", root=str(tmp_path / "c")))
    assert [i.rsplit("/", 1)[1] for i in src.ids] == ["smile.1.ply", "smile.2.ply", "smile.10.ply", "smile.11.ply"]
    np.testing.assert_allclose(src.read([2])[0], coma_mesh(V, 0, 0, 10), atol=1e-7)


def test_coma_extension_in_any_case(tmp_path):
    """A ``.PLY`` file (or a folder of them) is a mesh like a ``.ply``, in the same sorted place; one
    frame twice (``.ply`` beside ``.PLY``) is refused, naming both files."""
    rels = write_coma(tmp_path / "c", frames=3)
    V, F = small_template()
    up = rels[4][:-4] + ".PLY"
    (tmp_path / "c" / rels[4]).rename(tmp_path / "c" / up)
    folder = f"{SUBJECTS[2]}/{EXPRESSIONS[1]}"
    for r in rels:
        if r.startswith(folder + "/"):
            (tmp_path / "c" / r).rename(tmp_path / "c" / (r[:-4] + ".Ply"))
    want = [up if r == rels[4] else r[:-4] + ".Ply" if r.startswith(folder + "/") else r for r in rels]
    src = open_source(cfg(source="coma", root=str(tmp_path / "c")))
    assert src.ids == want and len(src) == 18
    np.testing.assert_allclose(src.read([4])[0], coma_mesh(V, 0, 1, 2), atol=1e-7)
    write_ply_file(tmp_path / "c" / rels[4], V, F)          # bareteeth... .ply beside its .PLY
    with pytest.raises(UserError, match=rf"{tmp_path / 'c' / rels[4]}: frame 2 of {SUBJECTS[0]}/{EXPRESSIONS[1]} again "
                                        rf"\(also {tmp_path / 'c' / up}\); each frame once"):
        open_source(cfg(source="coma", root=str(tmp_path / "c")))


def test_coma_empty_expression_folder_is_refused(tmp_path):
    rels = write_coma(tmp_path / "c", frames=2)
    folder = tmp_path / "c" / SUBJECTS[1] / EXPRESSIONS[0]
    for r in rels:
        if r.startswith(f"{SUBJECTS[1]}/{EXPRESSIONS[0]}/"):
            (tmp_path / "c" / r).unlink()
    (folder / "._bareteeth.000001.ply").write_bytes(b"\x00\x05\x16\x07")   # a resource fork is not a mesh
    (folder / "bareteeth.000001.obj").write_text("v 0 0 0\n")                 # nor is another format
    with pytest.raises(UserError, match=rf"^{folder}: expression folder holds no meshes \(expected bareteeth.<frame>.ply "
                                        rf"files under dataset.root={tmp_path / 'c'}\); the interpolation split counts "
                                        r"meshes by position, so restore its meshes or remove the folder$"):
        open_source(cfg(source="coma", root=str(tmp_path / "c")))
    (tmp_path / "c" / SUBJECTS[2] / "mouth_up").mkdir()
    with pytest.raises(UserError, match=rf"^{folder}: .* \(and 1 more: {SUBJECTS[2]}/mouth_up\); "):
        open_source(cfg(source="coma", root=str(tmp_path / "c")))
    shutil.rmtree(folder)
    (tmp_path / "c" / SUBJECTS[2] / "mouth_up").rmdir()
    (tmp_path / "c" / "__MACOSX" / SUBJECTS[0]).mkdir(parents=True)           # macOS zip leftovers: skipped
    # folders two levels down that are no sequence of the release (a peer's processed arrays): ignored
    (tmp_path / "c" / "preprocessed" / "points_train").mkdir(parents=True)
    np.save(tmp_path / "c" / "preprocessed" / "points_train" / "0.npy", np.zeros(3))
    (tmp_path / "c" / SUBJECTS[0] / "renders").mkdir()
    assert len(open_source(cfg(source="coma", root=str(tmp_path / "c")))) == 10


def test_coma_release_coverage(tmp_path):
    """Subsets of the release's 12 subjects × 12 expressions are allowed, with a warning that lists what
    is missing; the complete release gets none, and keeps the sorted order."""
    from data_pipelines.sources.coma import RELEASE_EXPRESSIONS, RELEASE_SUBJECTS
    from data_pipelines.synthetic.face import EXPRESSIONS as SYNTH_EXPRESSIONS

    assert sorted(SYNTH_EXPRESSIONS) == list(RELEASE_EXPRESSIONS) and len(RELEASE_SUBJECTS) == 12
    assert SUBJECTS == list(RELEASE_SUBJECTS[:3])
    V, F = small_template()
    rels = []
    for s, subject in enumerate(RELEASE_SUBJECTS):
        for e, ex in enumerate(RELEASE_EXPRESSIONS[::-1]):    # created out of order
            rels.append(f"{subject}/{ex}/{ex}.000001.ply")
            write_ply_file(tmp_path / "full" / rels[-1], coma_mesh(V, s, e, 1), F)
    src = open_source(cfg(source="coma", root=str(tmp_path / "full")))
    assert src.ids == sorted(rels) and src.coverage_warning() is None
    c = src.provenance()["coverage"]
    assert c["subjects"] == list(RELEASE_SUBJECTS) and c["expressions"] == list(RELEASE_EXPRESSIONS)
    assert not (c["missing_subjects"] or c["missing_expressions"] or c["missing_sequences"] or c["not_in_release"])

    write_coma(tmp_path / "c", frames=1)
    shutil.rmtree(tmp_path / "c" / SUBJECTS[1])                           # a whole subject gone
    shutil.rmtree(tmp_path / "c" / SUBJECTS[2] / "cheeks_in")             # and one sequence
    src = open_source(cfg(source="coma", root=str(tmp_path / "c")))
    c = src.coverage()
    assert c["subjects"] == [SUBJECTS[0], SUBJECTS[2]] and c["expressions"] == EXPRESSIONS
    assert c["missing_subjects"] == [n for n in RELEASE_SUBJECTS if n not in (SUBJECTS[0], SUBJECTS[2])]
    assert c["missing_expressions"] == list(RELEASE_EXPRESSIONS[2:]) and c["not_in_release"] == []
    assert c["missing_sequences"] == [f"{SUBJECTS[2]}/cheeks_in"]
    assert src.coverage_warning() == (
        f"dataset.root={tmp_path / 'c'}: not the full COMA release (12 subjects x 12 expressions): missing 10 of 12 "
        f"subjects {c['missing_subjects']}; missing 10 of 12 expressions {c['missing_expressions']}; missing 1 "
        f"<subject>/<expression> folder(s) ({SUBJECTS[2]}/cheeks_in) (2 subjects, 2 expressions found, recorded in "
        "manifest.json provenance.coverage); the interpolation split counts meshes by position, so its test set is "
        "not the peers'")
    write_ply_file(tmp_path / "c" / "someone" / "smile" / "smile.000001.ply", V, F)
    assert "; names not in the release ['someone', 'smile'] (" in open_source(cfg(source="coma", root=str(tmp_path / "c"))).coverage_warning()


# ------------------------------------------------------------------------------------------- DFAUST

def dcfg(root, **kw):
    return cfg(source="dfaust", kind="body", root=str(root), files=["registrations_f.hdf5"], **kw)


def test_dfaust_layout_transpose_and_streaming(tmp_path):
    write_dfaust(tmp_path)
    V, F = small_template()
    np.save(tmp_path / "labels.npy", body_labels(V))
    src = open_source(dcfg(tmp_path, labels=str(tmp_path / "labels.npy")))
    keys = sorted(DFAUST_SEQS)
    assert src.sequence_names == keys and len(src) == sum(DFAUST_SEQS.values())
    assert src.ids[0] == f"{keys[0]}/000000"
    assert sorted(set(src.groups)) == ["hips", "knees", "punching"]
    np.testing.assert_array_equal(src.F, F)
    assert src.labels.shape == (len(V),) and src.labels.dtype == np.int64
    # a read that crosses sequences with gaps
    idx = np.array([0, 3, 11, 12, 14, 30, 40])
    x = src.read(idx)
    want = np.concatenate([dfaust_frames(V, k, DFAUST_SEQS[k]) for k in keys])[idx]
    np.testing.assert_array_equal(x, want)
    np.testing.assert_array_equal(src.template_V, want[0].astype(np.float64))
    src.close()


def test_dfaust_bad_inputs(tmp_path):
    V, F = small_template()
    with pytest.raises(UserError, match="registrations_f.hdf5: DFAUST file not found"):
        open_source(dcfg(tmp_path))
    # truncated file
    p = write_dfaust(tmp_path / "t")
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 3])
    with pytest.raises(UserError, match="registrations_f.hdf5"):
        s = open_source(dcfg(tmp_path / "t"))
        s.read(np.arange(len(s)))
    # missing faces key
    write_dfaust(tmp_path / "nf", faces=False)
    with pytest.raises(UserError, match="key 'faces' missing"):
        open_source(dcfg(tmp_path / "nf"))
    # wrong key name / wrong layout (T, V, 3 instead of V, 3, T)
    import h5py

    write_dfaust(tmp_path / "wk")
    with h5py.File(tmp_path / "wk" / "registrations_f.hdf5", "a") as h:
        h["poses"] = np.zeros((4, 72))
    with pytest.raises(UserError, match="unexpected key 'poses'"):
        open_source(dcfg(tmp_path / "wk"))
    write_dfaust(tmp_path / "wl")
    with h5py.File(tmp_path / "wl" / "registrations_f.hdf5", "a") as h:
        h["50099_hips"] = np.zeros((5, len(V), 3), np.float32)
    with pytest.raises(UserError, match="key '50099_hips' has shape"):
        open_source(dcfg(tmp_path / "wl"))
    # vertex count differs from the template
    write_dfaust(tmp_path / "vc")
    with h5py.File(tmp_path / "vc" / "registrations_f.hdf5", "a") as h:
        h["50099_hips"] = np.zeros((len(V) - 1, 3, 4), np.float32)
    s = open_source(dcfg(tmp_path / "vc"))
    with pytest.raises(UserError, match=f"key '50099_hips' has {len(V) - 1} vertices, the template has {len(V)}"):
        s.read(np.arange(len(s)))
    # faces out of range in the first of two files: that file is named, not the good one; 1-based hinted
    write_dfaust(tmp_path / "two")
    write_dfaust(tmp_path / "two", name="registrations_m.hdf5", seqs={"50002_hips": 3})
    with h5py.File(tmp_path / "two" / "registrations_f.hdf5", "a") as h:
        del h["faces"]
        h["faces"] = (F + 1).astype(np.int32)
    with pytest.raises(UserError, match=r"registrations_f.hdf5: key 'faces' indexes vertex 42 outside 0..41 \(1-based\?"):
        two = dcfg(tmp_path / "two")
        two.files = ["registrations_m.hdf5", "registrations_f.hdf5"]
        open_source(two)
    # NaN frame
    write_dfaust(tmp_path / "nan")
    with h5py.File(tmp_path / "nan" / "registrations_f.hdf5", "a") as h:
        d = h["50020_hips"]
        a = d[()]
        a[2, 1, 4] = np.inf
        d[...] = a
    s = open_source(dcfg(tmp_path / "nan"))
    with pytest.raises(UserError, match="key '50020_hips' frame 4: non-finite"):
        s.read(np.arange(len(s)))
    # labels of the wrong length
    write_dfaust(tmp_path / "lab")
    np.save(tmp_path / "lab" / "labels.npy", np.zeros(len(V) + 3, np.int64))
    with pytest.raises(UserError, match=r"labels.npy: dataset.labels has shape \(45,\), expected \(42,\)"):
        open_source(dcfg(tmp_path / "lab", labels=str(tmp_path / "lab" / "labels.npy")))
    # mandatory labels not set
    c = dcfg(tmp_path / "lab")
    c.labels = "???"
    with pytest.raises(UserError, match="dataset.labels is required"):
        open_source(c)


def test_dfaust_file_twice_or_key_in_two_files_is_refused(tmp_path):
    """The same file listed twice (by any name) or one ``<subject>_<sequence>`` in two files would put
    identical meshes in train and test: refused, naming the file(s), the key and dataset.files."""
    def dcfg(root, files):
        return cfg(source="dfaust", kind="body", root=str(root), files=files)

    write_dfaust(tmp_path)
    write_dfaust(tmp_path, name="registrations_m.hdf5", seqs={"50002_hips": 3, "50007_knees": 4})
    src = open_source(dcfg(tmp_path, ["registrations_f.hdf5", "registrations_m.hdf5"]))
    assert len(src) == sum(DFAUST_SEQS.values()) + 7 and src.sequence_names[-2:] == ["50002_hips", "50007_knees"]
    src.close()
    f = tmp_path / "registrations_f.hdf5"
    with pytest.raises(UserError, match=rf"^dataset.files: {f} is listed more than once \('registrations_f.hdf5' twice, "
                                        r"items 0 and 2\); its meshes would be counted twice and land in both train "
                                        r"and test: list each file once$"):
        open_source(dcfg(tmp_path, ["registrations_f.hdf5", "registrations_m.hdf5", "registrations_f.hdf5"]))
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.hdf5").symlink_to(f)
    for other in ("sub/../registrations_f.hdf5", "link.hdf5"):
        with pytest.raises(UserError, match=rf"^dataset.files: .*{other}.* is listed more than once \('registrations_f."
                                            rf"hdf5' and '{other}', items 0 and 1\)"):
            open_source(dcfg(tmp_path, ["registrations_f.hdf5", other]))
    write_dfaust(tmp_path, name="registrations_m.hdf5", seqs={"50002_hips": 3, "50020_hips": 5})
    m = tmp_path / "registrations_m.hdf5"
    with pytest.raises(UserError, match=rf"^{m}: key '50020_hips' is also in {f} \(dataset.files\): one sequence in two "
                                        r"files would be counted twice and land in both train and test; keep each "
                                        r"<subject>_<sequence> in one file$"):
        open_source(dcfg(tmp_path, ["registrations_f.hdf5", "registrations_m.hdf5"]))


# ---------------------------------------------------------------------------------------------- npy

def test_npy_given_split_and_bad_shapes(tmp_path):
    write_npy(tmp_path / "n")
    src = open_source(cfg(source="npy", root=str(tmp_path / "n")))
    assert len(src) == 36 and src.ids[30] == "test/000000"
    assert (src.given == "test").sum() == 6
    x = src.read(np.array([1, 31]))
    np.testing.assert_allclose(x[0], np.load(tmp_path / "n" / "train.npy")[1], atol=1e-7)
    V, _ = small_template()
    np.save(tmp_path / "n" / "test.npy", np.zeros((3, len(V) + 1, 3), np.float32))
    with pytest.raises(UserError, match=r"test.npy: meshes have 43 vertices, the template .* has 42"):
        open_source(cfg(source="npy", root=str(tmp_path / "n")))
    a = np.zeros((3, len(V), 3), np.float32)
    a[1, 0, 0] = np.nan
    np.save(tmp_path / "n" / "test.npy", a)
    s = open_source(cfg(source="npy", root=str(tmp_path / "n")))
    with pytest.raises(UserError, match="test.npy: row 1: field 'vertex' has non-finite"):
        s.read(np.arange(len(s)))
    c = cfg(source="npy", root="???")
    with pytest.raises(UserError, match="dataset.root is required"):
        open_source(c)
