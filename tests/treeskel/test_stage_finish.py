"""Node finishing: tip nodes at the branch ends, junction and fork axes."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel.params import PipelineParams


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


def _leaning_branch(rng, true_height: float = 1.2, lean_deg: float = 45.0, radius: float = 0.03):
    """Bark of a branch leaving a vertical trunk axis (x = y = 0) at ``true_height``, 5 to 30 cm out,
    in five node slices whose centres sit 3 cm below the axis and rise 1.5 cm per node: a line
    through them tilts by over 10 deg and misses the junction."""
    a = np.radians(lean_deg)
    axis = np.array([np.sin(a), 0.0, np.cos(a)])
    u, v = np.array([0.0, 1.0, 0.0]), np.cross(axis, [0.0, 1.0, 0.0])
    s = rng.uniform(0.05, 0.30, 3000)
    t = rng.uniform(0, 2 * np.pi, 3000)
    bark = np.array([0.0, 0.0, true_height]) + np.outer(s, axis) + radius * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))
    bark += rng.normal(0, 0.0015, bark.shape)
    node = np.minimum(((s - 0.05) / 0.05).astype(int), 4)
    centres = np.array([bark[node == k].mean(axis=0) for k in range(5)])
    centres[:, 2] += -0.03 + 0.015 * np.arange(5)
    return bark, node, centres


def test_a_junction_follows_the_fitted_bark_not_the_node_centres():
    from treeskel.geometry.radius import points_by_node
    from treeskel.stages.finish import _fitted_axis
    from treeskel.stages.trunk import Cylinder, Trunk, junction_height

    bark, node, centres = _leaning_branch(np.random.default_rng(3))
    trunk = Trunk(np.zeros(0, int), np.zeros((1, 3)), np.ones(1), 3.0, np.zeros(3), Cylinder(np.zeros(3), np.array([0, 0, 1.0]), 0.1))
    path = list(range(5))
    by_nodes = junction_height(trunk, centres[0], centres[4] - centres[0])
    fitted = _fitted_axis(path, points_by_node(bark, node, 5), centres[4] - centres[0])
    assert fitted is not None
    by_bark = junction_height(trunk, *fitted)
    assert abs(by_nodes - 1.2) > 0.05  # outside the evaluation's 5 cm
    assert abs(by_bark - 1.2) < 0.01


def _curving_branch(rng, true_height: float = 1.2, start_deg: float = 50.0, bend_radius: float = 0.6, r: float = 0.03):
    """Bark of a scaffold leaving a vertical trunk axis at ``true_height``, ``start_deg`` from the
    vertical, and curving up on an arc of ``bend_radius``: nodes of 5 cm of arc from 5 to 45 cm out."""
    a0 = np.radians(start_deg)
    s = rng.uniform(0.05, 0.45, 6000)
    ang = a0 - s / bend_radius  # the angle from the vertical shrinks along the arc
    # out along -x: the arc's position is the integral of its direction (-sin, 0, cos) of the angle
    x = bend_radius * (np.cos(a0) - np.cos(ang))
    z = bend_radius * (np.sin(a0) - np.sin(ang))
    axis_pt = np.c_[x, np.zeros_like(x), true_height + z]
    axis_dir = np.c_[-np.sin(ang), np.zeros_like(ang), np.cos(ang)]
    normal = np.c_[np.cos(ang), np.zeros_like(ang), np.sin(ang)]
    t = rng.uniform(0, 2 * np.pi, len(s))
    bark = axis_pt + r * (np.cos(t)[:, None] * normal + np.sin(t)[:, None] * np.array([0.0, 1.0, 0.0]))
    bark += rng.normal(0, 0.0015, bark.shape)
    assert np.allclose(np.einsum("ij,ij->i", axis_dir, normal), 0)
    node = np.minimum(((s - 0.05) / 0.05).astype(int), 7)
    centres = np.array([axis_pt[node == k].mean(axis=0) for k in range(8)])
    return bark, node, centres


def test_a_curving_scaffold_is_followed_back_along_its_direction_at_the_base():
    from treeskel.geometry.radius import points_by_node
    from treeskel.stages.finish import _base_tangent, _fitted_axis, _walk_path
    from treeskel.stages.trunk import Cylinder, Trunk, junction_height

    bark, node, centres = _curving_branch(np.random.default_rng(5))
    trunk = Trunk(np.zeros(0, int), np.zeros((1, 3)), np.ones(1), 3.0, np.zeros(3), Cylinder(np.zeros(3), np.array([0, 0, 1.0]), 0.1))
    grouped = points_by_node(bark, node, 8)
    step = lambda v: v + 1 if v < 7 else None  # noqa: E731
    path = _walk_path(0, step, 0.25, centres)
    chord = _fitted_axis(path, grouped, centres[path[-1]] - centres[0])
    assert chord is not None
    by_chord = junction_height(trunk, *chord)
    tangent = _base_tangent(path, centres, grouped, *chord)
    by_tangent = junction_height(trunk, *tangent)
    assert by_chord < 1.2 - 0.04  # the chord of the first 25 cm meets the trunk too low
    assert abs(by_tangent - 1.2) < 0.01  # 5.3 cm -> 0.3 cm here
    # the direction is the branch's at its first node (7.5 cm of arc out), not the chord's
    at_first_node = 50.0 - np.degrees(0.075 / 0.6)
    assert abs(np.degrees(np.arccos(tangent[1][2])) - at_first_node) < 1.0
    assert abs(np.degrees(np.arccos(chord[1][2])) - at_first_node) > 4.0
    # A straight branch keeps its axis: the half span and the full span agree.
    bark, node, centres = _curving_branch(np.random.default_rng(6), bend_radius=1e6)
    grouped = points_by_node(bark, node, 8)
    chord = _fitted_axis(path, grouped, centres[path[-1]] - centres[0])
    assert abs(junction_height(trunk, *_base_tangent(path, centres, grouped, *chord)) - 1.2) < 0.01


def test_junction_tangent_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().trunk.junction_tangent is True
    assert PipelineParams.paper().trunk.junction_tangent is False
    with pytest.raises(ValidationError):
        PipelineParams.model_validate({"trunk": {"junction_tangent": "sometimes"}})


def test_no_cylinder_no_fitted_junction():
    from treeskel.geometry.radius import points_by_node
    from treeskel.stages.finish import _fitted_axis

    rng = np.random.default_rng(4)
    bark, node, centres = _leaning_branch(rng)
    # too few points
    few = np.isin(np.arange(len(node)), rng.choice(len(node), 40, replace=False))
    assert _fitted_axis(list(range(5)), points_by_node(bark[few], node[few], 5), centres[4] - centres[0]) is None
    # a flat scatter (a hedge of twigs, a patch of ground) is no cylinder
    flat = np.c_[rng.uniform(0, 0.3, 3000), rng.uniform(-0.1, 0.1, 3000), rng.normal(0, 0.002, 3000)]
    flat_node = np.minimum((flat[:, 0] / 0.06).astype(int), 4)
    assert _fitted_axis(list(range(5)), points_by_node(flat, flat_node, 5), np.array([1.0, 0, 0])) is None


def test_junction_fit_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().trunk.junction_fit is True
    assert PipelineParams.paper().trunk.junction_fit is False
    with pytest.raises(ValidationError):
        PipelineParams.model_validate({"trunk": {"junction_fit": "sometimes"}})


def _fork_with_biased_arm(rng):
    """A vertical branch (radius 3 cm) forking at z = 1 m into its own continuation and a side arm at
    45 deg (radius 2 cm), in nodes of 5 cm. The fork node sits 4 cm up the parent, where the slices put
    it; the side arm's node centres sit 4 cm below its axis at first and rise 2 cm per node."""
    up, side = np.array([0.0, 0, 1]), np.array([np.sqrt(0.5), 0, np.sqrt(0.5)])
    fork = np.array([0.0, 0, 1.0])
    axes = [(fork - up * (0.40 - 0.05 * k), up, 0.03) for k in range(8)]  # parent, nodes 1-8
    centres = [np.zeros(3)] + [a[0] for a in axes] + [fork + 0.04 * up]  # trunk node 0, fork 9
    axes.append((fork + 0.04 * up, up, 0.03))
    for k in range(8):  # the continuation, nodes 10-17
        axes.append((fork + up * (0.09 + 0.05 * k), up, 0.03))
        centres.append(axes[-1][0])
    for k in range(8):  # the side arm, nodes 18-25
        axes.append((fork + side * (0.06 + 0.05 * k), side, 0.02))
        centres.append(axes[-1][0] + np.array([0, 0, -0.04 + 0.02 * k]))
    pts, node = [], []
    for v, (c, a, r) in enumerate(axes, start=1):
        u = np.cross(a, [0.0, 1, 0]) if abs(a[1]) < 0.9 else np.array([1.0, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(a, u)
        t, s = rng.uniform(0, 2 * np.pi, 200), rng.uniform(-0.025, 0.025, 200)
        pts.append(c + np.outer(s, a) + r * (np.outer(np.cos(t), u) + np.outer(np.sin(t), w)))
        node.append(np.full(200, v))
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 9, 18, 19, 20, 21, 22, 23, 24])
    points = np.full(26, 200)
    points[18:] = 100
    is_trunk = np.zeros(26, bool)
    is_trunk[0] = True
    return np.array(centres), parent, is_trunk, points, np.vstack(pts), np.concatenate(node)


def test_a_fork_goes_where_the_fitted_arms_meet_not_the_node_lines():
    from treeskel.geometry.radius import points_by_node
    from treeskel.stages.finish import _forks_at_arm_meeting

    centres, parent, is_trunk, points, bark, node = _fork_with_biased_arm(np.random.default_rng(5))
    in_tree = np.ones(len(centres), bool)
    by_nodes = _forks_at_arm_meeting(centres, parent, in_tree, is_trunk, points)
    by_bark = _forks_at_arm_meeting(centres, parent, in_tree, is_trunk, points, points_by_node(bark, node, len(centres)))
    true_fork = np.array([0.0, 0, 1.0])
    assert np.linalg.norm(by_nodes[9] - true_fork) > 0.05  # outside the evaluation's 5 cm
    assert np.linalg.norm(by_bark[9] - true_fork) < 0.01


def test_fork_fit_is_a_validated_parameter_off_in_the_paper():
    assert PipelineParams().graph.fork_fit is True
    assert PipelineParams.paper().graph.fork_fit is False
    with pytest.raises(ValidationError):
        PipelineParams.model_validate({"graph": {"fork_fit": "sometimes"}})
