"""Stage 5: SOR drops planted outliers; disconnected specks go, the tree and big pieces stay."""

import numpy as np

from treeskel.params import OutlierParams
from treeskel.stages.outliers import components, connected_to_tree, remove_outliers, statistical_outliers


def _stem_and_branch(rng):
    t = rng.uniform(0, 2 * np.pi, 20000)
    stem = np.c_[0.1 * np.cos(t), 0.1 * np.sin(t), rng.uniform(0, 2, 20000)]
    s = rng.uniform(0, 1, 3000)
    branch = np.c_[s, np.zeros_like(s), 2.0 + 0.5 * s] + rng.normal(0, 0.005, (3000, 3))
    return np.r_[stem, branch]


def test_sor_drops_planted_outliers():
    rng = np.random.default_rng(0)
    tree = _stem_and_branch(rng)
    planted = rng.uniform([-2, -2, 0], [2, 2, 3], (40, 3))
    out = statistical_outliers(np.r_[tree, planted], 16, 3.0)
    assert out[len(tree):].mean() > 0.9
    assert out[: len(tree)].mean() < 0.01


def test_components_keep_tree_and_cut_off_piece():
    rng = np.random.default_rng(1)
    tree = _stem_and_branch(rng)
    # a branch piece beyond a 10 cm hole (big: kept), a small clump far away (removed)
    piece = np.c_[rng.uniform(1.1, 1.6, 1500), np.zeros(1500), rng.uniform(2.55, 2.6, 1500)]
    clump = rng.normal([3, 3, 3], 0.01, (50, 3))
    xyz = np.r_[tree, piece, clump]
    comp = components(xyz, 0.03)
    assert len(np.unique(comp[: len(tree)])) == 1
    assert comp[len(tree)] != comp[0]
    keep = connected_to_tree(xyz, 0.03, 200)
    assert keep[: len(tree) + len(piece)].all() and not keep[len(tree) + len(piece):].any()


def test_trunk_component_wins_over_larger_one():
    rng = np.random.default_rng(2)
    tree = _stem_and_branch(rng)
    other = rng.uniform([5, 5, 0], [6, 6, 0.2], (40000, 3))
    xyz = np.r_[tree, other]
    trunk = np.zeros(len(xyz), bool)
    trunk[:100] = True
    keep = connected_to_tree(xyz, 0.03, 10**6, trunk)
    assert keep[: len(tree)].all() and not keep[len(tree):].any()


def test_remove_outliers_counts():
    rng = np.random.default_rng(3)
    tree = _stem_and_branch(rng)
    xyz = np.r_[tree, rng.uniform([-2, -2, 0], [2, 2, 3], (30, 3))]
    r = remove_outliers(xyz, OutlierParams())
    assert r.keep.sum() + r.n_statistical + r.n_disconnected == len(xyz)
    assert r.keep[: len(tree)].mean() > 0.99 and not r.keep[len(tree):].any()
    assert r.gap == OutlierParams().component_gap


def test_sparse_cloud_gets_a_wider_gap():
    rng = np.random.default_rng(4)
    # a stem sampled at ~4 cm: a 3 cm gap would cut it into specks
    t = rng.uniform(0, 2 * np.pi, 600)
    stem = np.c_[0.15 * np.cos(t), 0.15 * np.sin(t), rng.uniform(0, 3, 600)]
    r = remove_outliers(stem, OutlierParams())
    assert r.gap > 0.05
    assert r.keep.mean() > 0.95
    assert remove_outliers(stem, OutlierParams(adaptive_gap_factor=0)).keep.mean() < 0.5
