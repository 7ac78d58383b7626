"""Side spurs folded into their fork: by the points they carry, how they wind, their length where the fork moved, and
whether they ever leave another branch's bark."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel.params import PipelineParams
from treeskel.stages.spurs import (
    WINDING_SPUR_MAX_REACH,
    bark_clearance,
    bark_radius,
    fold_bark_spurs,
    fold_sparse_spurs,
    fold_winding_spurs,
    refold_short_spurs,
)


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
    fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - 3
    assert points[fork] == 20 + 12 and points.sum() == total


def test_scanned_spur_and_the_last_child_stay():
    # carrying as many points for its length as the rest, the spur is a branch
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=40.0)
    fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert in_tree.all()
    # a fork whose only two children are both under the threshold (arm 1.0 of the typical, spur 0.25):
    # the sparser goes, the fork keeps the other
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _branch(spur_points=0.5, arm_points=1.0, through=False)
    fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 1.5)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - 3
    assert in_tree[fork + 1 :].sum() == 10  # the arm stays
    # a sparse chain longer than SPARSE_SPUR_MAX_LENGTH is more likely a thinly scanned branch: kept
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=4.0, spur_step=0.16)
    fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.2)
    assert in_tree.all()
    # 0 keeps everything (the paper's behaviour goes through finish_nodes, which skips the call)
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _branch(spur_points=4.0)
    fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.0)
    assert in_tree.all()



def _with_spur(path):
    """The straight branch of :func:`_branch` with its side arm, and a spur through ``path`` (offsets
    from the fork at x = 0.5) instead of the straight one."""
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _branch(spur_points=20.0)
    xyz, parent, points = xyz[: spur[0]], parent[: spur[0]], points[: spur[0]]
    spur = []
    for k, step in enumerate(path):
        xyz = np.vstack([xyz, xyz[fork] + np.asarray(step, float)])
        parent = np.append(parent, fork if k == 0 else len(xyz) - 2)
        points = np.append(points, 20.0)
        spur.append(len(xyz) - 1)
    n = len(xyz)
    return xyz, parent, np.ones(n, bool), np.r_[True, np.zeros(n - 1, bool)], points, fork, spur


#: Out 8 cm, round and back to 3 cm from the fork: 0.21 m of path for 3 cm of reach.
LOOP = [(0.04, -0.03, 0), (0.08, -0.03, 0), (0.09, 0.0, 0.03), (0.06, 0.02, 0.04), (0.02, 0.01, 0.02)]


def test_a_spur_winding_back_to_its_fork_is_folded_into_it():
    xyz, parent, in_tree, is_trunk, points, fork, spur = _with_spur(LOOP)
    total = points.sum()
    fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, 0.6)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - len(spur)
    assert points[fork] == 20 + 20 * len(spur) and points.sum() == total


def test_straight_or_far_reaching_spurs_and_the_last_child_stay():
    # the same number of nodes running straight out: a branch
    straight = [(0.035 * k, -0.035 * k, 0) for k in range(1, 6)]
    xyz, parent, in_tree, is_trunk, points, _, _ = _with_spur(straight)
    fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, 0.6)
    assert in_tree.all()
    # winding, but its tip ends as far from the fork as WINDING_SPUR_MAX_REACH: it reaches out like a branch
    far = [(0.0, -0.12, 0), (0.1, -0.12, 0), (0.2, -0.12, 0), (0.2, 0.0, 0), (0.2, 0.2, 0), (0.1, 0.2, 0),
           (WINDING_SPUR_MAX_REACH, 0.0, 0.0)]  # fmt: skip
    xyz, parent, in_tree, is_trunk, points, _, _ = _with_spur(far)
    fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, 0.6)
    assert in_tree.all()
    # a loop that is its fork's only child stays (the fork is then the branch's end)
    xyz, parent, in_tree, is_trunk, points, fork, spur = _with_spur(LOOP)
    keep = np.ones(len(xyz), bool)
    keep[fork + 1 : spur[0]] = False  # drop the main branch beyond the fork and the side arm
    in_tree &= keep
    fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, 0.6)
    assert in_tree[spur].all()
    # 0 keeps everything
    xyz, parent, in_tree, is_trunk, points, _, _ = _with_spur(LOOP)
    fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, 0.0)
    assert in_tree.all()


#: Two nodes straight out from the fork: 0.113 m of spur, over the 0.10 m fold length where the fork is.
SHORT_SPUR = [(0.04, -0.04, 0), (0.08, -0.08, 0)]


def test_a_spur_the_moved_fork_leaves_short_is_folded_and_a_fork_left_with_one_child_goes_back():
    xyz, parent, in_tree, is_trunk, points, fork, spur = _with_spur(SHORT_SPUR)
    # the fork where it was: the spur is 0.113 m long and stays
    after = xyz.copy()
    refold_short_spurs(xyz, after, parent, in_tree, is_trunk, points, 0.10)
    assert in_tree.all()
    # moved 2.8 cm out along the spur (where the arms meet), the fork leaves it 0.085 m long: folded
    after = xyz.copy()
    after[fork] += (0.02, -0.02, 0)
    total = points.sum()
    refold_short_spurs(xyz, after, parent, in_tree, is_trunk, points, 0.10)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - len(spur)
    assert points[fork] == 20 + 20 * len(spur) and points.sum() == total
    np.testing.assert_allclose(after[fork], xyz[fork] + (0.02, -0.02, 0))  # still a fork of the main branch and the arm
    # without the side arm the fork keeps one child once the spur is folded: back to its centre
    xyz, parent, in_tree, is_trunk, points, fork, spur = _with_spur(SHORT_SPUR)
    in_tree[fork + 11 : spur[0]] = False  # the side arm's 10 nodes
    after = xyz.copy()
    after[fork] += (0.02, -0.02, 0)
    refold_short_spurs(xyz, after, parent, in_tree, is_trunk, points, 0.10)
    assert not in_tree[spur].any()
    np.testing.assert_array_equal(after[fork], xyz[fork])


def test_spur_straightness_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().graph.min_spur_straightness == 0.6
    assert PipelineParams.paper().graph.min_spur_straightness == 0
    for bad in (-0.1, 1.0):
        with pytest.raises(ValidationError):
            PipelineParams.model_validate({"graph": {"min_spur_straightness": bad}})


def test_refold_spurs_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().graph.refold_spurs is True
    assert PipelineParams.paper().graph.refold_spurs is False
    with pytest.raises(ValidationError):
        PipelineParams.model_validate({"graph": {"refold_spurs": "sometimes"}})


def _bark_spur(path, radius: float = 0.05):
    """A branch of radius ``radius`` along +x with a side arm at x = 0.5 (as in :func:`_branch`) and a
    spur through ``path`` (offsets from the fork)."""
    xyz, parent, in_tree, is_trunk, points, fork, spur = _with_spur(path)
    return xyz, parent, in_tree, is_trunk, points, np.full(len(xyz), radius), fork, spur


#: Four nodes running on along the branch, 5 cm off its axis: on the bark of a 5 cm branch.
ON_BARK = [(0.05 * k, 0.0, 0.05) for k in range(1, 5)]


def test_a_spur_along_another_branch_s_bark_is_folded_into_its_fork():
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _bark_spur(ON_BARK)
    total = points.sum()
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03)
    assert not in_tree[spur].any() and in_tree.sum() == len(in_tree) - len(spur)
    assert points[fork] == 20 + 20 * len(spur) and points.sum() == total


def test_a_spur_leaving_the_bark_and_the_last_child_stay():
    # the same spur 6 cm off the bark (11 cm off the axis of the 5 cm branch): a branch running beside it
    beside = [(0.05 * k, 0.0, 0.11) for k in range(1, 5)]
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _bark_spur(beside)
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03)
    assert in_tree.all()
    # starting on the bark but leaving it: its far nodes stand clear
    leaving = [(0.04 * k, 0.0, 0.05 + 0.04 * k) for k in range(1, 5)]
    xyz, parent, in_tree, is_trunk, points, radius, _, _ = _bark_spur(leaving)
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03)
    assert in_tree.all()
    # on a branch of 2 cm radius the 5 cm offset is 3 cm off its bark: kept under 2.9 cm, folded at 4 cm
    xyz, parent, in_tree, is_trunk, points, radius, _, spur = _bark_spur(ON_BARK, radius=0.02)
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.029)
    assert in_tree.all()
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.04)
    assert not in_tree[spur].any()
    # two spurs back along the bark on either side, the fork's only children: the closer goes, the other
    # stays as the fork's last child (the fork is then the branch's end)
    back = [(-0.05 * k, 0.0, 0.05) for k in range(1, 5)]
    xyz, parent, in_tree, is_trunk, points, radius, fork, first = _bark_spur(back)
    in_tree[fork + 1 : first[0]] = False  # the main branch beyond the fork and the side arm
    xyz = np.vstack([xyz, xyz[fork] + np.array([(-0.05 * k, 0.0, -0.04) for k in range(1, 5)])])
    second = list(range(len(parent), len(xyz)))
    parent = np.concatenate([parent, [fork] + second[:-1]])
    in_tree, is_trunk = np.r_[in_tree, np.ones(4, bool)], np.r_[is_trunk, np.zeros(4, bool)]
    points, radius = np.r_[points, np.full(4, 20.0)], np.r_[radius, np.full(4, 0.05)]
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03)
    assert in_tree[first].all() and not in_tree[second].any()  # the second hugs the bark 1 cm closer


def test_a_fork_a_bark_spur_leaves_with_one_child_goes_back_to_its_centre():
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _bark_spur(ON_BARK)
    before = xyz.copy()
    xyz[fork] += (0.01, 0.0, 0.02)  # where its arms' axes met
    # the main branch and the side arm stay: still a fork, where it was placed
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03, before=before)
    assert not in_tree[spur].any()
    np.testing.assert_allclose(xyz[fork], before[fork] + (0.01, 0.0, 0.02))
    # without the side arm the spur was its second child: the fork goes back to its centre
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _bark_spur(ON_BARK)
    in_tree[fork + 11 : spur[0]] = False  # the side arm's 10 nodes
    before = xyz.copy()
    xyz[fork] += (0.01, 0.0, 0.02)
    fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, 0.03, before=before)
    assert not in_tree[spur].any()
    np.testing.assert_array_equal(xyz[fork], before[fork])


def test_bark_clearance_takes_the_widest_radius_along_the_branch():
    # every node 1 cm thick but the branch's second node beyond the fork, 5 cm thick: a slice that saw
    # only part of the ring is short, and its neighbours along the branch carry the 5 cm to it
    xyz, parent, in_tree, is_trunk, points, radius, fork, spur = _bark_spur(ON_BARK)
    radius[:] = 0.01
    radius[fork + 2] = 0.05
    wide = bark_radius(parent, in_tree, radius)
    np.testing.assert_allclose(wide[fork + 1 : fork + 4], 0.05)
    assert wide[fork + 4] == 0.01
    # the first and last spur nodes lie on the bark of the widened nodes, diagonally: 7.07 - 5 cm
    np.testing.assert_allclose(bark_clearance(xyz, in_tree, wide, np.array(spur)), np.hypot(0.05, 0.05) - 0.05)
    # with each node's own radius the last spur node is 4 cm off the 1 cm branch beside it
    np.testing.assert_allclose(bark_clearance(xyz, in_tree, radius, np.array(spur)), 0.04)
    # missing radii count as 0, and a tree of the spur alone has no bark to hug
    radius[:] = np.nan
    np.testing.assert_allclose(bark_clearance(xyz, in_tree, bark_radius(parent, in_tree, radius), np.array(spur)), 0.05)
    only = np.zeros(len(xyz), bool)
    only[spur] = True
    assert bark_clearance(xyz, only, radius, np.array(spur)) == np.inf


def test_finish_nodes_folds_bark_spurs_with_the_positions_before_the_forks_were_placed(monkeypatch):
    import treeskel.stages.finish as finish
    from tests.treeskel._trees import hand_tree, perfect_pre
    from treeskel.cloud import Cloud
    from treeskel.pipeline import skeletonise

    calls = []

    def spy(xyz, *args, before=None):
        calls.append((args[-1], len(xyz), None if before is None else len(before)))
        return fold_bark_spurs(xyz, *args, before=before)

    monkeypatch.setattr(finish, "fold_bark_spurs", spy)
    tree = hand_tree(seed=3)
    cloud, pre = Cloud(tree.xyz), perfect_pre(tree.xyz)
    skeletonise(cloud, pre)
    assert len(calls) == 1
    clearance, n_final, n_before = calls[0]
    assert clearance == PipelineParams().graph.min_spur_clearance
    assert n_before is not None and n_before < n_final  # the tip nodes came after
    skeletonise(cloud, pre, PipelineParams.model_validate({"graph": {"min_spur_clearance": 0}}))
    assert len(calls) == 1


def test_spur_clearance_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().graph.min_spur_clearance == 0.05
    assert PipelineParams.paper().graph.min_spur_clearance == 0
    for bad in (-0.01, 0.6):
        with pytest.raises(ValidationError):
            PipelineParams.model_validate({"graph": {"min_spur_clearance": bad}})
