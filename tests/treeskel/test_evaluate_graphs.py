"""Node and edge verification on small hand-built trees: truth scores 100 %, each defect its metric."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treeskel.errors import ReferenceFormatError
from treeskel.evaluate import EvalParams, evaluate, fork_graph, reduce_to_forks, verify_graph
from treeskel.schema.graph import Edge, Node, TreeGraph


class Builder:
    """Build a TreeGraph node by node; edges get their Euclidean length."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self.edges: list[tuple[int, int]] = []

    def node(self, xyz, kind="branch", lb=None, radius=None) -> int:
        self.nodes.append(Node(id=len(self.nodes), xyz=tuple(float(v) for v in xyz), kind=kind, leading_branch=lb, radius=radius))
        return len(self.nodes) - 1

    def chain(self, start: int, direction, n: int, step: float, lb: int, bend=(0.0, 0.0, 0.0)) -> list[int]:
        """n nodes from ``start`` along a slowly bending direction; returns their ids."""
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        p = np.asarray(self.nodes[start].xyz)
        prev, ids = start, []
        for _ in range(n):
            d = d + np.asarray(bend)
            d /= np.linalg.norm(d)
            p = p + step * d
            i = self.node(p, lb=lb, radius=0.02)
            self.edges.append((prev, i))
            prev = i
            ids.append(i)
        return ids

    def graph(self, transform=None) -> TreeGraph:
        xyz = {n.id: np.asarray(n.xyz) for n in self.nodes}
        edges = [Edge(source=a, target=b, length=float(np.linalg.norm(xyz[a] - xyz[b]))) for a, b in self.edges]
        kw = {} if transform is None else {"transform": transform}
        return TreeGraph(root=0, nodes=self.nodes, edges=edges, **kw)


def orchard_tree() -> TreeGraph:
    """A dense skeleton: 1.6 m trunk, three curved leading branches with sub-branches, radii."""
    b = Builder()
    trunk = [b.node((0, 0, z), kind="trunk", radius=0.15 - 0.03 * z) for z in np.arange(0, 1.61, 0.1)]
    for a, c in zip(trunk, trunk[1:], strict=False):
        b.edges.append((a, c))
    bases = [(trunk[12], (1, 0, 1)), (trunk[16], (-0.5, 0.87, 1)), (trunk[16], (-0.5, -0.87, 0.8))]
    for k, (base, d) in enumerate(bases, start=1):
        main = b.chain(base, d, 10, 0.06, k, bend=(0, 0, 0.03))
        side = np.cross(d, (0, 0, 1)) + np.asarray(d) * 0.5
        b.chain(main[4], side, 6, 0.05, k, bend=(0, 0, 0.05))
        b.chain(main[-1], np.asarray(d) + (0, 0, 1.5), 4, 0.05, k)
        b.chain(main[-1], np.asarray(d) - side * 0.8, 4, 0.05, k)
    return b.graph()


def moved(graph: TreeGraph, node_id: int, offset) -> TreeGraph:
    nodes = [n.model_copy(update={"xyz": tuple(np.add(n.xyz, offset))}) if n.id == node_id else n for n in graph.nodes]
    return graph.model_copy(update={"nodes": nodes})


def forks(graph: TreeGraph) -> list[int]:
    """Ids of the degree-3+ nodes."""
    deg = np.bincount([v for e in graph.edges for v in (e.source, e.target)], minlength=len(graph.nodes))
    return [n.id for n in graph.nodes if deg[n.id] >= 3]


@pytest.fixture(scope="module")
def skeleton() -> TreeGraph:
    return orchard_tree()


@pytest.fixture(scope="module")
def reference(skeleton) -> TreeGraph:
    return reduce_to_forks(skeleton)


def test_reduce_to_forks_keeps_root_forks_and_tips(skeleton, reference):
    deg = np.bincount([v for e in skeleton.edges for v in (e.source, e.target)])
    expected = {n.id for n in skeleton.nodes if deg[n.id] != 2} | {skeleton.root}
    assert {n.id for n in reference.nodes} == expected
    # chains keep their length and every edge points away from the root
    assert sum(e.length for e in reference.edges) == pytest.approx(sum(e.length for e in skeleton.edges))
    parents = {e.target for e in reference.edges}
    assert skeleton.root not in parents and len(parents) == len(reference.nodes) - 1


def test_truth_scores_100_per_group(skeleton, reference):
    s = verify_graph(skeleton, reference)
    assert [g.group for g in s.groups] == ["trunk", "LB 1", "LB 2", "LB 3"]
    for g in [*s.groups, s.overall]:
        assert (g.nodes_true_pct, g.edges_true_pct, g.edges_length_weighted_pct) == (100.0, 100.0, 100.0)
    assert s.unmatched_reference == [] and all(m.distance == 0 for m in s.matches)


def test_moved_fork_drops_the_node_score_of_its_branch(skeleton, reference):
    fork = next(i for i in forks(skeleton) if skeleton.nodes[i].leading_branch == 2)
    s = verify_graph(moved(skeleton, fork, (0.08, 0, 0)), reference)
    assert fork in s.unmatched_reference
    assert s.failed_edges and all(f.reason == "unmatched end" and fork in (f.source, f.target) for f in s.failed_edges)
    by = {g.group: g for g in s.groups}
    assert by["LB 2"].nodes_true_pct < 100 and by["LB 2"].edges_true_pct < 100
    assert by["LB 1"].nodes_true_pct == 100 and by["LB 1"].edges_true_pct == 100
    assert s.overall.nodes_true_pct < 100


def test_small_offset_within_tolerance_still_matches(skeleton, reference):
    fork = forks(skeleton)[0]
    s = verify_graph(moved(skeleton, fork, (0.03, 0.02, 0)), reference)
    assert s.overall.nodes_true_pct == 100 and s.overall.edges_true_pct == 100


def test_removed_edge_drops_edges_not_nodes(skeleton, reference):
    # cut the middle of a chain: both forks keep their other connections and positions
    lb1 = [e for e in skeleton.edges if skeleton.nodes[e.target].leading_branch == 1]
    cut = lb1[2]
    broken = skeleton.model_copy(update={"edges": [e for e in skeleton.edges if e is not cut]})
    s = verify_graph(broken, reference)
    assert s.overall.nodes_true_pct == 100
    assert s.overall.edges_true_pct < 100 and s.overall.edges_length_weighted_pct < 100
    assert [(f.reason, f.group, f.computed_hops) for f in s.failed_edges] == [("not joined directly", "LB 1", None)]


def test_rewired_edge_drops_edges_not_nodes(skeleton, reference):
    # swap the parents of two sub-branches: every fork keeps its degree and position
    b1, b2 = (next(e for e in skeleton.edges if skeleton.nodes[e.target].leading_branch == k and e.source in forks(skeleton)
                   and skeleton.nodes[e.source].leading_branch == k) for k in (1, 3))
    xyz = {n.id: np.asarray(n.xyz) for n in skeleton.nodes}
    swapped = [Edge(source=b2.source, target=b1.target, length=float(np.linalg.norm(xyz[b2.source] - xyz[b1.target]))),
               Edge(source=b1.source, target=b2.target, length=float(np.linalg.norm(xyz[b1.source] - xyz[b2.target])))]
    rewired = skeleton.model_copy(update={"edges": [e for e in skeleton.edges if e not in (b1, b2)] + swapped})
    s = verify_graph(rewired, reference)
    assert s.overall.nodes_true_pct == 100
    assert s.overall.edges_true_pct < 100
    assert {f.reason for f in s.failed_edges} == {"not joined directly"} and all(f.computed_hops > 1 for f in s.failed_edges)


def test_missing_branch_fails_its_group_only(skeleton, reference):
    keep = {n.id for n in skeleton.nodes if n.leading_branch != 3}
    pruned = skeleton.model_copy(update={
        "nodes": [n for n in skeleton.nodes if n.id in keep],
        "edges": [e for e in skeleton.edges if e.source in keep and e.target in keep],
    })
    by = {g.group: g for g in verify_graph(pruned, reference).groups}
    assert by["LB 3"].nodes_true_pct == 0 and by["LB 3"].edges_true_pct == 0
    assert by["LB 1"].nodes_true_pct == 100 and by["LB 1"].edges_true_pct == 100
    # LB 2 shares its trunk fork with LB 3: without LB 3 that fork is a bend, so LB 2 loses its base edge
    assert by["LB 2"].nodes_true_pct == 100 and by["LB 2"].edges_true == by["LB 2"].n_edges - 1


def line_graph(points, kinds=None) -> TreeGraph:
    b = Builder()
    for i, p in enumerate(points):
        b.node(p, kind=(kinds or ["branch"] * len(points))[i])
        if i:
            b.edges.append((i - 1, i))
    return b.graph()


def test_one_computed_node_confirms_one_reference_fork():
    # reference: two forks 3 cm apart; computed: one fork between them with the same branches
    def star(centres):
        b = Builder()
        b.node((0, 0, -0.5), kind="trunk")
        prev = 0
        for c in centres:
            i = b.node(c, kind="trunk")
            b.edges.append((prev, i))
            prev = i
            j = b.node(np.add(c, (0.4, 0, 0.2)))
            b.edges.append((i, j))
        top = b.node(np.add(centres[-1], (0, 0, 0.5)), kind="trunk")
        b.edges.append((prev, top))
        return b.graph()

    ref = star([(0, 0, 0), (0, 0, 0.03)])
    comp = star([(0, 0, 0.015)])
    s = verify_graph(comp, ref)
    fork_ids = {1, 3}
    matched = {m.reference for m in s.matches}
    assert len(matched & fork_ids) == 1


def test_close_node_pointing_elsewhere_is_not_true():
    ref = line_graph([(0, 0, 0), (0, 0, 0.5)], ["trunk", "trunk"])
    # computed: a fork at 0.3 m; its side branch loops back to a tip 2 cm from the reference top,
    # arriving from the side: close, but no connection that runs like the reference's
    b = Builder()
    for p in [(0, 0, 0), (0, 0, 0.25), (0, 0, 0.3), (0.3, 0, 0.3), (0.3, 0, 0.6), (0.02, 0, 0.5), (-0.3, 0, 0.3)]:
        b.node(p)
    b.edges = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (2, 6)]
    comp = b.graph()
    s = verify_graph(comp, ref)
    assert s.unmatched_reference == [1]
    assert s.overall.edges_true_pct == 0
    loose = verify_graph(comp, ref, EvalParams(connection_angle_deg=180))
    assert loose.unmatched_reference == []


def test_reference_bend_points_are_contracted_unless_asked():
    ref = line_graph([(0, 0, 0), (0, 0, 0.5), (0.1, 0, 1.0)])
    comp = line_graph([(0, 0, 0), (0.1, 0, 1.0)])
    assert verify_graph(comp, ref).overall.n_nodes == 2
    strict = verify_graph(comp, ref, EvalParams(contract_reference=False))
    assert strict.overall.n_nodes == 3 and strict.overall.nodes_true == 2


def test_empty_computed_graph_scores_zero(reference):
    empty = TreeGraph(root=0, nodes=[], edges=[])
    s = verify_graph(empty, reference)
    assert s.overall.nodes_true_pct == 0 and s.overall.edges_true_pct == 0
    assert "no nodes" in evaluate(empty, reference).warnings[0]


def test_reference_without_edges_is_rejected(skeleton):
    lone = TreeGraph(root=0, nodes=[skeleton.nodes[0]], edges=[])
    with pytest.raises(ReferenceFormatError, match="at least two nodes"):
        evaluate(skeleton, lone)


def test_fork_graph_ignores_duplicate_edges_and_self_loops(skeleton):
    extra = [skeleton.edges[0], Edge(source=3, target=3, length=0.0)]
    g = skeleton.model_copy(update={"edges": list(skeleton.edges) + extra})
    assert len(fork_graph(g).chains) == len(fork_graph(skeleton).chains)


def rigid(graph: TreeGraph, m: np.ndarray) -> TreeGraph:
    """Move a graph by the 4x4 rigid motion m, keeping its levelling (transform composed with m^-1)."""
    nodes = [n.model_copy(update={"xyz": tuple((m @ np.r_[n.xyz, 1.0])[:3])}) for n in graph.nodes]
    t = np.asarray(graph.transform) @ np.linalg.inv(m)
    return graph.model_copy(update={"nodes": nodes, "transform": t.tolist()})


@settings(max_examples=15, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-np.pi, np.pi) for _ in range(3)]),
    shift=st.tuples(*[st.floats(-5e5, 5e5) for _ in range(3)]),
    # away from the 50 mm boundary, where rounding of the motion decides
    fork_offset=st.one_of(st.floats(0.0, 0.045), st.floats(0.055, 0.1)),
)
def test_scores_do_not_change_under_a_rigid_motion(angles, shift, fork_offset):
    sk = orchard_tree()
    ref = reduce_to_forks(sk)
    comp = moved(sk, forks(sk)[2], (fork_offset, 0, 0))
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx
    m[:3, 3] = shift
    before = evaluate(comp, ref, skeleton_reference=sk)
    after = evaluate(rigid(comp, m), rigid(ref, m), skeleton_reference=rigid(sk, m))
    for x, y in zip(before.graph.groups + [before.graph.overall], after.graph.groups + [after.graph.overall], strict=True):
        assert (x.nodes_true, x.edges_true) == (y.nodes_true, y.edges_true)
        assert x.edges_length_weighted_pct == pytest.approx(y.edges_length_weighted_pct)
    assert after.skeleton.precision == pytest.approx(before.skeleton.precision, abs=1.0)
    assert after.trunk_diameter.error == pytest.approx(before.trunk_diameter.error, abs=1e-6)


def hairy(graph: TreeGraph, every: int = 3, length: float = 0.02) -> TreeGraph:
    """Add a short side spur (two nodes, forked at the end) at every ``every``-th branch node."""
    b = Builder()
    b.nodes, b.edges = list(graph.nodes), [(e.source, e.target) for e in graph.edges]
    for n in list(graph.nodes)[1::every]:
        tip = b.node(np.add(n.xyz, (0, length, 0)), lb=n.leading_branch)
        b.edges.append((n.id, tip))
        for dz in (-0.01, 0.01):
            b.edges.append((tip, b.node(np.add(n.xyz, (0, length + 0.01, dz)), lb=n.leading_branch)))
    return b.graph()


def test_short_spurs_are_pruned_before_forks_are_counted(skeleton, reference):
    comp = hairy(skeleton)
    assert len(fork_graph(comp).nodes) > 3 * len(fork_graph(skeleton).nodes)
    assert len(fork_graph(comp, spur_length=0.05).nodes) == len(fork_graph(skeleton).nodes)
    s = verify_graph(comp, reference)
    assert s.overall.nodes_true_pct == 100 and s.overall.edges_true_pct == 100
    literal = verify_graph(comp, reference, EvalParams(spur_length=0))
    assert literal.overall.edges_true_pct < 50


def test_spur_pruning_keeps_real_branches_and_the_root():
    line = line_graph([(0, 0, 0), (0, 0, 0.01), (0, 0, 0.02)])
    assert len(fork_graph(line, spur_length=0.05).nodes) == 2  # a graph that is one short line stays
    g = orchard_tree()
    assert len(fork_graph(g, spur_length=0.05).nodes) == len(fork_graph(g).nodes)
    assert len(fork_graph(g, spur_length=0.25).nodes) < len(fork_graph(g).nodes)  # 20 cm twigs go at 25 cm
    assert g.root in {n.id for n in fork_graph(g, spur_length=10).nodes}


@settings(max_examples=10, deadline=None)
@given(
    spots=st.lists(st.integers(0, 10_000), min_size=1, max_size=15),
    lengths=st.lists(st.floats(0.005, 0.04), min_size=15, max_size=15),
    seed=st.integers(0, 1000),
)
def test_spurs_shorter_than_the_tolerance_never_change_the_truth_score(spots, lengths, seed):
    sk = orchard_tree()
    ref = reduce_to_forks(sk)
    rng = np.random.default_rng(seed)
    b = Builder()
    b.nodes, b.edges = list(sk.nodes), [(e.source, e.target) for e in sk.edges]
    for spot, length in zip(spots, lengths, strict=False):
        at = sk.nodes[spot % len(sk.nodes)]
        d = rng.normal(size=3)
        b.edges.append((at.id, b.node(np.add(at.xyz, length * d / np.linalg.norm(d)), lb=at.leading_branch)))
    s = verify_graph(b.graph(), ref)
    assert s.overall.nodes_true_pct == 100 and s.overall.edges_true_pct == 100
