"""Stage 10: leading branches, their ids, merging of small subtrees."""

import numpy as np

from treeskel.stages.graph import Adjacency
from treeskel.stages.leading import depth_order, find_leading_branches

NO_ADJ = Adjacency(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))


def _star():
    # trunk 0-1; branch A: 2 -> 3 -> 4 on trunk 1; branch B: 5 -> 6 on trunk 0; tiny C: 7 on trunk 1
    parent = np.array([-1, 0, 1, 2, 3, 0, 5, 1])
    centres = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, 1], [0, 1, 0], [0, 2, 0], [1.1, 0.1, 1]], float)
    points = np.array([0, 0, 100, 100, 100, 100, 100, 2])
    return parent, centres, points


def test_subtrees_on_the_trunk_are_leading_branches_largest_first():
    parent, centres, points = _star()
    lb = find_leading_branches(parent, np.ones(8, bool), 2, centres, points, NO_ADJ, merge_small=0.0)
    assert lb.base_nodes.tolist() == [2, 5, 7]
    assert lb.branch_of_node.tolist() == [0, 0, 1, 1, 1, 2, 2, 3]


def test_a_small_subtree_touching_a_bigger_branch_is_merged_into_it():
    parent, centres, points = _star()
    adj = Adjacency(np.array([2]), np.array([7]), np.array([0.01]))
    lb = find_leading_branches(parent, np.ones(8, bool), 2, centres, points, adj, merge_small=0.05)
    assert lb.base_nodes.tolist() == [2, 5]
    assert lb.branch_of_node[7] == 1
    assert lb.parent[7] == 2  # re-hung from the node it touches


def test_a_small_subtree_touching_nothing_stays_a_small_trunk_branch():
    parent, centres, points = _star()
    lb = find_leading_branches(parent, np.ones(8, bool), 2, centres, points, NO_ADJ, merge_small=0.05)
    assert len(lb.base_nodes) == 3


def test_unreached_nodes_belong_to_no_branch():
    parent, centres, points = _star()
    reached = np.ones(8, bool)
    reached[[5, 6]] = False
    parent[[5, 6]] = -1
    lb = find_leading_branches(parent, reached, 2, centres, points, NO_ADJ, merge_small=0.0)
    assert lb.branch_of_node[5] == 0 and lb.branch_of_node[6] == 0


def test_depth_order_puts_parents_first():
    parent = np.array([-1, 0, 1, 1, 3, 4])
    order = depth_order(parent, np.ones(6, bool))
    pos = {v: i for i, v in enumerate(order)}
    assert all(pos[parent[v]] < pos[v] for v in range(1, 6))
