"""Stage 10d: points standing off a branch's bark lose the branch's label."""

import doctest

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel import labels as L
from treeskel.params import PipelineParams
from treeskel.stages import bark_shell, halo
from treeskel.stages.bark_shell import off_bark, relabel_off_bark
from treeskel.stages.halo import nearest_node


def _tube(x0, x1, r, n, noise=0.0015, y=0.0, seed=7):
    """Bark points of a branch along x, radius r, with Gaussian noise (each call its own fixed seed)."""
    rng = np.random.default_rng(seed)
    x, a = rng.uniform(x0, x1, n), rng.uniform(0, 2 * np.pi, n)
    pts = np.c_[x, y + r * np.cos(a), r * np.sin(a)]
    return pts + rng.normal(0, noise, pts.shape)


def _fringe(x0, x1, r, n, lo=0.012, hi=0.03, seed=8):
    """Points lo..hi off the top of the same branch."""
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(x0, x1, n), rng.uniform(-0.3, 0.3, n) * r, r + rng.uniform(lo, hi, n)]


def _chain(k=4, step=0.1):
    """Trunk node 0 at the origin, then branch nodes 1..k along x."""
    xyz = np.c_[np.arange(k + 1) * step, np.zeros(k + 1), np.zeros(k + 1)]
    parent = np.arange(-1, k)
    is_trunk = np.zeros(k + 1, bool)
    is_trunk[0] = True
    return xyz, parent, is_trunk, np.ones(k + 1, bool)


def test_the_docstring_examples_run():
    assert doctest.testmod(bark_shell).failed == 0
    assert doctest.testmod(halo).failed == 0


def test_fringe_off_a_branch_is_marked_and_its_bark_kept():
    xyz, parent, is_trunk, in_tree = _chain()
    bark, fringe = _tube(0.15, 0.25, 0.015, 500), _fringe(0.15, 0.25, 0.015, 25)
    pts = np.vstack([bark, fringe])
    off = off_bark(pts, np.full(len(pts), 2), xyz, parent, is_trunk, in_tree, tolerance=0.008)
    assert off[500:].all()
    assert off[:500].mean() < 0.01


def test_noisier_bark_raises_the_threshold_with_the_fits_scatter():
    xyz, parent, is_trunk, in_tree = _chain()
    # lidar-like bark, 5 mm noise: an 8 mm threshold alone would cut a good share of it
    bark = _tube(0.15, 0.25, 0.03, 800, noise=0.005)
    off = off_bark(bark, np.full(len(bark), 2), xyz, parent, is_trunk, in_tree, tolerance=0.008)
    assert off.mean() < 0.01


def test_a_fork_node_and_a_tip_are_not_read():
    xyz, parent, is_trunk, in_tree = _chain(3)
    xyz = np.vstack([xyz, [[0.2, 0.1, 0.0]]])  # a second child of node 2: node 2 is a fork
    parent = np.r_[parent, 2]
    is_trunk, in_tree = np.r_[is_trunk, False], np.r_[in_tree, True]
    pts = np.vstack([_tube(0.15, 0.25, 0.015, 500), _fringe(0.15, 0.25, 0.015, 25)])
    # the fork, and a leaf (in the pipeline the tip node finish adds there, holding no points)
    for node in (2, 3):
        assert not off_bark(pts, np.full(len(pts), node), xyz, parent, is_trunk, in_tree, tolerance=0.008).any()


def test_trunk_nodes_and_sparse_nodes_are_not_read():
    xyz, parent, is_trunk, in_tree = _chain()
    pts = np.vstack([_tube(0.15, 0.25, 0.015, 500), _fringe(0.15, 0.25, 0.015, 25)])
    is_trunk = is_trunk.copy()
    is_trunk[2] = True
    assert not off_bark(pts, np.full(len(pts), 2), xyz, parent, is_trunk, in_tree, tolerance=0.008).any()
    few = np.vstack([_tube(0.15, 0.25, 0.015, 12), _fringe(0.15, 0.25, 0.015, 3)])
    assert not off_bark(few, np.full(len(few), 2), xyz, parent, np.eye(5, dtype=bool)[0], in_tree, tolerance=0.008).any()


def test_a_node_that_would_lose_more_than_the_share_loses_nothing(monkeypatch):
    # the bark of a second branch in the node, a quarter of its points: more than the share allowed
    xyz, parent, is_trunk, in_tree = _chain()
    second = _tube(0.15, 0.25, 0.008, 150, noise=0.0005, y=0.035, seed=9)
    pts = np.vstack([_tube(0.15, 0.25, 0.015, 450, noise=0.0005), second])
    node = np.full(len(pts), 2)
    assert not off_bark(pts, node, xyz, parent, is_trunk, in_tree, tolerance=0.008).any()
    monkeypatch.setattr(bark_shell, "_MAX_SHARE", 1.0)  # it is the share that keeps it
    assert off_bark(pts, node, xyz, parent, is_trunk, in_tree, tolerance=0.008)[450:].mean() > 0.5


def test_halo_points_are_tested_against_their_nodes_fit_but_do_not_build_it():
    xyz, parent, is_trunk, in_tree = _chain()
    # a dense fringe, all of it within the 3 cm reach of some bark point
    bark, fringe = _tube(0.15, 0.25, 0.015, 500), _fringe(0.15, 0.25, 0.015, 200, hi=0.022)
    near = np.array([[0.2, 0.0, 0.0155]])  # a halo point on the bark
    pts = np.vstack([bark, fringe, near])
    node = np.r_[np.full(500, 2), np.full(201, -1)]
    is_halo = node < 0
    tested = nearest_node(pts, is_halo, node, 0.03)
    assert (tested[500:] == 2).all() and (tested[:500] == -1).all()
    off = off_bark(pts, node, xyz, parent, is_trunk, in_tree, tolerance=0.008, tested_node=tested)
    assert off[500:700].all() and not off[700]
    assert off[:500].mean() < 0.01


def test_zero_tolerance_marks_nothing():
    xyz, parent, is_trunk, in_tree = _chain()
    pts = np.vstack([_tube(0.15, 0.25, 0.015, 500), _fringe(0.15, 0.25, 0.015, 25)])
    assert not off_bark(pts, np.full(len(pts), 2), xyz, parent, is_trunk, in_tree, tolerance=0).any()


def test_off_bark_points_touching_minor_wood_become_minor_the_rest_noise():
    xyz = np.array([[0.0, 0, 0], [0.004, 0, 0], [0.3, 0, 0], [0.6, 0, 0], [0.9, 0, 0]])
    labels = np.array([L.MINOR, 11, 12, L.TRUNK, 11])
    off = np.array([False, True, True, True, False])
    out = relabel_off_bark(xyz, labels, off)
    assert out.tolist() == [L.MINOR, L.MINOR, L.NOISE, L.TRUNK, 11]  # the trunk point is not a branch's
    assert labels.tolist() == [L.MINOR, 11, 12, L.TRUNK, 11]  # the input is not changed


def test_bark_tolerance_is_validated_and_off_in_the_papers_behaviour():
    assert PipelineParams().graph.bark_tolerance == 0.008
    assert PipelineParams().graph.bark_with_colour is False
    assert PipelineParams.paper().graph.bark_tolerance == 0
    for bad in (-0.001, 0.2):
        with pytest.raises(ValidationError):
            PipelineParams.model_validate({"graph": {"bark_tolerance": bad}})


def _fringed_tree():
    """The hand-made tree with a fringe 1.2-3 cm over the middle of every scaffold, taken for major wood."""
    from tests.treeskel._trees import hand_tree

    tree = hand_tree(seed=3)
    rng = np.random.default_rng(3)
    fringe = []
    for k in range(3):
        az = 2 * np.pi * k / 3 + 0.3
        d = np.array([np.cos(az), np.sin(az), 1.0]) / np.sqrt(2)
        up = np.array([-d[0], -d[1], 1.0 / d[2] - d[2]])  # the scaffold's upper side, across its axis
        up /= np.linalg.norm(up)
        t = rng.uniform(0.25, 0.5, 60)
        fringe.append(np.array([0, 0, tree.stem_top]) + np.outer(t, d) + np.outer(0.045 + rng.uniform(0.012, 0.03, 60), up))
    xyz = np.vstack([tree.xyz, *fringe])
    return xyz, len(tree.xyz)


def test_the_pipeline_relabels_the_fringe_only_where_colour_did_not_filter_it():
    import dataclasses

    from tests.treeskel._trees import perfect_pre
    from treeskel.cloud import Cloud
    from treeskel.pipeline import skeletonise

    xyz, n_bark = _fringed_tree()
    pre = perfect_pre(xyz)
    cloud = Cloud(xyz)
    unfiltered = skeletonise(cloud, pre).labels
    filtered = skeletonise(cloud, dataclasses.replace(pre, colour_filtered=True)).labels
    off = skeletonise(cloud, pre, PipelineParams.model_validate({"graph": {"bark_tolerance": 0}})).labels
    forced = skeletonise(cloud, dataclasses.replace(pre, colour_filtered=True),
                         PipelineParams.model_validate({"graph": {"bark_with_colour": True}})).labels
    assert (off[n_bark:] >= L.LEADING_BASE).mean() > 0.9  # without the stage the fringe is the branch's
    assert (unfiltered[n_bark:] == L.NOISE).mean() > 0.8
    assert (unfiltered[:n_bark] == off[:n_bark]).mean() > 0.99  # the bark keeps its labels
    assert np.array_equal(filtered, off)
    assert np.array_equal(forced, unfiltered)
