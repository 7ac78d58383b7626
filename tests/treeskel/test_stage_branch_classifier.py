"""Stage 6b: the paper's forest settings, and thick vs thin branches separated by the Table 1 features."""

import numpy as np

from treeskel.params import BranchClassifierParams
from treeskel.stages import features
from treeskel.stages.branch_classifier import classify, make_forest


def test_paper_defaults():
    f = make_forest()
    assert (f.n_estimators, f.max_depth, f.min_samples_split) == (200, 30, 10)
    f = make_forest(BranchClassifierParams(n_estimators=20, max_depth=10), seed=3)
    assert (f.n_estimators, f.max_depth, f.random_state) == (20, 10, 3)


def _branches(rng):
    out, y = [], []
    for k in range(6):
        radius = 0.08 if k % 2 == 0 else 0.008
        n = 15000 if radius > 0.05 else 2500
        t, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 1.0, n)
        out.append(np.c_[k * 0.6 + radius * np.cos(t), radius * np.sin(t), z])
        y.append(np.full(n, int(radius > 0.05)))
    return np.concatenate(out), np.concatenate(y)


def test_thick_and_thin_branches():
    xyz, y = _branches(np.random.default_rng(0))
    X = features.compute(xyz)
    model = make_forest(BranchClassifierParams(n_estimators=10)).fit(X, y)
    xyz2, y2 = _branches(np.random.default_rng(1))
    assert np.mean(classify(model, features.compute(xyz2)) == (y2 == 1)) > 0.99


def test_voxel_rows_and_targets():
    from treeskel.stages.branch_classifier import voxel_rows, voxel_targets

    rng = np.random.default_rng(5)
    xyz = rng.random((5000, 3)) * 0.2
    X = rng.random((5000, 20)).astype(np.float32)
    rows, inv = voxel_rows(xyz, X, 0.02)
    assert rows.shape == (inv.max() + 1, 20)
    v = inv[0]
    assert np.allclose(rows[v], X[inv == v].mean(axis=0), atol=1e-5)
    major = X[:, 0] > 0.3
    t = voxel_targets(inv, major)
    assert t[v] == int(major[inv == v].mean() >= 0.5)
    # the paper's per-point mode is the identity
    rows0, inv0 = voxel_rows(xyz, X, 0)
    assert np.array_equal(rows0, X) and np.array_equal(inv0, np.arange(5000))


def test_the_probability_goes_with_a_mask_equal_to_the_forests_own_prediction():
    from treeskel.stages.branch_classifier import classify_with_probability, voxel_rows

    rng = np.random.default_rng(2)
    X = rng.random((3000, 4)).astype(np.float32)
    y = (X[:, 0] + 0.3 * rng.standard_normal(3000) > 0.5).astype(int)  # noisy: many votes split
    model = make_forest(BranchClassifierParams(n_estimators=8, max_depth=6)).fit(X, y)
    major, p = classify_with_probability(model, X)
    assert major.tolist() == (model.predict(X) == 1).tolist()
    # threads add the trees' votes in any order: equal to the last bits only
    assert np.allclose(p, model.predict_proba(X)[:, 1], rtol=0, atol=1e-12)
    assert ((p > 0) & (p < 1)).any() and (p[major] >= 0.5).all()
    xyz = rng.random((3000, 3))
    major_v, p_v = classify_with_probability(model, X, xyz, 0.2)
    rows, inverse = voxel_rows(xyz, X, 0.2)
    assert major_v.tolist() == (model.predict(rows)[inverse] == 1).tolist()
    assert np.allclose(p_v, model.predict_proba(rows)[inverse, 1], rtol=0, atol=1e-12)
    assert classify(model, X, xyz, 0.2).tolist() == major_v.tolist()
    # a forest that saw one class only
    for y1 in (np.ones(3000, int), np.zeros(3000, int)):
        one = make_forest(BranchClassifierParams(n_estimators=2, max_depth=2)).fit(X, y1)
        major1, p1 = classify_with_probability(one, X)
        assert major1.tolist() == (one.predict(X) == 1).tolist() and p1.tolist() == [float(y1[0])] * 3000


def test_forest_predictions_do_not_depend_on_the_threads():
    # rows split among threads, each summing its rows' trees in order: bit for bit what one thread
    # gives (scikit-learn's own threads add trees into one array in the order they finish)
    import copy

    from sklearn.ensemble import RandomForestClassifier

    from treeskel.stages import forest

    rng = np.random.default_rng(1)
    X = rng.normal(size=(2000, 4))
    model = RandomForestClassifier(n_estimators=40, random_state=0, n_jobs=2).fit(X, X[:, 0] + 0.5 * X[:, 1] > 0)
    rows = rng.normal(size=(forest.MIN_SPLIT_ROWS * 2, 4))
    single = copy.copy(model)
    single.n_jobs = 1
    expected = single.predict_proba(rows)
    for _ in range(3):
        assert np.array_equal(forest.predict_proba(model, rows), expected)
    assert np.array_equal(forest.predict(model, rows), single.predict(rows))
