"""Training: deterministic, saved with skops + metadata, loaded only with trusted types; CLI."""

import json
import zipfile

import numpy as np
import pytest

from treeskel import modelstore
from treeskel.cli import train as train_cli
from treeskel.errors import ModelError, ParameterError
from treeskel.params import PipelineParams
from treeskel.stages.branch_context import context_names
from treeskel.train import FIRST_EVALUATION_SEED, TRAINING_VERSION, train

TINY = PipelineParams.model_validate(
    {"branches": {"n_estimators": 3}, "ground_filter": {"n_estimators": 3}, "colour_noise": {"n_estimators": 3}}
)
KW = dict(n_trees=2, params=TINY, rows_per_tree=2000, tree_points=(20000, 30000))


def _train_parser():
    import argparse

    p = argparse.ArgumentParser()
    train_cli.register(p.add_subparsers())
    return p


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    return d, train(d, **KW)


def test_files_metadata_and_roundtrip(trained):
    d, result = trained
    assert modelstore.exists(d)
    ms = modelstore.load(d)
    for role in modelstore.ROLES:
        meta = json.loads((d / f"{role}.json").read_text())
        assert meta["sha256"] == result[role].sha256 == getattr(ms, role).info.sha256
        assert meta["version"] == result[role].version
        assert meta["training"]["synthetic_seeds"] == [0, 1]
        assert max(meta["training"]["synthetic_seeds"]) < FIRST_EVALUATION_SEED
        assert meta["content_sha256"] == modelstore.content_digest(getattr(ms, role).estimator)
        with zipfile.ZipFile(d / f"{role}.skops") as z:  # a skops archive, not a pickle
            assert "schema.json" in z.namelist()
    X = np.random.default_rng(0).random((50, len(ms.branches.feature_names))).astype(np.float32)
    assert ms.branches.predict(X).shape == (50,)
    assert [i.name for i in ms.infos()] == list(modelstore.ROLES)
    # the context forest reads the branch forest's features, its probability and the context columns,
    # and records how sure the branch forest was of its (out-of-fold) training trees
    ctx = ms.branch_context
    assert ctx.feature_names == ms.branches.feature_names + context_names(TINY.branches.context_radii)
    assert len(ctx.metadata["typical_confidence"]) == 2
    assert ctx.metadata["min_typical_confidence"] == min(ctx.metadata["typical_confidence"])
    assert 0.5 < ctx.metadata["min_typical_confidence"] <= 1
    assert all(0.5 < v <= 1 for v in ctx.metadata["typical_confidence"])


def test_training_is_deterministic(trained, tmp_path):
    d, _ = trained
    again = train(tmp_path, **KW)
    for role in modelstore.ROLES:
        a = json.loads((d / f"{role}.json").read_text())["content_sha256"]
        b = json.loads((tmp_path / f"{role}.json").read_text())["content_sha256"]
        assert a == b, role
    assert again["branches"].version == json.loads((d / "branches.json").read_text())["version"]


def test_missing_tampered_and_untrusted(trained, tmp_path):
    with pytest.raises(ModelError, match="treeskel train"):
        modelstore.load(tmp_path)
    d, _ = trained
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in d.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    (bad / "ground.skops").write_bytes((bad / "ground.skops").read_bytes()[:-10] + b"0123456789")
    with pytest.raises(ModelError, match="sha256"):
        modelstore.load(bad)
    # a model whose file holds a type outside the trusted list is refused even with a matching hash
    from sklearn.preprocessing import FunctionTransformer

    odd = tmp_path / "odd"
    for f in d.iterdir():
        odd.mkdir(exist_ok=True)
        (odd / f.name).write_bytes(f.read_bytes())
    modelstore.save(FunctionTransformer(json.dumps), odd, "ground", "x", [], {})
    with pytest.raises(ModelError, match="not trusted"):
        modelstore.load(odd)


def test_cli_if_missing_and_bad_arguments(trained, capsys):
    d, _ = trained
    p = _train_parser()
    args = p.parse_args(["train", "--out", str(d), "--if-missing"])
    assert args.func(args) == 0
    assert "already present" in capsys.readouterr().out
    args = p.parse_args(["train", "--out", str(d), "--trees", "0"])
    with pytest.raises(ParameterError):
        args.func(args)
    with pytest.raises(ParameterError, match="evaluation"):
        train(d / "x", n_trees=3, seed=400, params=TINY)


def test_train_from_labelled_cloud(tmp_path):
    from treeskel import io
    from treeskel.train import synthetic_tree

    cloud, truth = synthetic_tree(5, points=(20000, 20000))
    io.write(cloud, tmp_path / "mine.ply", fields={"label": truth})
    res = train(tmp_path / "m", from_clouds=[tmp_path / "mine.ply"], **{**KW, "n_trees": 1})
    meta = json.loads((tmp_path / "m" / "branches.json").read_text())
    assert meta["training"]["source"] == "user" and "-user1-" in res["branches"].version
    # one cloud: the context forest learns from two checkerboard halves of it
    meta = json.loads((tmp_path / "m" / "branch_context.json").read_text())
    assert meta["training"]["source"] == "user" and "-user1-" in res["branch_context"].version
    assert len(meta["typical_confidence"]) == 1
    # a role the cloud cannot teach comes from synthetic trees and says so
    for role in modelstore.ROLES:
        src = json.loads((tmp_path / "m" / f"{role}.json").read_text())["training"]["source"]
        assert src in ("user", "synthetic")
    io.write(cloud, tmp_path / "nolabel.ply")
    with pytest.raises(ParameterError, match="label"):
        train(tmp_path / "m2", from_clouds=[tmp_path / "nolabel.ply"], **KW)


def test_cli_if_missing_retrains_outdated(trained, tmp_path):
    from treeskel.cli.train import _unusable

    d, _ = trained
    assert _unusable(d) is None
    old = tmp_path / "old"
    old.mkdir()
    for f in d.iterdir():
        (old / f.name).write_bytes(f.read_bytes())
    meta = json.loads((old / "branches.json").read_text())
    assert meta["training_version"] == TRAINING_VERSION
    del meta["training_version"]  # models trained before the fringe targets
    (old / "branches.json").write_text(json.dumps(meta))
    assert "older training recipe" in _unusable(old)
    meta["training_version"] = TRAINING_VERSION
    meta["features_version"] -= 1  # same names, an older definition of what they hold
    (old / "branches.json").write_text(json.dumps(meta))
    assert f"features of version {meta['features_version']}, not {meta['features_version'] + 1}" in _unusable(old)
    meta["features_version"] += 1
    meta["feature_names"] = ["something_else"]
    (old / "branches.json").write_text(json.dumps(meta))
    assert "other features" in _unusable(old)
    meta["format_version"] = 0
    (old / "branches.json").write_text(json.dumps(meta))
    assert "format" in _unusable(old)




def test_models_without_a_context_forest_or_for_other_radii_are_unusable(trained, tmp_path):
    from treeskel.cli.train import _unusable

    d, _ = trained
    other = PipelineParams.model_validate({"branches": {"context_radii": [0.05]}})
    assert "branch_context model was trained on other features" in _unusable(d, other)
    old = tmp_path / "before-context"
    old.mkdir()
    for f in d.iterdir():
        if not f.name.startswith("branch_context"):
            (old / f.name).write_bytes(f.read_bytes())
    assert not modelstore.exists(old)
    with pytest.raises(ModelError, match="branch_context model is missing"):
        modelstore.load(old)
    p = _train_parser()
    args = p.parse_args(["train", "--out", str(tmp_path / "new"), "--context-radii", "0.1,0.05"])
    with pytest.raises(ParameterError, match="context-radii"):
        args.func(args)
    assert p.parse_args(["train", "--context-radii", "none"]).context_radii == ()


def test_synthetic_trees_made_in_parallel_give_the_rows_made_in_turn():
    from treeskel.train import _synthetic_rows

    seeds, points, params = [5, 6, 7, 8], (20_000, 25_000), PipelineParams()
    serial = list(_synthetic_rows(seeds, points, params, 0, 500, n_jobs=1))
    parallel = list(_synthetic_rows(seeds, points, params, 0, 500, n_jobs=2))
    assert [r[0] for r in parallel] == seeds
    for (s1, n1, rows1, vox1), (s2, n2, rows2, vox2) in zip(serial, parallel, strict=True):
        assert (s1, n1) == (s2, n2) and rows1.keys() == rows2.keys()
        for role in rows1:
            assert np.array_equal(rows1[role][0], rows2[role][0]) and np.array_equal(rows1[role][1], rows2[role][1])
        assert np.array_equal(vox1.X, vox2.X)


def test_branch_forests_learn_the_cross_section_columns_and_other_radii_are_unusable(trained):
    from treeskel.cli.train import _unusable
    from treeskel.stages.cross_section import feature_names as circle_names

    d, _ = trained
    ms = modelstore.load(d)
    assert ms.branches.feature_names[-6:] == circle_names(TINY.branches.circle_radii)
    assert len(ms.branches.feature_names) == 26
    assert "branches model was trained on other features" in _unusable(
        d, PipelineParams.model_validate({"branches": {"circle_radii": []}})
    )
    p = _train_parser()
    args = p.parse_args(["train", "--out", str(d / "never"), "--circle-radii", "0.3"])
    with pytest.raises(ParameterError, match="circle-radii"):
        args.func(args)
    assert p.parse_args(["train", "--circle-radii", "none"]).circle_radii == ()
