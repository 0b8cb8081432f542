"""The tiny procedural templates parameterise in strict mode with 0 flipped faces (SPEC §2.1, §3.3).

Flips are counted exactly as ``parameterize`` validates them: det(s_i, s_j, s_k) ≤ 0 in face order
over every face of every closed part (template faces and hole-fill faces)."""
from __future__ import annotations

import numpy as np
import pytest

from data_pipelines.parameterize import parameterize
from data_pipelines.spherical import face_dets
from data_pipelines.synthetic import generate


@pytest.mark.parametrize("name,parts", [("synth_face", None), ("synth_body", 6), ("synth_body", 10)])
def test_tiny_template_maps_without_flips(name, parts):
    ds = generate(name, "tiny", 0) if parts is None else generate(name, "tiny", 0, parts=parts)
    p = parameterize(ds.template_V, ds.F, ds.labels, ds.part_names)  # strict: raises on any flip
    assert [q["name"] for q in p.quality] == ds.part_names
    for q, c in zip(p.quality, p.parts):
        det = face_dets(c.sphere, c.F)
        assert np.isfinite(c.sphere).all() and int((det <= 0).sum()) == 0 == q["flips"], q["name"]
        assert q["centroid_norm"] < 1e-8, q["name"]
    assert np.isfinite(p.sphere).all() and (p.part >= 0).all()
