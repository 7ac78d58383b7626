"""The accuracy benchmark's loss counts: which reference forks, tips and edges a graph loses."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from treeskel.evaluate import verify_graph
from treeskel.schema.graph import Edge, Node, TreeGraph

_SPEC = importlib.util.spec_from_file_location("bench_accuracy", Path(__file__).parents[2] / "bench" / "bench_accuracy.py")
bench_accuracy = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench_accuracy)


def _graph(points, edges) -> TreeGraph:
    nodes = [Node(id=i, xyz=p, kind="trunk" if i < 2 else "branch", leading_branch=None if i < 2 else 1)
             for i, p in enumerate(points)]
    return TreeGraph(root=0, nodes=nodes, edges=[
        Edge(source=a, target=b, length=sum((x - y) ** 2 for x, y in zip(points[a], points[b], strict=True)) ** 0.5)
        for a, b in edges])


# Trunk 0-1, a branch 1-2 forking at 2 into the tips 3 and 4. Node 1 has two connections, so the
# fork graph the scores count on is 0-2, 2-3, 2-4: four nodes, three edges.
REF_POINTS = [(0, 0, 0), (0, 0, 1), (0.5, 0, 1.5), (1.0, 0, 1.6), (0.6, 0, 2.1)]
REF_EDGES = [(0, 1), (1, 2), (2, 3), (2, 4)]


def _losses(points, edges) -> dict[str, int]:
    reference = _graph(REF_POINTS, REF_EDGES)
    return bench_accuracy.losses(verify_graph(_graph(points, edges), reference), reference)


def test_the_truth_loses_nothing():
    assert _losses(REF_POINTS, REF_EDGES) == {
        "ref_nodes": 4, "lost_forks": 0, "lost_tips": 0, "ref_edges": 3, "edges_unmatched_end": 0, "edges_not_joined": 0}


def test_a_short_tip_is_a_lost_tip_and_its_edge():
    points = REF_POINTS[:3] + [(0.8, 0, 1.56), REF_POINTS[4]]  # tip 3 stops 20 cm short
    out = _losses(points, REF_EDGES)
    assert (out["lost_forks"], out["lost_tips"], out["edges_unmatched_end"], out["edges_not_joined"]) == (0, 1, 1, 0)


def test_a_misplaced_fork_takes_its_three_edges():
    points = REF_POINTS[:2] + [(0.65, 0, 1.65)] + REF_POINTS[3:]  # the fork 18 cm out along its branch
    out = _losses(points, REF_EDGES)
    assert (out["lost_forks"], out["lost_tips"], out["edges_unmatched_end"]) == (1, 0, 3)


def test_an_extra_fork_between_matched_ends_is_not_joined_directly():
    points = REF_POINTS + [(0.25, 0, 1.25), (0.25, 0.3, 1.25)]  # a 30 cm side branch off edge 1-2
    edges = [(0, 1), (1, 5), (5, 2), (2, 3), (2, 4), (5, 6)]
    out = _losses(points, edges)
    assert (out["lost_forks"], out["lost_tips"], out["edges_unmatched_end"], out["edges_not_joined"]) == (0, 0, 0, 1)
