"""Stage 9d: side branches the branch forest is unsure of are folded into minor wood."""

import numpy as np
import pytest

from treeskel.params import PipelineParams
from treeskel.stages.unsure_branches import node_confidence, unsure_branches


def _tree():
    # trunk 0-1; branch 2-3-4 off trunk node 1; side branch 5-6 off 3 (with 7 on 6); side branch 8 off 3
    parent = np.array([-1, 0, 1, 2, 3, 3, 5, 6, 3])
    points = np.array([500, 500, 80, 80, 80, 10, 10, 10, 10])
    return parent, points


def test_a_side_branch_under_the_confidence_is_cut_with_what_it_carries():
    parent, points = _tree()
    confidence = np.array([1, 1, 0.95, 0.95, 0.9, 0.6, 0.72, 0.62, 0.95])
    cut = unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.7)
    # 5-6-7 weighs (0.6 + 0.72 + 0.62) / 3 = 0.647: cut whole, though node 6 alone is over 0.7
    assert cut.tolist() == [False, False, False, False, False, True, True, True, False]


def test_the_mean_is_weighted_by_points_and_the_carrier_is_never_cut():
    parent, points = _tree()
    points = points.copy()
    # side branch 5-6-7 (not the carrier: 4 carries 80 points): per node 0.6 / 0.9 / 0.6, a plain
    # mean of 0.7; weighted by 2 / 20 / 2 points it is 0.875, and it stays
    points[5:8] = (2, 20, 2)
    confidence = np.array([1, 1, 0.95, 0.95, 0.9, 0.6, 0.9, 0.6, 0.95])
    assert not unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.8).any()
    # the other way round (20 / 2 / 20) the weighted mean is 0.614: cut
    points[5:8] = (20, 2, 20)
    cut = unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.8)
    assert cut.tolist() == [False, False, False, False, False, True, True, True, False]
    # the carrier is chosen by points: with the side branch heavier, node 4 is the side branch
    points[6] = 100
    confidence = np.array([1, 1, 0.95, 0.95, 0.1, 0.6, 0.8, 0.6, 0.95])
    cut = unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.7)
    assert cut.tolist() == [False, False, False, False, True, False, False, False, False]


def test_trunk_nodes_and_unreached_nodes_stay_and_zero_cuts_nothing():
    parent, points = _tree()
    confidence = np.full(9, 0.1)
    assert not unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0).any()
    cut = unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.7)
    assert not cut[:2].any()
    # an unreached subtree (its parent links left in place) is not judged
    reached = np.ones(9, bool)
    reached[5:8] = False
    doubt = np.where((np.arange(9) >= 5) & (np.arange(9) <= 7), 0.1, 1.0)
    cut = unsure_branches(parent, reached, 2, doubt, points, min_confidence=0.7)
    assert not cut.any()
    # a trunk slice lighter than a branch beside it is the side child there, and still never cut
    parent = np.array([-1, 0, 1, 1, 3])
    points = np.array([100, 100, 5, 200, 200])
    confidence = np.array([1.0, 1.0, 0.1, 1.0, 1.0])
    assert not unsure_branches(parent, np.ones(5, bool), 3, confidence, points, min_confidence=0.7).any()


def test_a_leading_branch_the_forest_doubts_goes_too():
    # two branches off trunk node 1: trunk slice 2 carries on, branch 3-4 is doubted
    parent = np.array([-1, 0, 1, 1, 3])
    points = np.array([100, 100, 100, 20, 20])
    confidence = np.array([1, 1, 1, 0.55, 0.6])
    cut = unsure_branches(parent, np.ones(5, bool), 3, confidence, points, min_confidence=0.7)
    assert cut.tolist() == [False, False, False, True, True]


def test_node_confidence_is_the_mean_probability_of_its_points():
    conf, count = node_confidence(np.array([0, 0, 2]), np.array([0.5, 1.0, 0.8]), 4)
    assert conf.tolist() == pytest.approx([0.75, 1.0, 0.8, 1.0])
    assert count.tolist() == [2, 0, 1, 0]


def test_the_paper_behaviour_cuts_nothing_and_the_parameter_is_validated():
    assert PipelineParams.paper().graph.min_side_confidence == 0
    assert PipelineParams().graph.min_side_confidence == 0.7
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"graph": {"min_side_confidence": 1.5}})


def test_the_threshold_is_a_share_of_the_trees_typical_confidence():
    from treeskel.stages.unsure_branches import typical_confidence

    parent, points = _tree()
    # a tree the forest is unsure of everywhere (a real cloud far from its training trees): nothing is cut
    confidence = np.array([0.6, 0.6, 0.6, 0.58, 0.6, 0.52, 0.55, 0.53, 0.6])
    typical = typical_confidence(np.repeat(confidence, points))
    assert typical == pytest.approx(0.6)
    assert not unsure_branches(parent, np.ones(9, bool), 2, confidence, points, min_confidence=0.7, typical=typical).any()
    # the same side branch in a tree the forest is sure of goes
    sure = np.where(np.arange(9) < 5, 0.99, confidence)
    typical = typical_confidence(np.repeat(sure, points))
    cut = unsure_branches(parent, np.ones(9, bool), 2, sure, points, min_confidence=0.7, typical=typical)
    assert cut.tolist() == [False, False, False, False, False, True, True, True, True]
    assert typical_confidence(np.zeros(0)) == 1.0


def test_in_the_pipeline_a_doubted_side_branch_becomes_minor_wood():
    from dataclasses import replace

    from tests.treeskel._trees import hand_tree, perfect_pre
    from treeskel import labels as L
    from treeskel.cloud import Cloud
    from treeskel.pipeline import skeletonise

    tree = hand_tree(seed=1)
    cloud = Cloud(tree.xyz)
    # the forest is sure of all wood but the first scaffold's side branch (the thin tube off it)
    side = (tree.truth == L.leading(1)) & (np.linalg.norm(tree.xyz - tree.forks[1], axis=1) > 0.08)
    side &= np.abs((tree.xyz - tree.forks[1]) @ np.array([0.0, 0.0, 1.0])) < 0.4
    probability = np.where(side, 0.55, 0.99)
    plain = skeletonise(cloud, perfect_pre(tree.xyz), PipelineParams())  # no probabilities: the stage is off
    assert plain.report.counts["n_unsure_nodes_cut"] == 0
    pre = replace(perfect_pre(tree.xyz))
    object.__setattr__(pre, "major_probability", probability)
    doubted = skeletonise(cloud, pre, PipelineParams())
    assert doubted.report.counts["n_unsure_nodes_cut"] > 0
    became_minor = (doubted.labels == L.MINOR) & (plain.labels != L.MINOR)
    assert became_minor.any() and side[became_minor].mean() > 0.8
    assert not ((doubted.labels == L.MINOR) & ~side & (plain.labels != L.MINOR)).sum() > 0.05 * became_minor.sum()
    paper = skeletonise(cloud, pre, PipelineParams.paper())
    assert paper.report.counts["n_unsure_nodes_cut"] == 0
