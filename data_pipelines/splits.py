"""Train / validation / test splits over a source's global mesh order (SPEC §2.2–2.3).

``dataset.split``:
  * ``interpolation`` — index i (sorted order) → test iff ``i % 100 < 10`` (COMA peers' split);
  * ``extrapolation`` — test = every mesh of expression/motion ``dataset.test_expression``;
  * ``runs``          — seeded runs of ``run_length`` (10) consecutive frames drawn uniformly across
    sequences until ``test_fraction`` (10 %) of the meshes are test (the paper's wording);
  * ``sequences``     — whole sequences to test, seeded, until ``test_fraction`` (ours, DFAUST default);
  * ``given``         — the source's own train/test files (Neural3DMM npy).
``dataset.val``: ``random`` (a fixed seeded subset of train) or ``last`` (the last ones of train, as
the reference code); size ``min(val_size, max(1, n_train // 10))``.

Every returned index array is ascending (the source's order), and the three sets partition
``0..N-1``.
"""
from __future__ import annotations

import numpy as np

from data_pipelines.errors import UserError

SPLITS = ("interpolation", "extrapolation", "runs", "sequences", "given")
VALS = ("random", "last")
NOTES = {
    "interpolation": "index i in sorted source order is test iff i % 100 < 10 (peers' COMA split, on sorted paths)",
    "extrapolation": "test = every mesh of one expression/motion",
    "runs": "seeded runs of consecutive frames drawn uniformly across sequences until the test fraction is reached (paper's wording; ours)",
    "sequences": "seeded sequence-level split: whole sequences go to test (ours: no peer publishes a DFAUST split)",
    "given": "train/test as given by the input files",
}


def interpolation_test(n: int) -> np.ndarray:
    """Boolean test mask: ``i % 100 < 10``."""
    return (np.arange(n) % 100) < 10


def extrapolation_test(groups, expression) -> np.ndarray:
    if groups is None:
        raise UserError("dataset.split=extrapolation: this source has no expression/motion names")
    if expression is None or str(expression) == "":
        raise UserError("dataset.test_expression is required for dataset.split=extrapolation "
                        f"(one of: {', '.join(sorted(set(map(str, groups))))})")
    mask = np.asarray([str(g) == str(expression) for g in groups], dtype=bool)
    if not mask.any():
        raise UserError(f"dataset.test_expression={expression!r}: no mesh has this expression/motion "
                        f"(known: {', '.join(sorted(set(map(str, groups))))})")
    return mask


def runs_test(sequence, frame, seed: int, run_length: int = 10, fraction: float = 0.1) -> np.ndarray:
    """Seeded runs of ``run_length`` consecutive frames until ``round(fraction·N)`` meshes are test.

    Every sequence (frames ordered by ``frame``) is cut into aligned blocks of ``run_length``
    consecutive frames starting at a seeded offset (the leftover frames at either end form no run,
    a sequence shorter than one run is one short block). Blocks are then drawn uniformly without
    replacement, i.e. uniformly across sequences in proportion to their length; a block is taken
    when it brings the test count at least as close to the target (so the count ends within half a
    run of it). Deterministic given ``seed``.
    """
    sequence = np.asarray(sequence, dtype=np.int64)
    frame = np.asarray(frame, dtype=np.int64)
    n = len(sequence)
    if run_length < 1:
        raise UserError(f"dataset.run_length={run_length}: must be ≥ 1")
    if not 0 < fraction < 1:
        raise UserError(f"dataset.test_fraction={fraction}: must lie in (0, 1)")
    target = max(1, int(round(fraction * n)))
    rng = np.random.default_rng(seed)
    order = np.lexsort((frame, sequence))
    blocks: list[np.ndarray] = []
    seq_sorted = sequence[order]
    bounds = np.flatnonzero(np.diff(seq_sorted)) + 1
    for members in np.split(order, bounds):
        if not len(members):
            continue
        if len(members) <= run_length:
            blocks.append(members)
            continue
        offset = int(rng.integers(0, min(run_length, len(members) - run_length + 1)))
        for start in range(offset, len(members) - run_length + 1, run_length):
            blocks.append(members[start:start + run_length])
    mask = np.zeros(n, dtype=bool)
    count = 0
    for b in rng.permutation(len(blocks)):
        if count >= target:
            break
        # take a block when it brings the count at least as close to the target (always the first)
        if count == 0 or count + len(blocks[b]) - target <= target - count:
            mask[blocks[b]] = True
            count += len(blocks[b])
    return mask


def sequences_test(sequence, seed: int, fraction: float = 0.1) -> np.ndarray:
    """Seeded sequence-level split: whole sequences, in a seeded shuffle, go to test while the count is
    below ``round(fraction·N)``; as in ``runs_test`` a sequence is taken only when it brings the count at
    least as close to the target, so a long sequence does not overshoot it (the count ends within half
    a sequence of the target; if every sequence is longer than twice the target, the test set is the
    shortest one). At least one sequence stays in training."""
    sequence = np.asarray(sequence, dtype=np.int64)
    if not 0 < fraction < 1:
        raise UserError(f"dataset.test_fraction={fraction}: must lie in (0, 1)")
    uniq, counts = np.unique(sequence, return_counts=True)
    if len(uniq) < 2:
        raise UserError("dataset.split=sequences needs at least 2 sequences (found "
                        f"{len(uniq)}); use dataset.split=runs")
    target = max(1, int(round(fraction * len(sequence))))
    rng = np.random.default_rng(seed)
    chosen, count = [], 0
    perm = rng.permutation(len(uniq))
    for k in perm:
        if count >= target or len(chosen) == len(uniq) - 1:
            break
        if count + int(counts[k]) - target <= target - count:
            chosen.append(uniq[k])
            count += int(counts[k])
    if not chosen:          # every sequence is over twice the target: the shortest (first in the shuffle)
        chosen.append(uniq[perm[np.argmin(counts[perm])]])
    return np.isin(sequence, np.asarray(chosen, dtype=np.int64))


def given_test(given) -> np.ndarray:
    if given is None:
        raise UserError("dataset.split=given: this source has no given train/test assignment (only the npy format has)")
    return np.asarray([str(g) == "test" for g in given], dtype=bool)


def pick_validation(train: np.ndarray, mode: str, seed: int, val_size: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Split ``train`` (ascending indices) → (train minus val, val), both ascending."""
    if mode not in VALS:
        raise UserError(f"dataset.val={mode!r}: unknown validation mode (use {' or '.join(VALS)})")
    if int(val_size) < 1:
        raise UserError(f"dataset.val_size={val_size}: must be ≥ 1")
    n_val = min(int(val_size), max(1, len(train) // 10))
    if len(train) - n_val < 1:
        raise UserError(f"dataset.val={mode}: the training split has only {len(train)} meshes, too few for a validation set")
    if mode == "last":
        val = train[-n_val:]
    else:
        rng = np.random.default_rng([int(seed), 0x5A1])  # independent of the test-split stream
        val = np.sort(rng.choice(train, size=n_val, replace=False))
    keep = np.setdiff1d(train, val, assume_unique=True)
    return keep, val


SUBSET_CAPS = {"tiny": 200, "small": 1000}


def subsample_splits(sp: dict[str, np.ndarray], size: str) -> tuple[dict[str, np.ndarray], dict | None]:
    """Real datasets at ``size`` tiny / small: evenly strided subsets of the full-size splits.

    The full-size split is computed first, so every subset mesh keeps its full-size role (a
    ``small`` test mesh is a full-size test mesh). Train and test take every s-th mesh with
    s = ceil(N / cap) (cap 200 / 1,000 meshes); validation keeps about 10 % of the subset's train.
    """
    if size == "full":
        return sp, None
    if size not in SUBSET_CAPS:
        raise UserError(f"dataset.size={size!r}: unknown size (use tiny, small or full)")
    n = sum(len(v) for v in sp.values())
    stride = max(1, -(-n // SUBSET_CAPS[size]))
    if stride == 1:
        return sp, None
    train, test = sp["train"][::stride], sp["test"][::stride]
    n_val = min(len(sp["val"]), max(1, len(train) // 10))
    val = sp["val"][np.unique(np.linspace(0, len(sp["val"]) - 1, n_val).round().astype(np.int64))]
    return {"train": train, "val": val, "test": test}, {"cap": SUBSET_CAPS[size], "stride": int(stride),
                                                        "full_sizes": {k: int(len(v)) for k, v in sp.items()}}


def make_splits(source, ds) -> dict[str, np.ndarray]:
    """Index arrays ``{'train', 'val', 'test'}`` for a source and a ``dataset`` config node."""
    method = str(ds.get("split", "runs"))
    seed = int(ds.get("seed", 0))
    fraction = float(ds.get("test_fraction", 0.1))
    n = len(source)
    if n == 0:
        raise UserError(f"{source.name}: the source holds no meshes")
    if method == "interpolation":
        test = interpolation_test(n)
    elif method == "extrapolation":
        test = extrapolation_test(source.groups, ds.get("test_expression"))
    elif method == "runs":
        test = runs_test(source.sequence, source.frame, seed, int(ds.get("run_length", 10)), fraction)
    elif method == "sequences":
        test = sequences_test(source.sequence, seed, fraction)
    elif method == "given":
        test = given_test(source.given)
    else:
        raise UserError(f"dataset.split={method!r}: unknown split (use {', '.join(SPLITS)})")
    test_idx = np.flatnonzero(test).astype(np.int64)
    train_idx = np.flatnonzero(~test).astype(np.int64)
    if len(test_idx) == 0:
        raise UserError(f"dataset.split={method}: the test split is empty")
    if len(train_idx) == 0:
        raise UserError(f"dataset.split={method}: the training split is empty")
    train_idx, val_idx = pick_validation(train_idx, str(ds.get("val", "random")), seed, int(ds.get("val_size", 100)))
    return {"train": train_idx, "val": val_idx, "test": test_idx}
