"""The paper's published numbers (Table I), printed beside ours in results/tables/table1.*.

Source: Z. Gao, "Learning Continuous Mesh Representation with Spherical Implicit Surface",
FG 2023, arXiv:2301.04695, Table I. Times are the paper's: inferring the whole test set on an
RTX 2080Ti + AMD 3700X. Parameter counts are the paper's rounded "K" values (decoder only, see
SPEC §4.8). These are measurements on the *real* COMA and DFAUST datasets; our procedural
datasets only play the same role (synth_face ↔ COMA, synth_body ↔ DFAUST), so the numbers are
context, not targets.
"""
from __future__ import annotations

from dataclasses import dataclass

CITATION = (
    'Z. Gao, "Learning Continuous Mesh Representation with Spherical Implicit Surface", '
    "FG 2023, arXiv:2301.04695, Table I"
)
HARDWARE = "RTX 2080Ti + AMD 3700X"

#: Our procedural dataset → the paper's dataset it stands in for.
PAPER_DATASET = {"synth_face": "COMA", "synth_body": "DFAUST"}
#: Our loader of the paper's own (licensed) dataset → that dataset.
REAL_DATASET = {"coma": "COMA", "dfaust": "DFAUST"}

#: Table I method order (rows) and display names.
TABLE1_METHODS = ("lsa_small", "feastnet", "tdeform", "sis")
METHOD_LABELS = {
    "lsa_small": "LSA-small",
    "feastnet": "FeaStNet",
    "tdeform": "TDeform",
    "sis": "SIS",
    "sis_local": "SIS (local)",
    "sis_wo_fusion": "SIS w/o fusion",
    "sis_wo_fusion_matched": "SIS w/o fusion (budget-matched)",
    "bci": "BCI",
}


@dataclass(frozen=True)
class PaperRow:
    dataset: str  # the paper's dataset (COMA | DFAUST)
    method: str  # our method key
    continuous: bool
    l2_mm: float
    time_s: float
    params: int  # the paper's rounded value, e.g. 547K → 547000


TABLE1: tuple[PaperRow, ...] = (
    PaperRow("DFAUST", "lsa_small", False, 3.679, 3.992, 547_000),
    PaperRow("DFAUST", "feastnet", False, 3.769, 5.146, 548_000),
    PaperRow("DFAUST", "tdeform", True, 6.897, 4.391, 549_000),
    PaperRow("DFAUST", "sis", True, 4.737, 3.273, 547_000),
    PaperRow("COMA", "lsa_small", False, 0.172, 5.615, 378_000),
    PaperRow("COMA", "feastnet", False, 0.208, 9.969, 378_000),
    PaperRow("COMA", "tdeform", True, 0.946, 5.434, 378_000),
    PaperRow("COMA", "sis", True, 0.179, 5.357, 378_000),
)


def paper_dataset(dataset: str) -> str | None:
    """The paper's dataset (COMA | DFAUST) for our ``dataset``: the one a procedural dataset stands in
    for, the one a real loader reads (coma, dfaust), or None (e.g. ``npy`` arrays, a user's dataset)."""
    if dataset in ("COMA", "DFAUST"):
        return dataset
    return PAPER_DATASET.get(dataset) or REAL_DATASET.get(dataset)


def dataset_relation(dataset: str) -> str | None:
    """How ``dataset`` relates to the paper's: ``synth_face ↔ COMA`` (stands in) or ``coma = COMA``
    (the same data, our split, profile and hardware); None when it has no paper counterpart."""
    if dataset in PAPER_DATASET:
        return f"{dataset} ↔ {PAPER_DATASET[dataset]}"
    if dataset in REAL_DATASET:
        return f"{dataset} = {REAL_DATASET[dataset]}"
    return None


def paper_row(dataset: str, method: str) -> PaperRow | None:
    """The paper's Table I row for our ``dataset`` (synth_face/synth_body, coma/dfaust or COMA/DFAUST) and ``method``."""
    paper_ds = paper_dataset(dataset)
    for row in TABLE1:
        if row.dataset == paper_ds and row.method == method:
            return row
    return None
