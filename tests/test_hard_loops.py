"""Hard boundary loops (issue 9 items 1, 2): the filler never refuses a simple loop, the map picks
the patch, and every closed part maps with 0 flipped faces (template and fill faces); synth_face
has COMA's structure (inward-rolled lips, a flared saddle neck); loops that are not simple and
results that are not genus 0 are refused by name."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from data_pipelines.errors import UserError
from data_pipelines.hole_cases import (best_fit_projection, cases, pinched_sphere, polygon_is_simple, self_touching_slit,
                                      spiral_slot, thin_tube)
from data_pipelines.holes import FOLD_COS, fill_holes, loop_patches
from data_pipelines.parameterize import parameterize
from data_pipelines.spherical import face_dets
from data_pipelines.synthetic import generate
from data_pipelines.synthetic.face import MOUTH_DIR, NECK_AXIS
from data_pipelines.topology import boundary_loops, euler_characteristic, split_parts

CASES = {name: (V, F) for name, V, F in cases(("tiny", "small", "full"))}


@pytest.mark.parametrize("name", list(CASES))
def test_hard_loop_fills_and_maps_without_flips(name, capsys):
    V, F = CASES[name]
    V0, F0 = V.copy(), F.copy()
    p = parameterize(V, F, where=name)                         # strict: raises on any flipped face
    c, q = p.parts[0], p.quality[0]
    assert np.array_equal(c.V[:len(V)], V0) and np.array_equal(c.F[:len(F)], F0)   # originals first, unchanged
    assert euler_characteristic(c.F, len(c.V)) == 2 and not boundary_loops(c.F, len(c.V))
    det = face_dets(c.sphere, c.F)
    assert int((det[:len(F)] <= 0).sum()) == 0 and int((det[len(F):] <= 0).sum()) == 0, name
    assert q["flips"] == 0 and np.isfinite(q["angle_error_mean"])
    with capsys.disabled():
        print(f"\n[hard loops] {name}: fill {[x['method'] for x in q['fill_loops']]}, {q['fill_maps']} maps, "
              f"angle error {q['angle_error_mean']:.3f}°, fill {q['fill_seconds']:.2f} s, map {q['seconds']:.2f} s")


def test_hard_cases_are_hard():
    """Each constructed case has the property it stands for."""
    # spiral slot and thin tube: the loop's best-fit-plane projection overlaps itself
    for name in ("spiral slot", "thin tube", "coarse thin tube"):
        V, F = CASES[name]
        assert not polygon_is_simple(best_fit_projection(V[boundary_loops(F, len(V))[0]])), name
    # a self-overlapping projection is what the plain projection test sees, not a broken input
    assert polygon_is_simple(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
    assert not polygon_is_simple(np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))


@pytest.mark.parametrize("size", ["tiny", "small", "full"])
def test_synth_face_lips_roll_inward_and_neck_is_a_saddle(size):
    ds = generate("synth_face", size, 0)
    head = split_parts(ds.template_V, ds.F)[0]
    V, F = ds.template_V[head.vertices], head.faces
    mouth, neck = sorted(head.loops, key=lambda l: float(np.mean(V[l] @ NECK_AXIS)))   # neck: further down
    # mouth: COMA-sized (≈ 52 × 19 × 10 mm), lying ≥ 8 mm behind the lips' front; every membrane
    # patch across it folds
    box = np.ptp(V[mouth], 0)
    assert 0.045 < box[0] < 0.06 and 0.008 < box[1] < 0.025 and 0.005 < box[2] < 0.015, box
    he = {(int(a), int(b)): f for f, tri in enumerate(F) for a, b in zip(tri, np.roll(tri, -1))}
    nb = np.array([he[(int(a), int(b))] for a, b in zip(mouth, np.roll(mouth, -1))])
    n = np.cross(V[F[nb, 1]] - V[F[nb, 0]], V[F[nb, 2]] - V[F[nb, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # rolled in past 90°: along the mid lips the faces on the loop face backwards, into the head
    # (a flat slit's face forward: n · MOUTH_DIR ≈ 1)
    mid = np.abs(V[mouth, 0]) < 0.015                        # mid-lip (the corners roll less)
    assert (n[mid] @ MOUTH_DIR).mean() < -0.25, n[mid] @ MOUTH_DIR
    lips = np.linalg.norm(V - V[mouth].mean(0), axis=1) < 0.035
    assert (V[lips] @ MOUTH_DIR).max() - (V[mouth] @ MOUTH_DIR).mean() > 0.008
    pats = loop_patches(V, F, mouth)
    assert all(c["score"] < FOLD_COS for c in pats), [c["score"] for c in pats]   # the old filler refused it
    # neck: COMA-sized (≈ 207 × 47 × 131 mm) saddle: height along the neck axis rises and falls
    # twice around the loop (sides lower than front and back)
    box = np.ptp(V[neck], 0)
    assert 0.18 < box[0] < 0.21 and 0.035 < box[1] < 0.07 and 0.11 < box[2] < 0.15, box
    h = V[neck] @ NECK_AXIS
    ang = np.arctan2(V[neck] @ np.cross(NECK_AXIS, [1.0, 0.0, 0.0]), V[neck, 0])
    c2 = np.cos(2 * ang)
    assert np.corrcoef(h, c2)[0, 1] > 0.8 and np.ptp(h) > 0.01


# ----------------------------------------------------------------------------- bad input

def test_pinched_loop_refused_by_part():
    V, F = pinched_sphere()
    with pytest.raises(UserError, match=r"template: part 0 \(component0\): boundary loop is not simple: it touches itself"):
        parameterize(V, F)


def test_self_touching_loop_refused_by_part_and_loop():
    V, F = self_touching_slit()
    with pytest.raises(UserError, match=r"template: part 0 \(component0\): boundary loop 0 is not simple: its edges .* touch"):
        parameterize(V, F)


def test_not_genus_zero_after_filling_refused():
    t = trimesh.creation.torus(0.06, 0.02, 16, 8)
    V, F = np.asarray(t.vertices), np.asarray(t.faces, dtype=np.int64)
    F = F[1:]                                                    # a torus with a hole: 1 loop, genus 1
    with pytest.raises(UserError, match=r"my part: genus 1 after hole filling"):
        fill_holes(V, F, where="my part")


def test_fill_holes_never_refuses_a_folding_simple_loop():
    """The synth_face mouth: every candidate folds; fill_holes returns the least folded one."""
    V, F = CASES["synth_face tiny head"]
    Vc, Fc, info = fill_holes(V, F, return_info=True)
    assert any(x["folded"] for x in info["loops"])
    assert euler_characteristic(Fc, len(Vc)) == 2 and np.array_equal(Fc[:len(F)], F)


def test_constructors_are_open_genus_zero():
    for V, F in (spiral_slot(3), thin_tube(8)):
        (p,) = split_parts(V, F)
        assert p.genus == 0 and p.boundary_loops >= 1
