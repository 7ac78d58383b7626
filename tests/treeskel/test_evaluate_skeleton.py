"""Skeleton precision/recall/F1 and the trunk diameter at 0.5 m."""

from __future__ import annotations

import numpy as np
import pytest

from tests.treeskel.test_evaluate_graphs import orchard_tree, rigid
from treeskel.evaluate import evaluate, reduce_to_forks, sample_edges, skeleton_scores, trunk_diameter_at
from treeskel.evaluate.skeleton import trunk_diameter_error


def shifted(graph, offset):
    return graph.model_copy(update={"nodes": [n.model_copy(update={"xyz": tuple(np.add(n.xyz, offset))}) for n in graph.nodes]})


def scaled_trunk(graph, factor):
    nodes = [n.model_copy(update={"radius": n.radius * factor}) if n.kind == "trunk" else n for n in graph.nodes]
    return graph.model_copy(update={"nodes": nodes})


def test_samples_are_evenly_spaced_and_cover_every_edge():
    g = orchard_tree()
    pts, length = sample_edges(g, 0.005)
    assert length == pytest.approx(sum(e.length for e in g.edges))
    # at least one sample per 5 mm of edge, and every node is a sample
    assert len(pts) >= length / 0.005
    d = np.linalg.norm(pts[:, None, :] - np.array([n.xyz for n in g.nodes])[None], axis=2).min(axis=0)
    assert d.max() < 1e-12


def test_skeleton_truth_scores_100_and_shift_beyond_tolerance_scores_0():
    g = orchard_tree()
    s = skeleton_scores(g, g)
    assert (s.precision, s.recall, s.f1) == (100.0, 100.0, 100.0)
    near = skeleton_scores(shifted(g, (0.015, 0, 0)), g)
    assert near.precision == 100 and near.recall == 100
    far = skeleton_scores(shifted(g, (0.05, 0, 0)), g)
    assert far.precision < 20 and far.recall < 20


def test_missing_branch_lowers_recall_only():
    g = orchard_tree()
    keep = {n.id for n in g.nodes if n.leading_branch != 2}
    part = g.model_copy(update={"nodes": [n for n in g.nodes if n.id in keep],
                                "edges": [e for e in g.edges if e.source in keep and e.target in keep]})
    s = skeleton_scores(part, g)
    assert s.precision == 100
    share = sum(e.length for e in part.edges) / sum(e.length for e in g.edges)
    assert share < 0.9 and s.recall == pytest.approx(100 * share, abs=2.0)
    assert s.f1 == pytest.approx(2 * s.precision * s.recall / (s.precision + s.recall))


def test_trunk_diameter_of_truth_has_no_error_and_shrunk_trunk_has():
    g = orchard_tree()  # radius 0.15 - 0.03 z: diameter 0.27 m at 0.5 m
    assert trunk_diameter_at(g, 0.5) == pytest.approx(0.27)
    assert trunk_diameter_error(g, g).error == 0
    d = trunk_diameter_error(scaled_trunk(g, 0.8), g)
    assert d.error == pytest.approx(-0.054) and d.error_pct == pytest.approx(-20)


def test_trunk_diameter_uses_the_levelling_transform():
    g = orchard_tree()
    m = np.eye(4)
    m[:3, :3] = [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]]
    m[:3, 3] = (4e5, 5e6, 300.0)
    tilted = rigid(g, m)  # input-frame coordinates with the transform that levels them
    assert trunk_diameter_at(tilted, 0.5) == pytest.approx(0.27)
    # a hand-made reference without a transform is levelled with the computed graph's
    bare = tilted.model_copy(update={"transform": np.eye(4).tolist()})
    d = trunk_diameter_error(tilted, bare)
    assert d.error == pytest.approx(0) and "computed graph's transform" in d.note


def test_no_trunk_radius_near_the_height_gives_none():
    g = orchard_tree()
    high = [n for n in g.nodes if n.kind != "trunk" or n.xyz[2] > 1.0]
    short = g.model_copy(update={"nodes": high, "edges": [e for e in g.edges if e.source in {n.id for n in high}
                                                          and e.target in {n.id for n in high}]})
    assert trunk_diameter_at(short, 0.5) is None
    d = trunk_diameter_error(short, g)
    assert d.error is None and "computed" in d.note


def test_evaluate_adds_geometry_when_a_skeleton_reference_is_given():
    g = orchard_tree()
    ref = reduce_to_forks(g)
    plain = evaluate(g, ref)
    assert plain.skeleton is None
    full = evaluate(scaled_trunk(g, 1.1), ref, skeleton_reference=g)
    assert full.skeleton.f1 == 100 and full.trunk_diameter.error == pytest.approx(0.027)


def test_a_measured_trunk_diameter_is_preferred_to_node_radii():
    from treeskel.schema.geometry import TrunkMeasures

    g = orchard_tree()
    measured = g.model_copy(update={"trunk": TrunkMeasures(diameter_05=0.30, height=1.6)})
    d = trunk_diameter_error(measured, g)
    assert d.computed == 0.30 and d.computed_source == "trunk measures" and d.reference_source == "node radii"
    assert d.error == pytest.approx(0.03)
