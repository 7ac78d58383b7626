"""Node finishing: spurs folded into their fork by the points they carry; tip nodes at the branch ends."""

from __future__ import annotations

import numpy as np

from treeskel.stages.finish import _fold_sparse_spurs


def _branch(spur_points: float, arm_points: float = 20.0, through: bool = True, spur_step: float = 0.07):
    """A trunk node and a branch of 5 cm steps carrying, at 0.5 m, a side arm (10 nodes of 5 cm) and a
    spur (3 nodes of ``spur_step`` * sqrt 2); the branch goes on to 1 m when ``through``, else it ends
    in that fork. Every branch node carries 20 points except as given."""
    n_main = 20 if through else 10
    xyz = [[0.0, 0, 0]] + [[0.05 * k, 0, 0] for k in range(1, n_main + 1)]
    parent = [-1] + list(range(0, n_main))
    points = [0.0] + [20.0] * n_main
    fork = 10  # at x = 0.5
    for k in range(1, 11):
        xyz.append([0.5 + 0.035 * k, 0.035 * k, 0])
        parent.append(fork if k == 1 else len(xyz) - 2)
        points.append(arm_points)
    spur = []
    for k in range(1, 4):
        xyz.append([0.5 + spur_step * k, -spur_step * k, 0])
        parent.append(fork if k == 1 else len(xyz) - 2)
        points.append(spur_points)
        spur.append(len(xyz) - 1)
    n = len(xyz)
    is_trunk = np.zeros(n, bool)
    is_trunk[0] = True
    return (np.array(xyz), np.array(parent), np.ones(n, bool), is_trunk, np.array(points), np.full(n, 0.02), fork, spur)


def test_sparse_spur_is_folded_into_its_fork():
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _branch(spur_points=4.0)
    total = points.sum()
    _fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - 3
    assert points[fork] == 20 + 12 and points.sum() == total


def test_scanned_spur_and_the_last_child_stay():
    # carrying as many points for its length as the rest, the spur is a branch
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=40.0)
    _fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert in_tree.all()
    # a fork whose only two children are both under the threshold (arm 1.0 of the typical, spur 0.25):
    # the sparser goes, the fork keeps the other
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _branch(spur_points=0.5, arm_points=1.0, through=False)
    _fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 1.5)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - 3
    assert in_tree[fork + 1 :].sum() == 10  # the arm stays
    # a sparse chain longer than SPARSE_SPUR_MAX_LENGTH is more likely a thinly scanned branch: kept
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=4.0, spur_step=0.16)
    _fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert in_tree.all()
    # 0 keeps everything (the paper's behaviour goes through finish_nodes, which skips the call)
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=4.0)
    _fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.0)
    assert in_tree.all()


def test_a_tip_node_is_not_drawn_to_a_stray_point_far_from_its_cluster():
    from treeskel.stages.branch_nodes import BranchClusters
    from treeskel.stages.finish import _add_tips

    # trunk node 0 at the origin, cluster 0 (node 1) at x = 0.5 holding a 4 cm slice of a branch
    # running along +x, and one stray point of it 1.5 m away at x = 2.0.
    slice_pts = np.column_stack([np.linspace(0.48, 0.52, 9), np.zeros(9), np.zeros(9)])
    pts = np.vstack([slice_pts, [[2.0, 0, -0.5]]])
    clusters = BranchClusters(np.zeros(len(pts), np.int64), np.array([[0.5, 0, 0]]), pts)
    xyz = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    out = _add_tips(clusters, 1, xyz, np.array([-1, 0]), np.array([True, False]), np.array([0, 1]),
                    np.array([0.1, 0.02]), np.array([0, 10]), np.ones(2, bool))
    tip_xyz, tip_parent = out[0][2], out[1][2]
    assert tip_parent == 1
    np.testing.assert_allclose(tip_xyz, [0.5175, 0, 0], atol=1e-9)  # the slice's far end (its last cm), not the stray point
