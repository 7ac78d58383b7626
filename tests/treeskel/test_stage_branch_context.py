"""Stage 6c: the first forest's calls read in their neighbourhood, and the context forest's final call."""

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel.params import BranchClassifierParams, PipelineParams
from treeskel.stages import branch_context
from treeskel.stages.branch_classifier import classify_with_probability, make_forest, voxel_rows
from treeskel.stages.branch_context import (
    classify,
    confidence_gate,
    context_features,
    context_names,
    context_rows,
    typical_confidence,
)


def _brute(xyz, n, p, r):
    d = np.linalg.norm(xyz[:, None] - xyz[None], axis=2) <= r
    w = d @ n
    return np.c_[d @ (n * p) / w, d @ (n * (p > 0.5)) / w, np.where(d, p[None], -1).max(axis=1)]


def test_features_equal_a_brute_force_neighbourhood_in_any_chunking(monkeypatch):
    rng = np.random.default_rng(0)
    xyz = rng.random((700, 3)) * 0.4
    xyz[5] = xyz[4]  # two voxels at one position see each other
    n = rng.integers(1, 9, 700).astype(float)
    p = rng.random(700)
    radii = (0.03, 0.08)
    F = context_features(xyz, n, p, radii)
    assert F.shape == (700, 6) and F.dtype == np.float32
    for k, r in enumerate(radii):
        assert np.allclose(F[:, 3 * k : 3 * k + 3], _brute(xyz, n, p, r), atol=1e-6)
    monkeypatch.setattr(branch_context, "CHUNK", 37)
    assert np.array_equal(context_features(xyz, n, p, radii), F)
    assert F[4].tolist() == F[5].tolist()


def test_an_isolated_voxel_sees_only_itself_and_names_match_the_columns():
    xyz = np.array([[0.0, 0, 0], [5.0, 0, 0]])
    F = context_features(xyz, np.array([2.0, 1.0]), np.array([0.4, 0.9]), (0.1,))
    assert np.allclose(F, [[0.4, 0.0, 0.4], [0.9, 1.0, 0.9]])
    assert context_names((0.03, 0.12)) == (
        "p_major", "mean_p_3cm", "major_share_3cm", "max_p_3cm", "mean_p_12cm", "major_share_12cm", "max_p_12cm"
    )
    assert context_features(np.zeros((0, 3)), np.zeros(0), np.zeros(0), (0.1,)).shape == (0, 3)
    rows = context_rows(np.ones((2, 4)), np.array([0.4, 0.9]), F)
    assert rows.shape == (2, 4 + 1 + 3) and rows[:, 4].tolist() == pytest.approx([0.4, 0.9])


def _patches(rng, n=4000):
    """Voxels along a line whose class changes in 20 cm runs; the own feature is the class plus heavy
    noise, so the call on a voxel alone is often wrong and the run around it tells."""
    x = np.sort(rng.uniform(0, 8, n))
    y = ((x // 0.2) % 2).astype(int)
    X = (y + rng.normal(0, 0.9, n)).astype(np.float32)[:, None]
    return np.c_[x, np.zeros(n), np.zeros(n)], X, y


def test_the_context_forest_corrects_a_noisy_first_call():
    rng = np.random.default_rng(1)
    small = BranchClassifierParams(n_estimators=20, max_depth=8)
    xyz, X, y = _patches(rng)
    first = make_forest(small).fit(X, y)
    xyz_b, X_b, y_b = _patches(rng)  # out of fold, as training does
    p_b = first.predict_proba(X_b)[:, 1]
    radii = (0.03, 0.06)
    second = make_forest(small).fit(context_rows(X_b, p_b, context_features(xyz_b, np.ones(len(y_b)), p_b, radii)), y_b)
    xyz_t, X_t, y_t = _patches(rng)
    alone, p_alone = classify_with_probability(first, X_t)
    call = classify(first, second, X_t, xyz_t, 0.0, radii)
    # threads add the trees' votes in any order: equal to the last bits only
    assert call.context_applied and call.typical == pytest.approx(typical_confidence(p_alone, np.ones(len(y_t))), abs=1e-12)
    assert np.mean(alone == y_t) < 0.8 < 0.9 < np.mean(call.major == y_t)
    R = context_rows(X_t, p_alone, context_features(xyz_t, np.ones(len(y_t)), p_alone, radii))
    assert call.major.tolist() == (second.predict(R) == 1).tolist()
    assert np.allclose(call.probability, second.predict_proba(R)[:, 1], atol=1e-12)
    # no radii, or a cloud the first forest is less sure of than of the context forest's training
    # trees: the first forest's call and probability stand
    for skipped in (classify(first, second, X_t, xyz_t, 0.0, ()), classify(first, second, X_t, xyz_t, 0.0, radii, call.typical + 0.01)):
        assert not skipped.context_applied
        assert np.array_equal(skipped.major, alone) and np.allclose(skipped.probability, p_alone, atol=1e-12)
    assert classify(first, second, X_t, xyz_t, 0.0, radii, call.typical - 1e-9).context_applied


def test_typical_confidence_is_the_weighted_median_of_the_major_calls():
    assert typical_confidence(np.array([0.2, 0.3]), np.ones(2)) == 0.0
    assert typical_confidence(np.array([0.6, 0.8, 0.99]), np.array([1, 1, 1])) == 0.8
    assert typical_confidence(np.array([0.6, 0.8, 0.99]), np.array([5, 1, 1])) == 0.6
    assert typical_confidence(np.array([0.1, 0.6, 0.8, 0.99]), np.array([100, 1, 1, 5])) == 0.99


def test_voxel_mode_reads_the_context_of_voxels():
    rng = np.random.default_rng(3)
    xyz, X, y = _patches(rng, 6000)
    xyz[:, 1] = rng.uniform(0, 0.01, len(xyz))
    first = make_forest(BranchClassifierParams(n_estimators=5, max_depth=4)).fit(X, y)
    rows, inverse = voxel_rows(xyz, X, 0.02)
    p_rows = first.predict_proba(rows)[:, 1]
    from treeskel.stages.grid import voxel_centroids

    centroids, counts, _ = voxel_centroids(xyz, 0.02)
    R = context_rows(rows, p_rows, context_features(centroids, counts, p_rows, (0.05,)))
    second = make_forest(BranchClassifierParams(n_estimators=5, max_depth=4)).fit(R, (p_rows > 0.3).astype(int))
    call = classify(first, second, X, xyz, 0.02, (0.05,))
    assert call.context_applied and call.typical == pytest.approx(typical_confidence(p_rows, counts), abs=1e-12)
    assert call.major.tolist() == (second.predict(R)[inverse] == 1).tolist()
    assert np.allclose(call.probability, second.predict_proba(R)[inverse, 1], atol=1e-12)


@pytest.mark.parametrize("radii", [(0.1, 0.05), (0.05, 0.05), (0.0,), (2.0,)])
def test_radii_are_validated(radii):
    with pytest.raises(ValueError, match="context_radii"):
        PipelineParams.model_validate({"branches": {"context_radii": radii}})
    assert PipelineParams().branches.context_radii == (0.03, 0.06, 0.12)
    assert PipelineParams.model_validate({"branches": {"context_radii": []}}).branches.context_radii == ()


def test_no_wood_at_all_is_an_empty_call_not_a_crash():
    first = make_forest(BranchClassifierParams(n_estimators=2, max_depth=2)).fit(np.c_[[0.0, 1.0]], [0, 1])
    for voxel in (0.0, 0.02):
        call = classify(first, first, np.zeros((0, 1)), np.zeros((0, 3)), voxel, (0.05,))
        assert call.major.shape == call.probability.shape == (0,) and not call.context_applied


def test_the_gate_allows_a_multiple_of_the_least_sure_training_trees_uncertainty():
    assert confidence_gate(0.995, 1.0) == pytest.approx(0.995, abs=1e-12)
    assert confidence_gate(0.995, 2.0) == pytest.approx(0.99, abs=1e-12)
    assert confidence_gate(0.999, 10.0) == pytest.approx(0.99, abs=1e-12)
    # real clouds (0.5-0.95 here) stay out at the default slack, a synthetic tree at 0.994 gets in
    gate = confidence_gate(0.99498, PipelineParams().branches.context_gate_slack)
    assert 0.95 < gate <= 0.994
    # a model without a recorded floor gates nothing
    assert confidence_gate(0.0, 2.0) == 0.0


@pytest.mark.parametrize("slack", [0.5, 0, 101])
def test_the_slack_is_validated(slack):
    with pytest.raises(ValidationError):
        PipelineParams.model_validate({"branches": {"context_gate_slack": slack}})
