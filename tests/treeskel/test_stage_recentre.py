"""Stage 8b: branch nodes moved onto the axis by circle fits."""

import numpy as np
import pytest

from treeskel.params import NodeParams, PipelineParams
from treeskel.stages.recentre import recentre_nodes


def _branch(arc_deg: float, n: int = 6000, radius: float = 0.04, length: float = 0.5, seed: int = 0):
    """Bark of a branch along x seen over ``arc_deg`` of its circumference (from +z), 5 cm nodes."""
    rng = np.random.default_rng(seed)
    half = np.radians(arc_deg) / 2
    t = rng.uniform(np.pi / 2 - half, np.pi / 2 + half, n)
    x = rng.uniform(0, length, n)
    bark = np.c_[x, radius * np.cos(t), radius * np.sin(t)] + rng.normal(0, 0.001, (n, 3))
    node = np.minimum((x / 0.05).astype(int), int(length / 0.05) - 1)
    k = node.max() + 1
    means = np.array([bark[node == i].mean(axis=0) for i in range(k)])
    return bark, node, means


def _chain(k: int):
    return np.arange(-1, k - 1), np.ones(k, bool)


def test_one_sided_nodes_move_onto_the_axis():
    bark, node, means = _branch(180)
    parent, reached = _chain(len(means))
    out, moved = recentre_nodes(means, bark, node, parent, reached, 0)
    inner = slice(1, len(means) - 1)
    assert np.hypot(means[inner, 1], means[inner, 2]).min() > 0.02  # the means sit well above the axis
    assert np.hypot(out[inner, 1], out[inner, 2]).max() < 0.003
    assert moved == len(means) - 2
    # along the branch nothing moves
    np.testing.assert_allclose(out[:, 0], means[:, 0], atol=1e-3)


def test_fully_seen_nodes_barely_move():
    bark, node, means = _branch(360)
    parent, reached = _chain(len(means))
    out, _ = recentre_nodes(means, bark, node, parent, reached, 0)
    assert np.abs(out - means).max() < 0.002


def test_a_narrow_arc_leaves_the_node_alone():
    bark, node, means = _branch(40)
    parent, reached = _chain(len(means))
    out, moved = recentre_nodes(means, bark, node, parent, reached, 0)
    assert moved == 0
    np.testing.assert_array_equal(out, means)


@pytest.mark.parametrize("seed", range(3))
def test_at_the_edge_of_trust_a_node_moves_onto_the_axis_or_not_at_all(seed):
    bark, node, means = _branch(60, seed=seed)
    parent, reached = _chain(len(means))
    out, moved = recentre_nodes(means, bark, node, parent, reached, 0)
    assert moved > 0
    still = np.all(out == means, axis=1)
    assert np.hypot(out[~still, 1], out[~still, 2]).max() < 0.005


def test_trunk_forks_ends_and_unreached_nodes_stay():
    bark, node, means = _branch(180)
    k = len(means)
    # node 0 is a trunk slice, node 3 forks (a second child, k, hangs from it), node 6 is not reached
    centres = np.vstack([means, means[3] + [0, 0, 0.1]])
    parent = np.r_[np.arange(-1, k - 1), 3]
    reached = np.ones(k + 1, bool)
    reached[6] = False
    out, _ = recentre_nodes(centres, bark, node, parent, reached, 1)
    for v in (0, 3, 5, 6, k - 1, k):  # trunk, fork, a node whose only child is unreached, unreached, end, end
        np.testing.assert_array_equal(out[v], centres[v])
    assert not np.allclose(out[2], centres[2])


def test_nodes_with_few_points_stay():
    bark, node, means = _branch(180, n=60)
    assert np.bincount(node)[1:-1].max() < 12  # MIN_POINTS, in every chain node
    parent, reached = _chain(len(means))
    out, moved = recentre_nodes(means, bark, node, parent, reached, 0)
    assert moved == 0


def test_the_same_input_gives_the_same_nodes():
    bark, node, means = _branch(150, seed=3)
    parent, reached = _chain(len(means))
    a, _ = recentre_nodes(means, bark, node, parent, reached, 0)
    b, _ = recentre_nodes(means, bark, node, parent, reached, 0)
    np.testing.assert_array_equal(a, b)


def test_on_by_default_and_off_in_the_paper_behaviour():
    assert NodeParams().recentre is True
    assert PipelineParams.paper().nodes.recentre is False
    with pytest.raises(ValueError):
        NodeParams(recentre_min_coverage_deg=400)
