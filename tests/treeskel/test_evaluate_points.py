"""Point assignment and classification-stage scores from label arrays."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treeskel import labels as L
from treeskel.errors import ReferenceFormatError
from treeskel.evaluate import assign_points, check_labels, ground_tree_score, major_minor_score, noise_filter_score


def truth_labels(n: int = 20_000, n_lb: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    codes = np.array([L.GROUND, L.NOISE, L.TRUNK, L.MINOR] + [L.leading(k) for k in range(1, n_lb + 1)])
    return rng.choice(codes, size=n, p=[0.3, 0.05, 0.15, 0.1] + [0.4 / n_lb] * n_lb).astype(L.DTYPE)


def test_truth_scores_100():
    t = truth_labels()
    s = assign_points(t, t)
    assert s.overall_accuracy == 100 and s.rest_pct == 0
    assert all(c.producers_accuracy == 100 and c.users_accuracy == 100 for c in s.classes if c.n_true)
    assert [c.name for c in s.classes] == ["trunk", "LB 1", "LB 2", "LB 3", "LB 4", "LB 5", "rest"]
    for stage in (ground_tree_score(t, t), major_minor_score(t, t), noise_filter_score(t, t)):
        assert stage.overall_accuracy == stage.precision == stage.recall == 100


@settings(max_examples=20, deadline=None)
@given(perm=st.permutations(range(1, 6)), offset=st.integers(0, 40))
def test_permuted_leading_branch_ids_still_score_100(perm, offset):
    t = truth_labels(2000)
    p = t.copy()
    for k, j in zip(range(1, 6), perm, strict=True):
        p[t == L.leading(k)] = L.leading(j + offset)
    s = assign_points(p, t)
    assert s.overall_accuracy == 100
    assert s.leading_branch_map == {j + offset: k for k, j in zip(range(1, 6), perm, strict=True)}


def test_points_moved_to_unassigned_lower_oa_and_raise_rest():
    t = truth_labels()
    p = t.copy()
    lb2 = np.flatnonzero(t == L.leading(2))
    p[lb2[: len(lb2) // 2]] = L.UNASSIGNED
    s = assign_points(p, t)
    major = np.count_nonzero(L.is_major(t))
    assert s.n_points == major
    assert s.overall_accuracy == pytest.approx(100 * (1 - (len(lb2) // 2) / major))
    assert s.rest_pct == pytest.approx(100 * (len(lb2) // 2) / major)
    by = {c.name: c for c in s.classes}
    assert by["LB 2"].producers_accuracy == pytest.approx(100 * (len(lb2) - len(lb2) // 2) / len(lb2))
    assert by["LB 2"].users_accuracy == 100 and by["LB 1"].producers_accuracy == 100


def test_points_given_to_the_wrong_branch_lower_pa_and_ua():
    t = truth_labels()
    p = t.copy()
    lb1 = np.flatnonzero(t == L.leading(1))
    p[lb1[:100]] = L.leading(3)
    s = assign_points(p, t)
    by = {c.name: c for c in s.classes}
    assert by["LB 1"].producers_accuracy < 100 and by["LB 3"].users_accuracy < 100
    assert by["LB 3"].producers_accuracy == 100 and s.rest_pct == 0
    conf = np.array(s.confusion)
    assert conf[1, 3] == 100 and conf.sum() == s.n_points


def test_extra_predicted_branch_gets_its_own_column():
    t = np.array([2, 11, 11, 12, 12])
    p = np.array([2, 11, 13, 12, 12])
    s = assign_points(p, t)
    assert s.unmatched_predicted == [3]
    assert [c.name for c in s.classes] == ["trunk", "LB 1", "LB 2", "pred LB 3", "rest"]
    assert s.overall_accuracy == 80


def test_population_choice():
    t = np.array([2, 11, 3, 3, 0])
    p = np.array([2, 3, 11, 3, 0])  # one major point lost to minor, one minor point taken into LB 1
    assert assign_points(p, t, population="union").n_points == 3
    assert assign_points(p, t, population="truth").n_points == 2
    assert assign_points(p, t, population="predicted").n_points == 2
    both = assign_points(p, t, population="both")
    assert both.n_points == 1 and both.overall_accuracy == 100
    with pytest.raises(ValueError):
        assign_points(p, t, population="all")


def test_stage_scores_measure_their_own_errors():
    t = truth_labels()
    p = t.copy()
    ground = np.flatnonzero(t == L.GROUND)
    p[ground[:500]] = L.TRUNK  # ground taken for tree
    s = ground_tree_score(p, t)
    assert s.overall_accuracy == pytest.approx(100 * (1 - 500 / t.size))
    assert s.recall == 100 and s.precision < 100
    assert major_minor_score(p, t).overall_accuracy == 100  # false tree points are not true tree points

    p = t.copy()
    minor = np.flatnonzero(t == L.MINOR)
    p[minor[:300]] = L.leading(1)
    s = major_minor_score(p, t)
    assert s.overall_accuracy == pytest.approx(100 * (1 - 300 / np.count_nonzero(L.is_tree(t))))
    assert s.recall == 100 and s.precision < 100

    p = t.copy()
    noise = np.flatnonzero(t == L.NOISE)
    p[noise[:50]] = L.MINOR
    s = noise_filter_score(p, t)
    assert s.precision == 100 and s.recall == pytest.approx(100 * (1 - 50 / noise.size))


def test_empty_population_gives_none_not_nan():
    t = np.array([0, 0, 1])
    s = assign_points(t, t)
    assert s.n_points == 0 and s.overall_accuracy is None
    assert "NaN" not in s.model_dump_json()


@pytest.mark.parametrize(
    ("codes", "message"),
    [
        (np.array([0, 7]), "unknown label code 7"),
        (np.array([2, 10]), "unknown label code 10"),
        (np.array([0, -1]), "label code -1"),
        (np.array([0.5, 2.0]), "non-integer"),
        (np.zeros((2, 2), int), "1-D"),
        (np.array(["a"]), "dtype"),
    ],
)
def test_bad_label_arrays_are_rejected(codes, message):
    with pytest.raises(ReferenceFormatError, match=message):
        check_labels(codes)


def test_length_mismatch_is_rejected():
    with pytest.raises(ReferenceFormatError, match="3 points but truth labels have 2"):
        assign_points(np.array([2, 2, 2]), np.array([2, 2]))


def test_big_arrays_are_handled_in_one_pass():
    # 3M points: the confusion is one bincount, no Python loop over points
    t = np.tile(truth_labels(30_000), 100)
    p = t.copy()
    p[::7] = L.UNASSIGNED
    s = assign_points(p, t)
    assert sum(map(sum, s.confusion)) == s.n_points
    assert 0 < s.rest_pct < 100


def test_large_leading_ids_take_the_compact_table_path_with_the_same_result(monkeypatch):
    import treeskel.evaluate.points as points

    t = truth_labels(5000)
    p = t.copy()
    p[::5] = L.leading(90_000)  # a huge predicted id: a code-indexed table would be too big
    tables = [points.joint_counts(p, t)]
    monkeypatch.setattr(points, "_DIRECT_TABLE_MAX", 10**12)  # force the code-indexed table
    tables.append(points.joint_counts(p, t))
    assert all(np.array_equal(a, b) for a, b in zip(*tables, strict=True))
    assert L.leading(90_000) in tables[0][1]
    s = assign_points(p, t)
    assert sum(map(sum, s.confusion)) == s.n_points and s.overall_accuracy < 100
