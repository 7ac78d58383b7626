"""Stage 4: CIELAB conversion and a forest that finds sky-coloured fringe on bark."""

import numpy as np
from sklearn.ensemble import RandomForestClassifier

from treeskel.stages.colour_noise import FEATURE_NAMES, classify, features, rgb_to_lab


def test_lab_reference_colours():
    lab = rgb_to_lab(np.array([[255, 0, 0], [0, 0, 255], [128, 128, 128]], dtype=np.uint8))
    assert np.allclose(lab[0], [53.24, 80.09, 67.20], atol=0.1)  # sRGB red, D65
    assert np.allclose(lab[1], [32.30, 79.19, -107.86], atol=0.1)
    assert abs(lab[2, 1]) < 0.01 and abs(lab[2, 2]) < 0.01


def _branch(rng, n=20000):
    t = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 1, n)
    bark = np.c_[0.02 * np.cos(t), 0.02 * np.sin(t), z]
    fringe = bark[: n // 10] * [1.5, 1.5, 1] + rng.normal(0, 0.003, (n // 10, 3))
    rgb = np.r_[np.clip(rng.normal([100, 90, 80], 15, (n, 3)), 0, 255), np.clip(rng.normal([170, 200, 235], 15, (n // 10, 3)), 0, 255)]
    return np.r_[bark, fringe], rgb.astype(np.uint8), np.r_[np.zeros(n, int), np.ones(n // 10, int)]


def test_forest_finds_fringe():
    xyz, rgb, y = _branch(np.random.default_rng(0))
    X = features(xyz, rgb)
    assert X.shape == (len(xyz), len(FEATURE_NAMES))
    model = RandomForestClassifier(10, random_state=0).fit(X, y)
    xyz2, rgb2, y2 = _branch(np.random.default_rng(1))
    pred = classify(model, xyz2, rgb2)
    assert np.mean(pred == (y2 == 1)) > 0.98
    assert classify(model, np.zeros((0, 3)), np.zeros((0, 3), np.uint8)).shape == (0,)
