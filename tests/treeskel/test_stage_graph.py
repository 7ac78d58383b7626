"""Stage 9: cluster adjacency, Dijkstra tree, hole bridging."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from treeskel.params import GraphParams
from treeskel.stages.graph import build_tree, min_distance_pairs


def test_min_distance_pairs_matches_brute_force():
    rng = np.random.default_rng(0)
    xyz = rng.random((600, 3)) * 0.3
    node = rng.integers(0, 12, 600)
    adj = min_distance_pairs(xyz, node, 0.03, chunk=97)
    got = {(int(i), int(j)): d for i, j, d in zip(adj.i, adj.j, adj.distance, strict=True)}
    want = {}
    for i in range(12):
        for j in range(i + 1, 12):
            d = cdist(xyz[node == i], xyz[node == j]).min()
            if d <= 0.03:
                want[(i, j)] = d
    assert got.keys() == want.keys()
    assert all(got[k] == pytest.approx(want[k]) for k in want)


def _line(x0, x1, y=0.0, step=0.005):
    x = np.arange(x0, x1, step)
    return np.column_stack([x, np.full(len(x), y), np.zeros(len(x))])


def _nodes(xyz, size=0.1):
    _, node = np.unique(np.floor(xyz[:, 0] / size).astype(np.int64), return_inverse=True)
    centres = np.array([xyz[node == k].mean(axis=0) for k in range(node.max() + 1)])
    return node, centres


def test_chain_from_the_trunk_node():
    xyz = _line(0, 0.5)
    node, centres = _nodes(xyz)
    tree = build_tree(xyz, node, centres, 1)
    assert tree.parent.tolist() == [-1, 0, 1, 2, 3]
    assert tree.reached.all() and tree.bridges == 0


@pytest.mark.parametrize("weight", ["min_distance", "centroid"])
def test_gaps_over_max_gap_cut_the_tree_unless_bridged(weight):
    xyz = np.vstack([_line(0, 0.3), _line(0.4, 0.6)])  # a 10 cm hole
    node, centres = _nodes(xyz)
    paper = build_tree(xyz, node, centres, 1, GraphParams(edge_weight=weight, bridge_holes=False))
    assert not paper.reached[3:].any()
    bridged = build_tree(xyz, node, centres, 1, GraphParams(edge_weight=weight))
    assert bridged.reached.all() and bridged.bridges == 1
    assert bridged.parent[3] == 2  # the fragment hangs from the end before the hole


def test_holes_up_to_bridge_max_gap_are_bridged_and_the_default_reaches_0_8_m():
    # A branch, a 65 cm hole (the forest's minor stretch as much as the scan's hole), and a piece too
    # small (under bridge_large_fraction of the points) for the large-piece rule.
    xyz = np.vstack([_line(0, 3.0), _line(3.65, 3.7)])
    node, centres = _nodes(xyz)
    assert GraphParams().bridge_max_gap == pytest.approx(0.8)
    default = build_tree(xyz, node, centres, 1)
    assert default.reached.all() and default.bridges == 1
    shorter = build_tree(xyz, node, centres, 1, GraphParams(bridge_max_gap=0.5))
    assert not shorter.reached.all()


@pytest.mark.parametrize("weight, from_a", [(1.0, True), (0.0, False)])
def test_bridge_prefers_the_direction_of_the_fragment(weight, from_a):
    # Branch A along x up to 1.0 m; a fragment continues it after a 20 cm hole. Branch B leaves A at
    # 0.5 m and passes 12 cm beside the fragment's start: nearer, but sideways.
    a = _line(0, 1.0)
    frag = _line(1.2, 1.5)
    t = np.linspace(0, 1, 200)[:, None]
    b = np.array([0.5, 0, 0]) + t * np.array([0.85, -0.15, 0])
    xyz = np.vstack([a, frag, b])
    key = np.concatenate(
        [np.floor(a[:, 0] / 0.1), 20 + np.floor((frag[:, 0] - 1.2) / 0.1), 40 + np.floor((b[:, 0] - 0.5) / 0.1)]
    ).astype(int)
    _, node = np.unique(key, return_inverse=True)
    centres = np.array([xyz[node == k].mean(axis=0) for k in range(node.max() + 1)])
    tree = build_tree(xyz, node, centres, 1, GraphParams(bridge_max_gap=0.3, bridge_direction_weight=weight))
    frag_nodes = np.unique(node[len(a) : len(a) + len(frag)])
    assert tree.reached.all() and tree.bridges == 1
    hung_from_a = any(tree.parent[f] in range(10) for f in frag_nodes)
    assert hung_from_a == from_a


def test_each_node_goes_to_the_nearest_trunk_node():
    trunk_a = _line(0, 0.1)
    trunk_b = _line(0.6, 0.7)
    branch = _line(0.1, 0.6)
    xyz = np.vstack([trunk_a, trunk_b, branch])
    node = np.concatenate([np.zeros(len(trunk_a), int), np.ones(len(trunk_b), int), 2 + np.floor((branch[:, 0] - 0.1) / 0.1).astype(int)])
    centres = np.array([xyz[node == k].mean(axis=0) for k in range(node.max() + 1)])
    tree = build_tree(xyz, node, centres, 2)
    assert tree.parent[1] == 0  # trunk chain
    assert tree.parent[2] == 0 and tree.parent[6] == 1  # the two ends hang from their nearer trunk node


@pytest.mark.parametrize("gap_weight", [0.0, 1.0, 4.0])
def test_centroid_weight_charges_the_gap_between_clusters(gap_weight):
    from treeskel.stages.graph import Adjacency, _weights

    centres = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.05, 0]])
    adj = Adjacency(np.array([1, 1]), np.array([0, 2]), np.array([0.005, 0.025]))  # touching; 2.5 cm apart
    w = _weights(adj, centres, GraphParams(gap_weight=gap_weight), n_trunk=0)
    expected = np.array([0.01, 0.0025]) + gap_weight * np.array([0.005, 0.025]) ** 2
    assert np.allclose(w, expected, atol=1e-9)
    paper = _weights(adj, centres, GraphParams(edge_weight="min_distance", gap_weight=gap_weight))
    assert np.allclose(paper, adj.distance, atol=1e-9)  # the paper's weights do not depend on it
