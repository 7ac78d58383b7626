"""The pipeline's branch geometry and pruning: measured on the pipeline's own point-to-node
assignment, written with the pictures, and never at the cost of the skeleton."""

import numpy as np
import pytest

from tests.treeskel._trees import hand_tree, perfect_pre, tube
from treeskel.cloud import Cloud
from treeskel.oracle import oracle_preprocess
from treeskel.params import PipelineParams
from treeskel.pipeline import skeletonise
from treeskel.render import glb
from treeskel.schema import Edge, Node, PruningReport, TreeGraph
from treeskel.stages.measure import measure_and_prune
from treeskel.synth import SynthParams, make_tree


@pytest.fixture(scope="module")
def synth_result():
    tree = make_tree(SynthParams(seed=1006, n_points=40_000))
    return tree, skeletonise(tree.cloud, oracle_preprocess(tree))


def test_small_synthetic_tree_gets_segments_and_trunk_measures(synth_result):
    tree, result = synth_result
    graph = result.graph
    assert len(graph.segments) >= 5
    assert all(n.radius is not None and n.radius > 0 for n in graph.nodes)
    # Measured on the pipeline's own trunk slices: within a few mm of the generator's trunk.
    assert graph.trunk is not None and graph.trunk.diameter_05 is not None
    assert abs(graph.trunk.diameter_05 - tree.trunk_diameter_05) < 0.005
    ids = {n.id for n in graph.nodes}
    assert isinstance(result.pruning, PruningReport)
    for cand in result.pruning.candidates:
        assert set(cand.removed_nodes) <= ids
    counts = result.report.counts
    assert counts["n_segments"] == len(graph.segments)
    assert counts["n_pruning_candidates"] == len(result.pruning.candidates)


def test_geometry_and_pruning_are_timed_stages_with_progress():
    tree = hand_tree(seed=4, spacing=0.012)
    calls = []
    result = skeletonise(Cloud(tree.xyz), perfect_pre(tree.xyz), progress=lambda s, f: calls.append((s, f)))
    names = [s for s, _ in calls]
    assert names[-2:] == ["geometry", "pruning"]
    assert [f for _, f in calls] == sorted(f for _, f in calls) and calls[-1][1] == pytest.approx(1.0)
    assert {"geometry", "pruning"} <= {t.stage for t in result.report.timings}
    # The hand tree's stem is a 0.1 m radius tube.
    assert result.graph.trunk.diameter_05 == pytest.approx(2 * tree.trunk_radius, abs=0.003)


def test_pruning_warnings_reach_the_run_report():
    # A lying log: the graph runs along it and its "branches" are far too thick to cut.
    xyz = tube((0, 0, 0.1), (2, 0, 0.1), 0.1, 0.01, np.random.default_rng(0))
    result = skeletonise(Cloud(xyz), perfect_pre(xyz))
    assert result.pruning.warnings
    for w in result.pruning.warnings:
        assert f"pruning: {w}" in result.report.warnings


def test_a_stump_of_one_trunk_node_keeps_its_graph():
    # Shorter than one trunk slice, without the foot node: the whole skeleton is one trunk node.
    xyz = tube((0, 0, 0), (0, 0, 0.05), 0.1, 0.01, np.random.default_rng(1))
    params = PipelineParams.model_validate({"trunk": {"refine_nodes": False}})
    result = skeletonise(Cloud(xyz), perfect_pre(xyz, cylinder=((0, 0, 0.025), (0, 0, 1), 0.1)), params)
    assert len(result.graph.nodes) == 1 and result.graph.nodes[0].kind == "trunk"
    assert result.pruning.candidates == []
    PruningReport.model_validate_json(result.pruning.model_dump_json())


def _not_a_tree() -> TreeGraph:
    """A graph the geometry cannot use: node 2 hangs from two parents."""
    nodes = [Node(id=i, xyz=(0, 0, 0.3 * i), kind="trunk") for i in range(3)]
    edges = [Edge(source=0, target=1, length=0.3), Edge(source=0, target=2, length=0.6), Edge(source=1, target=2, length=0.3)]
    return TreeGraph(root=0, nodes=nodes, edges=edges)


def test_a_graph_the_geometry_rejects_keeps_the_skeleton():
    graph = _not_a_tree()
    stages = []
    out, pruning, warnings = measure_and_prune(
        graph, np.zeros((3, 3)), np.array([0, 1, 2]), np.eye(4), PipelineParams(), stage=stages.append
    )
    assert out is graph and not out.segments
    assert pruning.candidates == [] and pruning.profile == PipelineParams().pruning.profile
    assert len(warnings) == 1 and "two parents" in warnings[0] and pruning.warnings == warnings
    assert stages == ["geometry", "pruning"]


def test_programming_errors_are_not_turned_into_warnings():
    with pytest.raises(AttributeError):
        measure_and_prune(None, np.zeros((0, 3)), np.zeros(0), np.eye(4), PipelineParams())


def test_saved_files_and_pictures(synth_result, tmp_path):
    tree, result = synth_result
    paths = result.save(tmp_path / "all", tree.cloud)
    assert set(paths) == {
        "graph.json", "labels.npy", "result.json", "pruning.json", "labels.ply", "labels.laz", "preview.png", "scene.glb",
    }
    assert {p.name for p in paths.values()} == set(paths)
    back = PruningReport.model_validate_json(paths["pruning.json"].read_text())
    assert back == result.pruning
    assert TreeGraph.model_validate_json(paths["graph.json"].read_text()).segments == result.graph.segments
    assert paths["preview.png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc, _ = glb.read(paths["scene.glb"])
    assert doc["asset"]["version"] == "2.0"

    plain = result.save(tmp_path / "plain", tree.cloud, pictures=False)
    assert "preview.png" not in plain and "scene.glb" not in plain and "pruning.json" in plain
    assert not (tmp_path / "plain" / "preview.png").exists()
