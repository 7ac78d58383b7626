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


def test_the_stem_is_followed_through_a_junction_node_pulled_off_its_axis():
    # Trunk slices 0-1 up z. Above the top slice the stem goes on: 2 (on the axis), then 3, the node
    # holding scaffold 5's base (its centre pulled 12 cm off the axis), then 4 on the axis again,
    # which divides into scaffolds 6 and 7.
    parent = np.array([-1, 0, 1, 2, 3, 3, 4, 4])
    centres = np.array([[0, 0, 0], [0, 0, 0.5], [0, 0, 0.6], [0.12, 0, 0.7], [0, 0, 0.8], [0.4, 0, 0.9],
                        [-0.3, 0, 1.1], [0.1, 0.3, 1.1]], float)
    points = np.array([0, 0, 50, 50, 50, 300, 300, 300])
    in_stem = np.array([True, True, True, False, True, False, False, False])
    lb = find_leading_branches(parent, np.ones(8, bool), 2, centres, points, NO_ADJ, merge_small=0.0,
                               split_share=0.15, split_reach=0.5, in_stem=in_stem)
    # Three leading branches, not one: the stem up to the last division is trunk.
    assert len(lb.base_nodes) == 3
    assert len({int(lb.branch_of_node[k]) for k in (5, 6, 7)}) == 3
    assert lb.stem_top == 4


def test_the_first_node_above_the_trunk_may_be_the_off_axis_junction():
    # Node 2, right above the top slice, holds scaffold 4's base; the stem goes on at 3 and divides into 5, 6.
    parent = np.array([-1, 0, 1, 2, 2, 3, 3])
    centres = np.array([[0, 0, 0], [0, 0, 0.5], [0.14, 0, 0.6], [0, 0, 0.75], [0.4, 0, 0.7], [-0.3, 0, 1.0],
                        [0.1, 0.3, 1.0]], float)
    points = np.array([0, 0, 50, 50, 300, 300, 300])
    in_stem = np.array([True, True, False, True, False, False, False])
    lb = find_leading_branches(parent, np.ones(7, bool), 2, centres, points, NO_ADJ, merge_small=0.0,
                               split_share=0.15, split_reach=0.5, in_stem=in_stem)
    assert len({int(lb.branch_of_node[k]) for k in (4, 5, 6)}) == 3


def test_the_stem_is_followed_through_a_thick_scaffold_base_spanning_several_nodes():
    # Above the top slice (1, z 0.5) nodes 2-4 (z 0.55-0.61) hold a thick scaffold's base, their centres
    # pulled 8 cm off the axis; the scaffold itself, 8, leaves node 4; the stem comes back into its tube
    # at 5 (z 0.64) and divides at 6 into scaffolds 9 and 10. Nodes 2 and 3 are stem: their heaviest line
    # of descent is back in the tube within STEM_LOOKAHEAD (10 cm) of rise.
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 5, 4, 6, 6])
    centres = np.array([[0, 0, 0], [0, 0, 0.5], [0.08, 0, 0.55], [0.08, 0, 0.58], [0.08, 0, 0.61], [0, 0, 0.64],
                        [0, 0, 0.7], [0, 0.02, 0.66], [0.5, 0, 0.8], [-0.4, 0, 1.1], [0.1, 0.4, 1.1]], float)
    points = np.array([0, 0, 50, 50, 50, 50, 50, 2, 300, 300, 300])
    in_stem = np.array([True, True, False, False, False, True, True, True, False, False, False])
    lb = find_leading_branches(parent, np.ones(11, bool), 2, centres, points, NO_ADJ, merge_small=0.0,
                               split_share=0.15, split_reach=0.3, in_stem=in_stem, stem_axis=np.array([0, 0, 1.0]))
    assert lb.stem_top == 6
    assert len({int(lb.branch_of_node[k]) for k in (8, 9, 10)}) == 3
    # A scaffold that leaves the tube for good is not stem, however heavy: with the tube's return
    # further up than the look-ahead, the same nodes are one leading branch.
    far = centres.copy()
    far[5:8, 2] += 0.2
    far[9:, 2] += 0.2
    lb = find_leading_branches(parent, np.ones(11, bool), 2, far, points, NO_ADJ, merge_small=0.0,
                               split_share=0.15, split_reach=0.3, in_stem=in_stem, stem_axis=np.array([0, 0, 1.0]))
    assert lb.stem_top == -1 and len(lb.base_nodes) == 1


def test_the_stem_reach_is_its_rise_not_the_zigzag_path_of_its_nodes():
    # Above the top slice (1, z 0.5) the stem's nodes 2-6 step 10 cm sideways at every 5 cm of rise
    # (level-set nodes of a thick stem): 41 cm of path but 20 cm of rise from node 2 to node 6, where
    # it divides into scaffolds 7 and 8. Within a reach of 30 cm of rise, that is the stem dividing.
    z = [0.55, 0.6, 0.65, 0.7, 0.75]
    x = [0.05, -0.05, 0.05, -0.05, 0.0]
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 6, 6])
    centres = np.array([[0, 0, 0], [0, 0, 0.5]] + [[xi, 0, zi] for xi, zi in zip(x, z, strict=True)]
                       + [[-0.4, 0, 1.1], [0.4, 0.1, 1.1]], float)
    points = np.array([0, 0, 50, 50, 50, 50, 50, 300, 300])
    path = np.linalg.norm(np.diff(centres[2:7], axis=0), axis=1).sum()
    assert path > 0.4
    kw = dict(merge_small=0.0, split_share=0.15, split_reach=0.3, in_stem=np.ones(9, bool))
    up = find_leading_branches(parent, np.ones(9, bool), 2, centres, points, NO_ADJ, stem_axis=np.array([0, 0, 1.0]), **kw)
    assert up.stem_top == 6 and len(up.base_nodes) == 2
    # Measured along the path (no axis given) the same stem is one leading branch.
    along_path = find_leading_branches(parent, np.ones(9, bool), 2, centres, points, NO_ADJ, **kw)
    assert along_path.stem_top == -1 and len(along_path.base_nodes) == 1
