"""Properties of the skeleton stages on hand-made trees (hypothesis)."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.treeskel._trees import hand_tree, perfect_pre
from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.pipeline import skeletonise

TREE = hand_tree(seed=5, spacing=0.012)
SETTINGS = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _rigid(tilt_deg, azimuth_deg, spin_deg, offset):
    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        m = np.eye(3)
        i, j = [k for k in range(3) if k != axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    r = rot(2, np.radians(azimuth_deg)) @ rot(0, np.radians(tilt_deg)) @ rot(2, np.radians(spin_deg))
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = offset
    return m


def _run(levelled, to_input):
    """Cloud = to_input applied to the levelled tree; the preprocessing knows the inverse."""
    xyz_in = levelled @ to_input[:3, :3].T + to_input[:3, 3]
    pre = perfect_pre(levelled, transform=np.linalg.inv(to_input))
    return skeletonise(Cloud(xyz_in), pre), xyz_in


def _is_rooted_tree(graph):
    ids = {n.id for n in graph.nodes}
    parents = {}
    for e in graph.edges:
        assert e.target not in parents, "a node has two parents"
        parents[e.target] = e.source
    assert len(graph.edges) == len(graph.nodes) - 1
    for node in ids - {graph.root}:
        seen, cur = set(), node
        while cur != graph.root:
            assert cur not in seen, "cycle"
            seen.add(cur)
            cur = parents[cur]
    return True


offsets = st.tuples(*(st.floats(-6e5, 6e5, allow_nan=False) for _ in range(3)))


@SETTINGS
@given(tilt=st.floats(0, 10), azimuth=st.floats(0, 360), spin=st.floats(0, 360), offset=offsets)
def test_graph_moves_with_the_input(tilt, azimuth, spin, offset):
    base, _ = _run(TREE.xyz, np.eye(4))
    m = _rigid(tilt, azimuth, spin, offset)
    moved, _ = _run(TREE.xyz, m)
    a = np.array([n.xyz for n in base.graph.nodes])
    b = np.array([n.xyz for n in moved.graph.nodes])
    assert a.shape == b.shape
    assert np.allclose(a @ m[:3, :3].T + m[:3, 3], b, atol=1e-6)
    assert [(e.source, e.target) for e in base.graph.edges] == [(e.source, e.target) for e in moved.graph.edges]
    assert np.array_equal(base.labels, moved.labels)


@SETTINGS
@given(keep=st.floats(0.3, 1.0), seed=st.integers(0, 2**16))
def test_every_point_gets_one_label_and_the_graph_is_a_tree(keep, seed):
    rng = np.random.default_rng(seed)
    sub = np.sort(rng.choice(len(TREE.xyz), int(keep * len(TREE.xyz)), replace=False))
    result, xyz_in = _run(TREE.xyz[sub], np.eye(4))
    assert result.labels.shape == (len(sub),) and result.labels.dtype == np.int32
    valid = np.isin(result.labels, [L.GROUND, L.NOISE, L.TRUNK, L.MINOR, L.UNASSIGNED]) | (result.labels > L.LEADING_BASE)
    assert valid.all()
    g = result.graph
    assert _is_rooted_tree(g)
    nodes = g.node_index()
    assert nodes[g.root].kind == "trunk"
    trunk_z = [n.xyz[2] for n in g.nodes if n.kind == "trunk"]
    assert nodes[g.root].xyz[2] == min(trunk_z)
    # every leading branch's base hangs from a trunk node
    parent = {e.target: e.source for e in g.edges}
    for lb in g.leading_branches:
        assert nodes[parent[lb.base_node]].kind == "trunk"
    assert sum(lb.n_points for lb in g.leading_branches) == int((result.labels >= L.LEADING_BASE).sum())


@SETTINGS
@given(seed=st.integers(0, 3))
def test_same_input_and_seed_give_the_same_output(seed):
    pre = perfect_pre(TREE.xyz)
    cloud = Cloud(TREE.xyz)
    from treeskel.params import PipelineParams

    p = PipelineParams(seed=seed)
    a, b = skeletonise(cloud, pre, p), skeletonise(cloud, pre, p)
    assert np.array_equal(a.labels, b.labels)
    assert a.graph == b.graph
