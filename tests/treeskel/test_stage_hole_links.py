"""Stage 9a: branch ends linked across a short hole when the paths reach them the long way round."""

import numpy as np
import pytest

from treeskel.params import GraphParams, PipelineParams
from treeskel.stages.graph import build_tree
from treeskel.stages.hole_links import leaf_hole_links, route_lengths


def _polyline(*corners, step=0.005):
    out = []
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + np.linspace(0, 1, n, endpoint=False)[:, None] * (b - a))
    return np.vstack(out)


def _binned(pieces, size=0.05):
    """Points of every piece cut into nodes of ``size`` m of path; trunk first."""
    xyz, node, start = [], [], 0
    for pts in pieces:
        along = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        k = np.floor(along / size).astype(int)
        xyz.append(pts)
        node.append(start + k)
        start += k.max() + 1
    xyz, node = np.vstack(xyz), np.concatenate(node)
    centres = np.array([xyz[node == k].mean(axis=0) for k in range(node.max() + 1)])
    return xyz, node, centres


@pytest.fixture
def split_branch():
    """Trunk (one node); branch A along x with a 6 cm hole at 0.6 m; branch B up, over and down
    onto the far end of A's outer piece, which it touches (2 cm)."""
    trunk = _polyline((0, 0, -0.05), (0, 0, 0))
    inner = _polyline((0.01, 0, 0), (0.6, 0, 0))
    outer = _polyline((0.66, 0, 0), (2.0, 0, 0))
    b = _polyline((0, 0.01, 0.01), (0, 0.01, 1.0), (2.02, 0.01, 1.0), (2.02, 0.01, 0.02))
    xyz, node, centres = _binned([trunk, inner, outer, b])
    first_outer = int(node[len(trunk) + len(inner)])
    last_inner = first_outer - 1
    return xyz, node, centres, last_inner, first_outer


def test_an_outer_piece_reached_through_a_touch_hangs_from_its_own_base(split_branch):
    xyz, node, centres, last_inner, first_outer = split_branch
    paper = build_tree(xyz, node, centres, 1, GraphParams(hole_reach=0))
    assert paper.hole_links == 0
    assert paper.parent[first_outer] == first_outer + 1  # reached from its far end, through B
    linked = build_tree(xyz, node, centres, 1)
    assert linked.hole_links == 1
    assert linked.parent[first_outer] == last_inner
    assert linked.parent[first_outer + 1] == first_outer  # and the piece grows outward from there
    assert linked.reached.all()


def test_no_link_where_the_detour_is_short(split_branch):
    xyz, node, centres, _, first_outer = split_branch
    far = build_tree(xyz, node, centres, 1, GraphParams(hole_min_detour=20))
    assert far.hole_links == 0 and far.parent[first_outer] == first_outer + 1
    narrow = build_tree(xyz, node, centres, 1, GraphParams(hole_reach=0.05))  # the hole's nodes are 8 cm apart
    assert narrow.hole_links == 0


def test_leaf_hole_links_picks_the_nearest_node_that_pays():
    # End 4 hangs at the end of a 6 m route; nodes 1 and 2, on short branches, are 5 and 7 cm
    # from it: the nearer one is linked, once.
    centres = np.array([[0, 0, 0], [0.3, 0, 0], [0.25, 0, 0.1], [0, 0, 3.0], [0.3, 0, 0.05]])
    parent = np.array([-1, 0, 0, 0, 3])
    i, j, gap = leaf_hole_links(parent, np.ones(5, bool), centres, 1, reach=0.15, min_detour=1.0)
    assert (i.tolist(), j.tolist()) == ([1], [4])
    assert gap[0] == pytest.approx(0.05)


def test_route_lengths_and_unreached_nodes():
    parent = np.array([-1, 0, 1, -1])
    centres = np.array([[0, 0, 0], [0, 0, 1.0], [0, 1.0, 1.0], [5, 5, 5]])
    route = route_lengths(parent, np.array([True, True, True, False]), centres)
    assert route[:3].tolist() == [0.0, 1.0, 2.0] and np.isnan(route[3])
    i, _, _ = leaf_hole_links(parent, np.array([True, True, True, False]), centres, 1, reach=10, min_detour=0)
    assert 3 not in i  # an unreached node is never linked


def test_paper_behaviour_turns_it_off():
    assert PipelineParams.paper().graph.hole_reach == 0
    assert GraphParams().hole_reach == pytest.approx(0.15) and GraphParams().hole_min_detour == pytest.approx(1.0)
    with pytest.raises(ValueError):
        GraphParams(hole_reach=-0.1)
