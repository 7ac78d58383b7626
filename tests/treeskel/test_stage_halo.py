"""Stage 8a: the sparse halo (fringe) kept out of the skeleton."""

from __future__ import annotations

import dataclasses

import numpy as np

from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.params import PipelineParams
from treeskel.pipeline import skeletonise
from treeskel.stages.halo import halo_density, label_from_skeleton, sparse_halo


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


def test_a_shared_neighbour_search_gives_the_same_halo():
    bark, fringe = _branch_with_fringe(5, holes=True)
    xyz = np.r_[bark, fringe]
    every = np.ones(len(xyz), bool)
    density = halo_density(xyz, 8)
    for offset in (0, 0.5):
        alone = sparse_halo(xyz, every, ratio=1.5, offset=offset)
        assert alone.any()
        assert np.array_equal(alone, sparse_halo(xyz, every, ratio=1.5, offset=offset, density=density))


def test_halo_points_take_the_nearest_skeleton_label_or_noise():
    xyz = np.array([[0.0, 0, 0], [0.0, 0.01, 0], [0.0, 0.02, 0.02], [0.5, 0, 0]])
    halo = np.array([False, True, True, True])
    out = label_from_skeleton(xyz, halo, np.array([12, 4, 4, 4]), ~halo, 0.03, 1)
    assert out.tolist() == [12, 12, 12, 1]
    assert label_from_skeleton(xyz, halo, np.array([12, 4, 4, 4]), np.zeros(4, bool), 0.03, 1).tolist() == [12, 1, 1, 1]


def test_paper_behaviour_keeps_every_major_point():
    assert PipelineParams.paper().nodes.halo_ratio == 0
    assert PipelineParams().nodes.halo_ratio == 1.5


def _tree_with_fringed_twigs(scale: float = 1.0):
    """The hand-made tree with a 6 mm twig off every scaffold and a fringe 5-30 mm off each twig, as a
    cloud without colour and its perfect pre-processing with the twigs and fringe called minor; and
    where the twigs and the fringe start in it. ``scale`` stretches it, spacing included."""
    from tests.treeskel._trees import hand_tree, perfect_pre, tube

    tree = hand_tree(seed=4)
    rng = np.random.default_rng(4)
    twigs, fringe = [], []
    for k in range(3):
        az = 2 * np.pi * k / 3 + 0.3
        d = np.array([np.cos(az), np.sin(az), 1.0]) / np.sqrt(2)
        base = np.array([0, 0, tree.stem_top]) + 0.3 * d
        out = np.array([np.cos(az - 1.2), np.sin(az - 1.2), 0.5])
        out /= np.linalg.norm(out)
        start, end = base + 0.06 * out, base + 0.5 * out
        twig = tube(start, end, 0.006, 0.005, rng)
        twig += rng.normal(0, 0.0015, twig.shape)
        src = twig[rng.choice(len(twig), 40)]
        axis_pt = start + np.outer((src - start) @ out, out)
        normal = (src - axis_pt) / np.linalg.norm(src - axis_pt, axis=1)[:, None]
        twigs.append(twig)
        fringe.append(src + normal * (0.005 + np.abs(rng.normal(0, 0.01, 40)))[:, None])
    xyz = np.vstack([tree.xyz, *twigs, *fringe]) * scale
    n_major, n_wood = len(tree.xyz), len(tree.xyz) + sum(map(len, twigs))
    pre = perfect_pre(xyz, cylinder=((0, 0, 0.5 * scale), (0, 0, 1), 0.1 * scale))
    labels = np.where(np.arange(len(xyz)) >= n_major, L.MINOR, L.UNASSIGNED).astype(np.int32)
    return Cloud(xyz), dataclasses.replace(pre, labels=labels), n_major, n_wood


NO_TWIG_TEST = PipelineParams.model_validate({"nodes": {"minor_halo_ratio": 0}})


def test_the_pipeline_makes_the_fringe_off_twigs_noise_only_where_colour_did_not_filter_it():
    cloud, pre, n_major, n_wood = _tree_with_fringed_twigs()
    plain = skeletonise(cloud, pre).labels
    off = skeletonise(cloud, pre, NO_TWIG_TEST).labels
    assert (off[n_wood:] == L.MINOR).all()  # without the test the fringe is the twigs'
    assert (plain[n_wood:] == L.NOISE).mean() > 0.8
    assert (plain[n_major:n_wood] == L.MINOR).mean() > 0.97  # the twigs stay minor
    assert np.array_equal(plain[:n_major], off[:n_major])  # the major wood does not see it
    coloured = dataclasses.replace(pre, colour_filtered=True)
    assert (skeletonise(cloud, coloured).labels[n_wood:] == L.MINOR).all()
    assert np.array_equal(skeletonise(cloud, coloured).labels, skeletonise(cloud, coloured, NO_TWIG_TEST).labels)


def test_a_cloud_sparser_than_the_gap_rule_keeps_its_twigs():
    cloud, pre, _, n_wood = _tree_with_fringed_twigs(scale=4)  # points 1.5 cm apart, as lidar of a crown often is
    kept = skeletonise(cloud, pre).labels
    assert (kept[n_wood:] == L.MINOR).all()
    assert np.array_equal(kept, skeletonise(cloud, pre, NO_TWIG_TEST).labels)


def test_the_minor_halo_is_validated_and_off_in_the_papers_behaviour():
    import pytest
    from pydantic import ValidationError

    assert PipelineParams().nodes.minor_halo_ratio == 1.5
    assert PipelineParams.paper().nodes.minor_halo_ratio == 0
    for bad in (-0.1, 11):
        with pytest.raises(ValidationError):
            PipelineParams.model_validate({"nodes": {"minor_halo_ratio": bad}})
