"""The evaluator on synthetic trees: the truth scores 100 %, and degraded truth scores lower."""

from __future__ import annotations

import numpy as np
import pytest

from treeskel import labels as L
from treeskel.evaluate import evaluate, reduce_to_forks
from treeskel.schema.graph import Edge

synth = pytest.importorskip("treeskel.synth")

SEEDS = (3, 11, 29)


@pytest.fixture(scope="module", params=SEEDS)
def tree(request):
    return synth.make_tree(synth.SynthParams(seed=request.param, n_points=20_000))


def test_skeleton_reduced_to_forks_is_the_reference(tree):
    ours = reduce_to_forks(tree.skeleton)
    assert sorted(n.id for n in ours.nodes) == sorted(n.id for n in tree.reference.nodes)
    assert sorted((e.source, e.target) for e in ours.edges) == sorted((e.source, e.target) for e in tree.reference.edges)


def test_truth_scores_100_on_every_metric(tree):
    r = evaluate(tree.skeleton, tree.reference, labels=tree.labels, truth_labels=tree.labels, skeleton_reference=tree.skeleton)
    for g in [*r.graph.groups, r.graph.overall]:
        assert (g.nodes_true_pct, g.edges_true_pct, g.edges_length_weighted_pct) == (100, 100, 100), g
    assert r.points.overall_accuracy == 100
    assert all(s.overall_accuracy == 100 for s in r.stages)
    assert (r.skeleton.precision, r.skeleton.recall) == (100, 100)
    assert r.trunk_diameter.error == 0
    assert r.trunk_diameter.reference == pytest.approx(tree.trunk_diameter_05, rel=0.05)
    assert {g.group for g in r.graph.groups} == {"trunk"} | {f"LB {k}" for k in np.unique(L.leading_id(tree.labels)) if k}


def thinned(graph):
    """Every second chain node dropped (parent re-linked): a coarser skeleton with the same forks."""
    children = {}
    for e in graph.edges:
        children.setdefault(e.source, []).append(e.target)
    parent = {e.target: e.source for e in graph.edges}
    drop = {n.id for n in graph.nodes if n.id % 2 and len(children.get(n.id, [])) == 1 and n.id in parent}
    pos = {n.id: np.asarray(n.xyz) for n in graph.nodes}

    def up(i):
        p = parent[i]
        while p in drop:
            p = parent[p]
        return p

    edges = [Edge(source=up(i), target=i, length=float(np.linalg.norm(pos[i] - pos[up(i)]))) for i in parent if i not in drop]
    return graph.model_copy(update={"nodes": [n for n in graph.nodes if n.id not in drop], "edges": edges})


def jittered(graph, sigma, seed=0):
    rng = np.random.default_rng(seed)
    return graph.model_copy(update={"nodes": [n.model_copy(update={"xyz": tuple(np.add(n.xyz, rng.normal(0, sigma, 3)))})
                                              for n in graph.nodes]})


def test_a_coarser_noisy_skeleton_still_scores_high(tree):
    r = evaluate(jittered(thinned(tree.skeleton), 0.005), tree.reference, skeleton_reference=tree.skeleton)
    assert r.graph.overall.nodes_true_pct == 100 and r.graph.overall.edges_true_pct == 100
    assert r.skeleton.f1 > 95


def test_a_shifted_skeleton_fails_nodes_and_geometry(tree):
    shifted = tree.skeleton.model_copy(update={"nodes": [n.model_copy(update={"xyz": tuple(np.add(n.xyz, (0.07, 0, 0)))})
                                                         for n in tree.skeleton.nodes]})
    r = evaluate(shifted, tree.reference, skeleton_reference=tree.skeleton)
    assert r.graph.overall.nodes_true_pct < 20 and r.skeleton.f1 < 20


def test_renumbered_and_partly_unassigned_labels(tree):
    t = tree.labels
    ids = [k for k in np.unique(L.leading_id(t)) if k]
    p = t.copy()
    for k, j in zip(ids, ids[::-1], strict=True):
        p[t == L.leading(k)] = L.leading(j + 20)
    assert evaluate(tree.skeleton, tree.reference, labels=p, truth_labels=t).points.overall_accuracy == 100
    lb = np.flatnonzero(t >= L.LEADING_BASE)
    p[lb[::4]] = L.UNASSIGNED
    pts = evaluate(tree.skeleton, tree.reference, labels=p, truth_labels=t).points
    assert pts.overall_accuracy < 100 and pts.rest_pct == pytest.approx(100 * lb[::4].size / pts.n_points)
