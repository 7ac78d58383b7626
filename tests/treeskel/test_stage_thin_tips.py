"""Stage 9c: branch ends and side spurs that run on into shoots are cut back."""

import numpy as np
import pytest

from treeskel.params import PipelineParams
from treeskel.stages.thin_tips import major_share, thin_tips


def _line(n):
    return np.c_[np.arange(n) * 0.05, np.zeros(n), np.zeros(n)]


def test_a_tip_is_cut_back_to_the_first_node_that_is_mostly_major():
    parent = np.arange(-1, 6)  # trunk 0, branch 1..6
    share = np.array([1, 1, 1, 0.8, 0.45, 0.2, 0.3])
    cut = thin_tips(parent, np.ones(7, bool), 1, share, _line(7), min_share=0.5, max_length=1.0)
    assert cut.tolist() == [False, False, False, False, True, True, True]


def test_a_cut_stops_at_a_fork_and_above_the_trunk():
    # trunk 0; 1 on the trunk with share 0.1 (stays: the chain's base); 2 a fork of share 0.1 with
    # children 3 (shoot, cut) and 4 (major, stays), so the fork keeps a child and stays.
    parent = np.array([-1, 0, 1, 2, 2])
    share = np.array([1, 0.1, 0.1, 0.1, 0.9])
    cut = thin_tips(parent, np.ones(5, bool), 1, share, _line(5), min_share=0.5, max_length=1.0)
    assert cut.tolist() == [False, False, False, True, False]
    # A chain of shoot hanging right from the trunk keeps its first node.
    parent = np.array([-1, 0, 1, 2])
    cut = thin_tips(parent, np.ones(4, bool), 1, np.array([1, 0.1, 0.1, 0.1]), _line(4), min_share=0.5, max_length=1.0)
    assert cut.tolist() == [False, False, True, True]


def test_a_cut_goes_back_at_most_max_length():
    parent = np.arange(-1, 9)
    share = np.r_[1.0, np.full(9, 0.1)]
    cut = thin_tips(parent, np.ones(10, bool), 1, share, _line(10), min_share=0.5, max_length=0.12)
    assert cut.sum() == 2  # 5 cm per node: two steps back is 10 cm, a third would be 15
    assert cut[-2:].all()


def test_nothing_is_cut_at_zero_and_unreached_nodes_are_left_alone():
    parent = np.arange(-1, 3)
    share = np.array([1, 1, 0.1, 0.1])
    assert not thin_tips(parent, np.ones(4, bool), 1, share, _line(4), min_share=0, max_length=1).any()
    reached = np.array([True, True, True, False])
    parent = np.array([-1, 0, 1, -1])
    cut = thin_tips(parent, reached, 1, share, _line(4), min_share=0.5, max_length=1)
    assert cut.tolist() == [False, False, True, False]


def test_major_share_counts_minor_points_by_their_nearest_node():
    graph = np.array([[0, 0, 0], [0.1, 0, 0]], float)
    node = np.array([0, 1])
    minor = np.array([[0.005, 0, 0], [0.009, 0, 0], [0.102, 0, 0], [0.5, 0, 0]])  # the last is too far
    share = major_share(graph, node, minor, 3, radius=0.015)
    assert share.tolist() == pytest.approx([1 / 3, 1 / 2, 1.0])


def test_the_paper_behaviour_cuts_nothing():
    p = PipelineParams.paper().graph
    assert p.min_tip_share == 0
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"graph": {"min_tip_share": 1.5}})
