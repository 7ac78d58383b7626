"""End to end: the skeleton stages on perfect preprocessing, the full pipeline with the default models,
the result files and the run report."""

import json

import numpy as np
import pytest

from tests.treeskel._trees import default_models_problem, hand_tree, perfect_pre
from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.errors import PipelineError
from treeskel.evaluate import evaluate
from treeskel.oracle import oracle_preprocess
from treeskel.params import PipelineParams
from treeskel.pipeline import run, skeletonise
from treeskel.synth import SynthParams, make_tree

MODELS_PROBLEM = default_models_problem()


@pytest.fixture(scope="module")
def small_tree():
    return make_tree(SynthParams(seed=1004, n_points=60_000, hole_rate=0.1))


@pytest.mark.slow
def test_oracle_preprocessing_meets_accuracy_floors(small_tree):
    result = skeletonise(small_tree.cloud, oracle_preprocess(small_tree))
    ev = evaluate(result.graph, small_tree.reference, labels=result.labels, truth_labels=small_tree.labels)
    g = ev.graph.overall
    # Floors a little under what this tree scores (nodes 87 %, edges 67 %, OA 97 %), so a regression fails.
    assert g.nodes_true_pct >= 78
    assert g.edges_true_pct >= 55
    assert ev.points.overall_accuracy >= 94
    assert ev.points.rest_pct <= 2


@pytest.mark.slow
def test_improvements_beat_the_paper_setting(small_tree):
    pre = oracle_preprocess(small_tree)
    paper = PipelineParams.paper()
    scores = []
    for p in (paper, PipelineParams()):
        r = skeletonise(small_tree.cloud, pre, p)
        ev = evaluate(r.graph, small_tree.reference, labels=r.labels, truth_labels=small_tree.labels)
        scores.append((ev.graph.overall.nodes_true_pct, ev.points.overall_accuracy))
    assert scores[1][0] > scores[0][0] and scores[1][1] > scores[0][1]


def _off_axis(graph, skeleton) -> np.ndarray:
    """Distance of every graph branch node inside a chain to the nearest true skeleton edge, m."""
    index = {n.id: i for i, n in enumerate(skeleton.nodes)}
    xyz = np.array([n.xyz for n in skeleton.nodes])
    a = np.array([xyz[index[e.source]] for e in skeleton.edges])
    ab = np.array([xyz[index[e.target]] for e in skeleton.edges]) - a
    degree: dict[int, int] = {}
    for e in graph.edges:
        degree[e.source] = degree.get(e.source, 0) + 1
        degree[e.target] = degree.get(e.target, 0) + 1
    out = []
    for n in graph.nodes:
        if n.kind == "branch" and degree.get(n.id) == 2:
            t = np.clip(((np.array(n.xyz) - a) * ab).sum(1) / (ab * ab).sum(1), 0, 1)
            out.append(np.linalg.norm(a + t[:, None] * ab - n.xyz, axis=1).min())
    return np.asarray(out)


@pytest.mark.slow
def test_branch_nodes_sit_nearer_the_axis_when_recentred():
    # Half the bark in holes: slice means drift towards the seen side.
    tree = make_tree(SynthParams(seed=1002, n_points=60_000, hole_rate=0.5))
    pre = oracle_preprocess(tree)
    on = _off_axis(skeletonise(tree.cloud, pre).graph, tree.skeleton)
    off = _off_axis(skeletonise(tree.cloud, pre, PipelineParams(nodes={"recentre": False})).graph, tree.skeleton)
    assert np.median(on) < 0.7 * np.median(off)
    assert np.percentile(on, 90) < 0.7 * np.percentile(off, 90)


@pytest.mark.slow
@pytest.mark.skipif(MODELS_PROBLEM is not None, reason=str(MODELS_PROBLEM))
def test_full_pipeline_with_default_models(small_tree):
    calls = []
    result = run(small_tree.cloud, progress=lambda s, f: calls.append((s, f)))
    ev = evaluate(result.graph, small_tree.reference, labels=result.labels, truth_labels=small_tree.labels)
    # The classifiers' errors come on top of the skeleton's (bench/bench_accuracy.py: full vs oracle).
    assert ev.points.overall_accuracy >= 65
    stages = {st.name: st for st in ev.stages}
    assert stages["ground_tree"].overall_accuracy >= 97
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert {"trunk", "branch_nodes", "graph", "leading_branches", "geometry", "pruning"} <= {s for s, _ in calls}
    assert result.graph.segments and result.graph.trunk is not None and result.graph.trunk.diameter_05
    assert result.pruning is not None
    assert result.report.models and all(m.version for m in result.report.models)


@pytest.mark.skipif(MODELS_PROBLEM is not None, reason=str(MODELS_PROBLEM))
def test_cloud_without_colour_is_a_warning_not_a_failure(small_tree):
    grey = Cloud(small_tree.cloud.xyz)
    result = run(grey)
    assert any("colour" in w for w in result.report.warnings)
    assert result.labels.shape == (len(grey),)


def test_result_files(tmp_path):
    from treeskel import io

    tree = hand_tree(seed=1, spacing=0.012)
    cloud = Cloud(tree.xyz)
    result = skeletonise(cloud, perfect_pre(tree.xyz))
    paths = result.save(tmp_path, cloud, pictures=False)
    assert {p.name for p in paths.values()} == {"graph.json", "labels.npy", "result.json", "pruning.json", "labels.ply", "labels.laz"}
    assert np.array_equal(np.load(paths["labels.npy"]), result.labels)
    report = json.loads(paths["result.json"].read_text())
    assert report["parameters"]["graph"]["max_gap"] == 0.03
    assert {t["stage"] for t in report["timings"]} >= {"trunk", "branch_nodes", "graph", "leading_branches", "geometry", "pruning"}
    graph = json.loads(paths["graph.json"].read_text())
    assert graph["frame"] == "input" and len(graph["transform"]) == 4
    for name in ("labels.ply", "labels.laz"):
        back = io.read(paths[name])
        assert np.array_equal(np.asarray(back.extra["label"]).astype(np.int32), result.labels)


def test_report_counts_every_point():
    tree = hand_tree(seed=2, spacing=0.012)
    result = skeletonise(Cloud(tree.xyz), perfect_pre(tree.xyz))
    label_counts = {k: v for k, v in result.report.counts.items() if not k.startswith("n_")}
    assert sum(label_counts.values()) == len(tree.xyz)
    assert result.report.counts["n_leading_branches"] == 3
    assert result.report.peak_memory_bytes > 0


def test_hand_tree_branches_match_their_scaffolds():
    tree = hand_tree(seed=3, spacing=0.01)
    result = skeletonise(Cloud(tree.xyz), perfect_pre(tree.xyz))
    from treeskel.evaluate import assign_points

    score = assign_points(result.labels, tree.truth)
    assert score.overall_accuracy >= 93  # this tree scores 94.5 % with level-set nodes (k-means: 95-96 %)


def test_no_wood_is_a_warning_and_a_root_only_result():
    tree = hand_tree(seed=1, spacing=0.02)
    pre = perfect_pre(tree.xyz)
    pre = type(pre)(**{**pre.__dict__, "labels": np.full(len(tree.xyz), L.MINOR, np.int32)})
    result = skeletonise(Cloud(tree.xyz), pre)
    assert any(w.startswith("no woody structure found") for w in result.report.warnings)
    assert len(result.graph.nodes) == 1 and (result.labels == L.MINOR).all()


def test_missing_cylinder_falls_back_with_a_warning():
    tree = hand_tree(seed=1, spacing=0.012)
    result = skeletonise(Cloud(tree.xyz), perfect_pre(tree.xyz, cylinder=None))
    assert any("trunk cylinder" in w for w in result.report.warnings)
    assert result.graph.node_index()[result.graph.root].kind == "trunk"


def test_empty_cloud_is_a_clear_error():
    with pytest.raises(PipelineError, match="no points"):
        run(Cloud(np.zeros((0, 3))), models=object())
