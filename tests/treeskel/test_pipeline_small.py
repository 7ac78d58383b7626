"""Tiny and degenerate clouds: a warning and an honest root-only result, or a clear error below the floor."""

import numpy as np
import pytest

from tests.treeskel._trees import default_models_problem, hand_tree, perfect_pre
from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.errors import PipelineError
from treeskel.pipeline import MIN_POINTS, run, skeletonise

MODELS_PROBLEM = default_models_problem()


def _small_tree(n: int, seed: int = 0) -> np.ndarray:
    """``n`` points sampled from a small hand-made tree (stem and three scaffolds), levelled."""
    tree = hand_tree(seed=seed, spacing=0.03)
    rng = np.random.default_rng(seed)
    return tree.xyz[np.sort(rng.choice(len(tree.xyz), n, replace=False))]


def _assert_root_only(result, n_input: int):
    g = result.graph
    assert len(g.nodes) == 1 and g.edges == [] and g.leading_branches == []
    assert g.root == g.nodes[0].id and g.nodes[0].kind == "trunk" and g.nodes[0].n_points == 0
    assert result.labels.shape == (n_input,) and result.labels.dtype == np.int32
    assert result.pruning is not None and result.pruning.candidates == []
    assert result.report.counts["n_nodes"] == 1 and result.report.counts["n_leading_branches"] == 0
    assert sum(v for k, v in result.report.counts.items() if not k.startswith("n_")) == n_input


def test_no_major_branch_points_is_a_warning_with_every_filter_label_kept():
    xyz = _small_tree(300)
    pre = perfect_pre(xyz)
    labels = np.full(len(xyz), L.MINOR, np.int32)
    labels[:20] = L.NOISE
    labels[np.argsort(xyz[:, 2])[:10]] = L.GROUND
    # Two input points per subsampled point (duplicates), so the labels go through the inverse map.
    cloud = Cloud(np.vstack([xyz, xyz]))
    pre = type(pre)(**{**pre.__dict__, "labels": labels, "inverse": np.tile(np.arange(len(xyz)), 2)})
    result = skeletonise(cloud, pre)
    _assert_root_only(result, 2 * len(xyz))
    assert np.array_equal(result.labels, np.tile(labels, 2))
    assert any(
        w.startswith(f"no woody structure found: 0 major-branch points after filtering ({2 * len(xyz)} input points")
        for w in result.report.warnings
    )
    # The root sits at the base of the tree points (ground and noise excluded), not somewhere in the crown.
    tree_z = xyz[labels == L.MINOR, 2]
    assert result.graph.nodes[0].xyz[2] == pytest.approx(tree_z.min())


def test_root_only_graph_is_in_the_input_frame():
    xyz = _small_tree(200, seed=1)
    to_input = np.eye(4)
    to_input[:3, 3] = (1000.0, -2000.0, 50.0)
    pre = perfect_pre(xyz, transform=np.linalg.inv(to_input))
    pre = type(pre)(**{**pre.__dict__, "labels": np.full(len(xyz), L.MINOR, np.int32)})
    result = skeletonise(Cloud(xyz + to_input[:3, 3]), pre)
    _assert_root_only(result, len(xyz))
    assert result.graph.nodes[0].xyz[2] == pytest.approx(xyz[:, 2].min() + 50.0)
    assert np.allclose(result.graph.transform, np.linalg.inv(to_input))


def test_major_points_without_a_trunk_stay_unassigned_with_a_warning():
    # A handful of major-branch points high in the crown: too few for any trunk, fallback stem included.
    xyz = _small_tree(200, seed=2)
    labels = np.full(len(xyz), L.MINOR, np.int32)
    labels[np.argsort(-xyz[:, 2])[:5]] = L.UNASSIGNED
    pre = perfect_pre(xyz, cylinder=None)
    pre = type(pre)(**{**pre.__dict__, "labels": labels})
    result = skeletonise(Cloud(xyz), pre)
    _assert_root_only(result, len(xyz))
    assert np.array_equal(result.labels, labels)
    assert any(w.startswith("no woody structure found: no trunk in 5 major-branch points") for w in result.report.warnings)
    assert not any("taken as a vertical stem" in w for w in result.report.warnings)


def test_three_points_are_a_clear_error():
    with pytest.raises(PipelineError, match=f"only 3 points; at least {MIN_POINTS} are needed"):
        run(Cloud(np.array([[0.0, 0, 0], [0, 0, 1], [0, 1, 1]])), models=object())


def test_identical_points_are_a_clear_error():
    with pytest.raises(PipelineError, match="all 50 points have the same coordinates"):
        run(Cloud(np.ones((50, 3))), models=object())


def test_too_few_distinct_positions_after_subsampling_are_a_clear_error():
    xyz = np.random.default_rng(0).uniform(0, 1, (MIN_POINTS - 1, 3))
    with pytest.raises(PipelineError, match=f"only {MIN_POINTS - 1} distinct positions"):
        skeletonise(Cloud(xyz), perfect_pre(xyz))


def test_only_ground_is_a_clear_error():
    xyz = _small_tree(100)
    pre = perfect_pre(xyz)
    pre = type(pre)(**{**pre.__dict__, "labels": np.full(len(xyz), L.GROUND, np.int32)})
    with pytest.raises(PipelineError, match="no tree points left"):
        skeletonise(Cloud(xyz), pre)


@pytest.mark.skipif(MODELS_PROBLEM is not None, reason=MODELS_PROBLEM or "")
@pytest.mark.parametrize("n", [40, 250])
def test_tiny_synthetic_tree_runs_to_a_result_with_the_default_models(n):
    xyz = _small_tree(n, seed=3)
    result = run(Cloud(xyz))
    assert result.labels.shape == (n,) and result.labels.dtype == np.int32
    assert any(w.startswith(f"only {n} points") for w in result.report.warnings)
    g = result.graph
    assert g.node_index()[g.root].kind == "trunk" and len(g.edges) == len(g.nodes) - 1
    if len(g.nodes) == 1:
        assert any(w.startswith("no woody structure found") for w in result.report.warnings)


def test_root_only_result_files(tmp_path):
    xyz = _small_tree(150)
    pre = perfect_pre(xyz)
    pre = type(pre)(**{**pre.__dict__, "labels": np.full(len(xyz), L.MINOR, np.int32)})
    cloud = Cloud(xyz)
    result = skeletonise(cloud, pre)
    paths = result.save(tmp_path, cloud, pictures=True)
    assert {"graph.json", "labels.npy", "result.json", "pruning.json", "preview.png", "scene.glb"} <= set(paths)
    assert np.array_equal(np.load(paths["labels.npy"]), result.labels)
