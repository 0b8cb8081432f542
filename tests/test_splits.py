"""Split rules (SPEC §2.2–2.3) on plain index arrays."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from omegaconf import OmegaConf

from data_pipelines import splits
from data_pipelines.errors import UserError


def _seqs(lengths):
    sequence = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)]).astype(np.int64)
    frame = np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)
    return sequence, frame


class _Src(SimpleNamespace):
    def __len__(self):
        return len(self.sequence)


def src(lengths, **kw):
    sequence, frame = _seqs(lengths)
    return _Src(name="fake", sequence=sequence, frame=frame, groups=kw.get("groups"), given=kw.get("given"))


def test_interpolation_rule():
    m = splits.interpolation_test(250)
    assert m.sum() == 30
    assert m[:10].all() and not m[10:100].any() and m[200:210].all() and not m[210:].any()
    # COMA size from the peers' notes: 20,466 → 2,050 test
    assert splits.interpolation_test(20466).sum() == 2050


def test_runs_are_consecutive_about_ten_percent_and_seeded():
    lengths = [137, 90, 55, 212, 8, 61]
    sequence, frame = _seqs(lengths)
    m = splits.runs_test(sequence, frame, seed=3)
    n = len(sequence)
    assert abs(m.sum() - 0.1 * n) <= 10
    # each maximal run inside a sequence has a length that is a multiple of 10 (aligned blocks)
    for s in range(len(lengths)):
        ms = m[sequence == s].astype(int)
        if lengths[s] < 10:
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, ms, 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            assert (b - a) % 10 == 0
    assert np.array_equal(m, splits.runs_test(sequence, frame, seed=3))
    assert not np.array_equal(m, splits.runs_test(sequence, frame, seed=4))
    # order-independence: shuffling the listing order does not change which (sequence, frame) are test
    perm = np.random.default_rng(0).permutation(n)
    m2 = splits.runs_test(sequence[perm], frame[perm], seed=3)
    assert np.array_equal(m2, m[perm])


def test_runs_spread_across_sequences():
    sequence, frame = _seqs([100] * 40)
    m = splits.runs_test(sequence, frame, seed=0)
    assert m.sum() == 400
    assert len(np.unique(sequence[m])) >= 15


def test_sequences_split_whole_sequences():
    sequence, _ = _seqs([30, 40, 50, 20, 60, 25, 35, 45, 55, 40])
    m = splits.sequences_test(sequence, seed=1)
    for s in np.unique(sequence):
        assert m[sequence == s].all() or not m[sequence == s].any()
    assert abs(m.sum() - 0.1 * len(sequence)) <= 60 / 2          # within half the longest sequence
    assert np.array_equal(m, splits.sequences_test(sequence, seed=1))
    # few long sequences: no overshoot to twice the fraction (9 sequences of 521 frames, as in a user's
    # small DFAUST subset); every seed lands within half a sequence of the 52-frame target
    sequence, _ = _seqs([114, 40, 60, 55, 62, 48, 50, 45, 47])
    for seed in range(20):
        n_test = splits.sequences_test(sequence, seed=seed).sum()
        assert abs(n_test - 52) <= 114 / 2 and n_test <= 52 + 57, (seed, n_test)
    # every sequence longer than twice the target: the shortest one
    sequence, _ = _seqs([300, 200, 250])
    m = splits.sequences_test(sequence, seed=0)
    assert m.sum() == 200
    with pytest.raises(UserError, match="at least 2 sequences"):
        splits.sequences_test(np.zeros(10, np.int64), seed=0)


def test_extrapolation_and_errors():
    groups = np.array(["a", "b", "a", "c"], dtype=object)
    assert splits.extrapolation_test(groups, "a").tolist() == [True, False, True, False]
    with pytest.raises(UserError, match="dataset.test_expression='zz'"):
        splits.extrapolation_test(groups, "zz")
    with pytest.raises(UserError, match="dataset.test_expression is required"):
        splits.extrapolation_test(groups, None)


def test_validation_modes():
    train = np.arange(0, 3000, 2)
    keep, val = splits.pick_validation(train, "last", seed=0)
    assert np.array_equal(val, train[-100:]) and len(keep) == 1400
    keep, val = splits.pick_validation(train, "random", seed=0)
    assert len(val) == 100 and np.all(np.diff(val) > 0) and np.isin(val, train).all()
    assert not np.isin(val, keep).any() and len(keep) + len(val) == len(train)
    _, val2 = splits.pick_validation(train, "random", seed=0)
    assert np.array_equal(val, val2)
    _, small = splits.pick_validation(np.arange(150), "random", seed=0)
    assert len(small) == 15  # min(100, 10 %)
    with pytest.raises(UserError, match="dataset.val='bogus'"):
        splits.pick_validation(train, "bogus", seed=0)


def test_make_splits_partition_and_empty():
    s = src([50, 50, 50, 50], groups=np.array(["x"] * 100 + ["y"] * 100, dtype=object))
    ds = OmegaConf.create({"split": "runs", "val": "random", "seed": 5, "val_size": 100})
    out = splits.make_splits(s, ds)
    allidx = np.concatenate([out["train"], out["val"], out["test"]])
    assert np.array_equal(np.sort(allidx), np.arange(200))
    assert len(out["test"]) == 20 and len(out["val"]) == 18
    ds.split = "extrapolation"
    ds.test_expression = "y"
    out = splits.make_splits(s, ds)
    assert np.array_equal(out["test"], np.arange(100, 200))
    # every mesh of one expression → training split empty
    s_one = src([10, 10], groups=np.array(["x"] * 20, dtype=object))
    ds.test_expression = "x"
    with pytest.raises(UserError, match="training split is empty"):
        splits.make_splits(s_one, ds)
    ds.split = "given"
    with pytest.raises(UserError, match="dataset.split=given"):
        splits.make_splits(s, ds)
    s_given = src([5, 5], given=np.array(["train"] * 10, dtype=object))
    with pytest.raises(UserError, match="test split is empty"):
        splits.make_splits(s_given, ds)
    ds.split = "nope"
    with pytest.raises(UserError, match="dataset.split='nope'"):
        splits.make_splits(s, ds)
