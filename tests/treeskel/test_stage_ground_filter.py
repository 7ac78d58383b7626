"""Stage 3: ground/tree features separate a meadow from a stem; the band keeps the crown out."""

import numpy as np
from sklearn.ensemble import RandomForestClassifier

from treeskel.params import GroundFilterParams
from treeskel.stages.ground_filter import FEATURE_NAMES, band_features, classify, features


def _scene(rng):
    g = np.c_[rng.uniform(-2, 2, (20000, 2)), np.abs(rng.normal(0, 0.012, 20000))]
    t = rng.uniform(0, 2 * np.pi, 15000)
    stem = np.c_[0.3 + 0.12 * np.cos(t), 0.12 * np.sin(t), rng.uniform(0, 2.5, 15000)]
    return np.r_[g, stem], np.r_[np.ones(20000, int), np.zeros(15000, int)]


def test_features_and_band():
    rng = np.random.default_rng(0)
    xyz, _ = _scene(rng)
    X = features(xyz)
    assert X.shape == (len(xyz), len(FEATURE_NAMES))
    col = {n: i for i, n in enumerate(FEATURE_NAMES)}
    inner = np.hypot(xyz[:20000, 0], xyz[:20000, 1]) > 0.6
    assert np.median(X[:20000][inner, col["verticality_8"]]) < 0.1
    assert np.median(X[20000:, col["verticality_8"]]) > 0.9
    cand, Xb = band_features(xyz, GroundFilterParams(max_height=0.6))
    assert (xyz[cand, 2] <= 0.6).all() and len(Xb) == len(cand)
    assert np.allclose(Xb[:, col["height"]], xyz[cand, 2])


def test_forest_separates_ground_from_stem():
    rng = np.random.default_rng(1)
    xyz, y = _scene(rng)
    cand, X = band_features(xyz)
    model = RandomForestClassifier(10, random_state=0).fit(X, y[cand])
    xyz2, y2 = _scene(np.random.default_rng(2))
    pred = classify(model, xyz2)
    assert np.mean(pred == (y2 == 1)) > 0.99
    assert not pred[xyz2[:, 2] > 0.6].any()
