"""Stages 1-6 end to end on small synthetic trees, with tiny models trained for the test."""

import numpy as np
import pytest

from treeskel import labels as L
from treeskel import modelstore, preprocess
from treeskel.cloud import Cloud
from treeskel.errors import ModelError, PipelineError
from treeskel.params import PipelineParams
from treeskel.stages import branch_context
from treeskel.train import synthetic_tree, train

SMALL = PipelineParams.model_validate(
    {"branches": {"n_estimators": 10}, "ground_filter": {"n_estimators": 10}, "colour_noise": {"n_estimators": 10}}
)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    train(d, n_trees=3, params=SMALL, rows_per_tree=6000, tree_points=(40000, 60000))
    return modelstore.load(d)


@pytest.fixture(scope="module")
def tree():
    return synthetic_tree(1002, points=(80000, 80000))


def test_contract_and_accuracy(models, tree):
    cloud, truth = tree
    calls = []
    pre = preprocess.run(cloud, SMALL, models, progress=lambda s, f: calls.append((s, f)))
    m = len(pre.sample_index)
    assert pre.inverse.shape == (len(cloud),) and pre.inverse.max() < m
    assert pre.xyz.shape == (m, 3) and pre.labels.shape == (m,) and pre.labels.dtype == np.int32
    assert set(np.unique(pre.labels)) <= {L.GROUND, L.NOISE, L.MINOR, L.UNASSIGNED}
    assert np.allclose(pre.xyz, cloud.xyz[pre.sample_index] @ pre.transform[:3, :3].T + pre.transform[:3, 3])
    assert [s for s, _ in pre.timings] == [s for s, _ in calls]
    assert all(b > a for (_, a), (_, b) in zip(calls, calls[1:], strict=False))
    assert pre.cylinder is not None and 0.05 < pre.cylinder.radius < 0.2
    t = truth[pre.sample_index]
    ground_oa = np.mean((t == L.GROUND) == (pre.labels == L.GROUND))
    wood = L.is_tree(t) & L.is_tree(pre.labels)
    major_oa = np.mean(L.is_major(t[wood]) == (pre.labels[wood] == L.UNASSIGNED))
    # tiny forests trained on three small trees: loose floors (the benchmark measures the real models)
    assert ground_oa > 0.98, ground_oa
    assert major_oa > 0.93, major_oa
    # the ground sits at z = 0 in the levelled frame
    assert abs(np.median(pre.xyz[t == L.GROUND, 2])) < 0.03


def test_no_colour_no_ground_warn(models, tree):
    cloud, truth = tree
    tree_only = cloud.subset(truth != L.GROUND)
    grey = Cloud(tree_only.xyz)
    pre = preprocess.run(grey, SMALL, models)
    text = " ".join(pre.warnings)
    assert "colour-noise classification skipped" in text
    assert "no ground plane" in text
    assert not (pre.labels == L.GROUND).any()
    assert pre.cylinder is not None


def test_deterministic_and_errors(models, tree):
    cloud, _ = tree
    a = preprocess.run(cloud, SMALL, models)
    b = preprocess.run(cloud, SMALL, models)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.transform, b.transform)
    with pytest.raises(PipelineError):
        preprocess.run(Cloud(np.zeros((2, 3))), SMALL, models)
    wrong = modelstore.StoredModel(models.branches.estimator, models.branches.info, ("x",), {})
    with pytest.raises(ModelError, match="treeskel train"):
        preprocess.run(cloud, SMALL, modelstore.ModelSet(models.ground, models.colour_noise, wrong, models.branch_context))
    # the right names with an older definition behind them are refused too
    older = {**models.ground.metadata, "features_version": models.ground.metadata["features_version"] - 1}
    stale = modelstore.StoredModel(models.ground.estimator, models.ground.info, models.ground.feature_names, older)
    with pytest.raises(ModelError, match=r"ground model was trained on features of version \d+, .*run `treeskel train`"):
        preprocess.run(cloud, SMALL, modelstore.ModelSet(stale, models.colour_noise, models.branches, models.branch_context))
    # the context forest is trained for its radii: other radii are refused with the remedy
    other = SMALL.model_copy(update={"branches": SMALL.branches.model_copy(update={"context_radii": (0.05,)})})
    with pytest.raises(ModelError, match="context radii"):
        preprocess.run(cloud, other, models)
    # and the branch forests for their cross-section radii: the message names both sets
    table_1 = SMALL.model_copy(update={"branches": SMALL.branches.model_copy(update={"circle_radii": ()})})
    with pytest.raises(ModelError, match=r"cross-section radii 3 cm, 4.5 cm, not none.*circle_radii"):
        preprocess.run(cloud, table_1, models)


def test_the_context_forest_runs_only_on_clouds_like_its_training_trees(models, tree):
    cloud, truth = tree
    applied = preprocess.run(cloud, SMALL, models)
    assert not [w for w in applied.warnings if "branch context" in w]
    off = SMALL.model_copy(update={"branches": SMALL.branches.model_copy(update={"context_radii": ()})})
    first = preprocess.run(cloud, off, models)
    assert not np.array_equal(first.labels, applied.labels)  # the context forest changed calls
    # a context model that learnt only from trees the first forest was surer of than of this one
    meta = {**models.branch_context.metadata, "min_typical_confidence": 1.01}
    strict = modelstore.StoredModel(models.branch_context.estimator, models.branch_context.info,
                                    models.branch_context.feature_names, meta)  # fmt: skip
    skipped = preprocess.run(cloud, SMALL, modelstore.ModelSet(models.ground, models.colour_noise, models.branches, strict))
    assert np.array_equal(skipped.labels, first.labels)
    assert np.allclose(skipped.major_probability, first.major_probability, atol=1e-12)
    (why,) = [w for w in skipped.warnings if "branch context" in w]
    assert "not applied" in why and "(1.010)" in why



def test_the_context_forest_still_runs_on_a_cloud_a_little_less_sure_than_its_training_trees(models, tree, monkeypatch):
    cloud, _ = tree
    # 4 mm of jitter: a scan noisier than the training trees, of which the first forest is less sure
    noisy = Cloud(cloud.xyz + 0.004 * np.random.default_rng(0).standard_normal(cloud.xyz.shape), cloud.rgb)
    seen = []
    real = branch_context.typical_confidence
    monkeypatch.setattr(branch_context, "typical_confidence", lambda p, n: seen.append(real(p, n)) or seen[-1])
    preprocess.run(noisy, SMALL, models)
    typical = seen[-1]
    assert 0.5 < typical < 0.9999
    # the least sure training tree was surer than this cloud, by less than the slack allows
    meta = {**models.branch_context.metadata, "min_typical_confidence": 1 - (1 - typical) / 1.5}
    near = modelstore.StoredModel(models.branch_context.estimator, models.branch_context.info,
                                  models.branch_context.feature_names, meta)  # fmt: skip
    near_set = modelstore.ModelSet(models.ground, models.colour_noise, models.branches, near)
    ran = preprocess.run(noisy, SMALL, near_set)
    assert not [w for w in ran.warnings if "branch context" in w]
    no_slack = SMALL.model_copy(update={"branches": SMALL.branches.model_copy(update={"context_gate_slack": 1.0})})
    refused = preprocess.run(noisy, no_slack, near_set)
    (why,) = [w for w in refused.warnings if "branch context" in w]
    assert "not applied" in why and "1 times" in why
    assert not np.array_equal(refused.labels, ran.labels)

def test_a_lawn_without_a_tree_is_preprocessed_without_error(models):
    # everything the ground filter takes: no wood reaches the branch forests (the pipeline then
    # says there are no tree points left)
    rng = np.random.default_rng(4)
    xy = rng.uniform(-3, 3, (60000, 2))
    lawn = Cloud(np.c_[xy, 0.004 * rng.standard_normal(60000) + 0.01 * xy[:, 0]])
    pre = preprocess.run(lawn, SMALL, models)
    assert pre.labels.shape == (len(pre.xyz),)
