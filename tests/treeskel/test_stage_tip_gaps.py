"""Stage 10b: branch ends that stop at a hole move halfway across it."""

import doctest

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel.params import PipelineParams
from treeskel.stages import tip_gaps
from treeskel.stages.tip_gaps import tips_across_gaps


def _branch(n=5, step=0.05):
    """Trunk node 0 at the origin, a branch along x: nodes 1..n-1, the last one the tip."""
    xyz = np.c_[np.arange(n) * step, np.zeros(n), np.zeros(n)]
    parent = np.arange(-1, n - 1)
    is_trunk = np.zeros(n, bool)
    is_trunk[0] = True
    return xyz, parent, np.ones(n, bool), is_trunk


def _shoot(x0, x1, y=0.0, n=20):
    return np.c_[np.linspace(x0, x1, n), np.full(n, y), np.zeros(n)]


def test_the_docstring_example_runs():
    assert doctest.testmod(tip_gaps).failed == 0


def test_a_tip_moves_halfway_to_the_first_thin_wood_ahead():
    xyz, parent, in_tree, is_trunk = _branch()  # tip at x = 0.2
    out = tips_across_gaps(xyz, parent, in_tree, is_trunk, _shoot(0.30, 0.5), reach=0.25)
    assert np.allclose(out[4], [0.25, 0, 0])
    assert np.array_equal(out[:4], xyz[:4])  # only the tip moves
    assert np.array_equal(xyz[4], [0.2, 0, 0])  # the input is not changed


def test_thin_wood_touching_the_tip_moves_it_by_half_the_spacing_only():
    xyz, parent, in_tree, is_trunk = _branch()
    out = tips_across_gaps(xyz, parent, in_tree, is_trunk, _shoot(0.205, 0.4), reach=0.25)
    assert abs(out[4, 0] - 0.2025) < 1e-9


def test_a_tip_stays_without_thin_wood_ahead_in_its_cone():
    xyz, parent, in_tree, is_trunk = _branch()
    behind = _shoot(0.0, 0.15, y=0.01)  # wood beside the branch, behind its tip
    aside = _shoot(0.25, 0.35, y=0.09)  # a shoot off to the side: 9 cm out at 10 cm ahead is outside the cone
    too_far = _shoot(0.47, 0.6)  # ahead, but beyond the reach
    for wood in (behind, aside, too_far, np.zeros((0, 3))):
        out = tips_across_gaps(xyz, parent, in_tree, is_trunk, wood, reach=0.25)
        assert np.array_equal(out, xyz)


def test_the_heading_comes_from_the_last_ten_centimetres():
    # The branch runs along x, then its last 10 cm bend up to z: the tip heads up, so wood straight
    # on along x is not ahead of it, wood above it is.
    xyz = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.2, 0, 0.05], [0.2, 0, 0.1]], float)
    parent = np.array([-1, 0, 1, 2, 3])
    in_tree, is_trunk = np.ones(5, bool), np.array([True, False, False, False, False])
    along_x = _shoot(0.3, 0.4)
    assert np.array_equal(tips_across_gaps(xyz, parent, in_tree, is_trunk, along_x, reach=0.25), xyz)
    above = np.c_[np.full(10, 0.2), np.zeros(10), np.linspace(0.2, 0.3, 10)]
    out = tips_across_gaps(xyz, parent, in_tree, is_trunk, above, reach=0.25)
    assert np.allclose(out[4], [0.2, 0, 0.15])


def test_only_branch_tips_in_the_tree_move():
    xyz, parent, in_tree, is_trunk = _branch()
    wood = _shoot(0.3, 0.5)
    out_tree = in_tree.copy()
    out_tree[4] = False  # the end is out of the tree: node 3 is the tip now
    out = tips_across_gaps(xyz, parent, out_tree, is_trunk, wood, reach=0.25)
    assert np.allclose(out[3], [0.15 + 0.075, 0, 0]) and np.array_equal(out[4], xyz[4])
    # A trunk node with no children (the top of a trunk chain) is no branch tip.
    stem = np.c_[np.zeros(3), np.zeros(3), [0.0, 0.1, 0.2]]
    above = np.c_[np.zeros(5), np.zeros(5), np.linspace(0.3, 0.4, 5)]
    trunk_only = tips_across_gaps(stem, np.array([-1, 0, 1]), np.ones(3, bool), np.ones(3, bool), above, reach=0.25)
    assert np.array_equal(trunk_only, stem)


def test_the_cone_widens_ahead():
    xyz, parent, in_tree, is_trunk = _branch()  # tip at x = 0.2, heading along x
    # 4.5 cm off the heading: outside the cone 10 cm ahead (half-width 4 cm), inside 20 cm ahead (5 cm)
    near_aside = np.array([[0.30, 0.045, 0.0]])
    far_aside = np.array([[0.40, 0.045, 0.0]])
    assert np.array_equal(tips_across_gaps(xyz, parent, in_tree, is_trunk, near_aside, reach=0.25), xyz)
    assert np.allclose(tips_across_gaps(xyz, parent, in_tree, is_trunk, far_aside, reach=0.25)[4], [0.3, 0, 0])


def test_a_short_branch_heads_away_from_its_trunk_node_not_along_the_trunk():
    # trunk 0-1 up z; a 5 cm branch 2 along x from trunk node 1: its heading is +x, not bent by the trunk
    xyz = np.array([[0, 0, 0], [0, 0, 0.5], [0.05, 0, 0.5]], float)
    parent, in_tree, is_trunk = np.array([-1, 0, 1]), np.ones(3, bool), np.array([True, True, False])
    wood = np.array([[0.15, 0, 0.5]])
    assert np.allclose(tips_across_gaps(xyz, parent, in_tree, is_trunk, wood, reach=0.25)[2], [0.1, 0, 0.5])


def test_reach_is_a_validated_parameter_off_in_the_paper():
    xyz, parent, in_tree, is_trunk = _branch()
    assert np.array_equal(tips_across_gaps(xyz, parent, in_tree, is_trunk, _shoot(0.3, 0.5), reach=0), xyz)
    assert PipelineParams().graph.tip_gap_reach == 0.25
    assert PipelineParams.paper().graph.tip_gap_reach == 0
    for bad in (-0.01, 1.5, "far"):
        with pytest.raises(ValidationError):
            PipelineParams.model_validate({"graph": {"tip_gap_reach": bad}})
