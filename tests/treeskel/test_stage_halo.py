"""Stage 8a: the sparse halo (fringe) kept out of the skeleton."""

from __future__ import annotations

import numpy as np

from treeskel.params import PipelineParams
from treeskel.stages.halo import label_from_skeleton, sparse_halo


def _branch_with_fringe(seed: int = 0, holes: bool = False):
    """A 2 cm-radius branch sampled at about 5 mm, and a sparse fringe 5-30 mm off its upper side."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 1.0, 0.005)
    a = np.arange(0, 2 * np.pi, 0.25)
    tt, aa = np.meshgrid(t, a, indexing="ij")
    bark = np.c_[tt.ravel(), 0.02 * np.cos(aa.ravel()), 0.02 * np.sin(aa.ravel())]
    bark += rng.normal(0, 0.0015, bark.shape)
    if holes:  # occlusion holes of 4-8 cm
        keep = np.ones(len(bark), bool)
        for c in rng.uniform(0, 1, 6):
            keep &= ~((np.abs(bark[:, 0] - c) < rng.uniform(0.02, 0.04)) & (bark[:, 2] > 0))
        bark = bark[keep]
    up = np.flatnonzero(bark[:, 2] > 0.01)
    src = rng.choice(up, 80)
    normal = bark[src] * np.array([0, 1, 1]) / 0.02
    fringe = bark[src] + normal * (0.005 + np.abs(rng.normal(0, 0.01, 80)))[:, None]
    return bark, fringe


def test_fringe_is_flagged_and_bark_is_not():
    bark, fringe = _branch_with_fringe()
    xyz = np.r_[bark, fringe]
    halo = sparse_halo(xyz, np.ones(len(xyz), bool), ratio=1.5)
    assert halo[: len(bark)].mean() < 0.005
    assert halo[len(bark):].mean() > 0.3


def test_hole_edges_stay_with_the_plane_test():
    bark, fringe = _branch_with_fringe(1, holes=True)
    xyz = np.r_[bark, fringe]
    with_plane = sparse_halo(xyz, np.ones(len(xyz), bool), ratio=1.5, offset=0.5)
    without = sparse_halo(xyz, np.ones(len(xyz), bool), ratio=1.5, offset=0)
    assert with_plane[: len(bark)].sum() <= without[: len(bark)].sum()
    assert with_plane[: len(bark)].mean() < 0.01


def test_only_candidates_and_ratio_zero():
    bark, fringe = _branch_with_fringe(2)
    xyz = np.r_[bark, fringe]
    none = np.zeros(len(xyz), bool)
    assert not sparse_halo(xyz, none, ratio=1.5).any()
    assert not sparse_halo(xyz, np.ones(len(xyz), bool), ratio=0).any()
    only_bark = np.r_[np.ones(len(bark), bool), np.zeros(len(fringe), bool)]
    assert not sparse_halo(xyz, only_bark, ratio=1.5)[len(bark):].any()


def test_halo_points_take_the_nearest_skeleton_label_or_noise():
    xyz = np.array([[0.0, 0, 0], [0.0, 0.01, 0], [0.0, 0.02, 0.02], [0.5, 0, 0]])
    halo = np.array([False, True, True, True])
    out = label_from_skeleton(xyz, halo, np.array([12, 4, 4, 4]), ~halo, 0.03, 1)
    assert out.tolist() == [12, 12, 12, 1]
    assert label_from_skeleton(xyz, halo, np.array([12, 4, 4, 4]), np.zeros(4, bool), 0.03, 1).tolist() == [12, 1, 1, 1]


def test_paper_behaviour_keeps_every_major_point():
    assert PipelineParams.paper().nodes.halo_ratio == 0
    assert PipelineParams().nodes.halo_ratio == 1.5
