"""``treeskel synth``: writes a readable cloud and truth files; bad parameters give one line."""

from __future__ import annotations

import numpy as np
import pytest

from treeskel.cli import main
from treeskel.io import read
from treeskel.synth import UTM_OFFSET, SynthParams, load_truth, make_tree


@pytest.mark.parametrize("ext", ["ply", "las", "laz"])
def test_synth_writes_cloud_and_truth(tmp_path, ext):
    out = tmp_path / f"tree.{ext}"
    rc = main(["synth", "--seed", "4", "--points", "12000", "--offset", "utm", "--tilt", "3", "--with-labels",
               "-o", str(out), "--truth-dir", str(tmp_path / "truth")])  # fmt: skip
    assert rc == 0
    cloud = read(out)
    truth = load_truth(tmp_path / "truth")
    assert len(cloud) == len(truth.labels) == 12_000
    assert np.array_equal(np.asarray(cloud.extra["label"]).astype(np.int32), truth.labels)
    # the file keeps millimetres at UTM-sized offsets and matches the in-memory tree
    tree = make_tree(SynthParams(seed=4, n_points=12_000, offset=UTM_OFFSET, tilt_deg=3.0))
    assert np.abs(cloud.xyz - tree.cloud.xyz).max() < 1e-3
    assert np.array_equal(cloud.rgb, tree.cloud.rgb)
    # Same graph; positions and lengths to within float noise (the last bit differs between CPUs' maths libraries).
    ref, made = truth.reference, tree.reference
    assert [(n.id, n.kind, n.leading_branch) for n in ref.nodes] == [(n.id, n.kind, n.leading_branch) for n in made.nodes]
    assert [(e.source, e.target) for e in ref.edges] == [(e.source, e.target) for e in made.edges]
    assert np.allclose([n.xyz for n in ref.nodes], [n.xyz for n in made.nodes], rtol=0, atol=1e-9)
    assert np.allclose([e.length for e in ref.edges], [e.length for e in made.edges], rtol=0, atol=1e-9)
    assert truth.info["params"]["offset"] == list(UTM_OFFSET)


def test_synth_no_colour(tmp_path):
    out = tmp_path / "t.ply"
    assert (
        main(["synth", "--points", "10000", "--no-colour", "--no-ground", "--crown", "central-leader", "-o", str(out)])
        == 0
    )
    c = read(out)
    assert c.rgb is None and len(c) == 10_000


@pytest.mark.parametrize(
    "args",
    [
        ["--points", "5"],
        ["--holes", "0.9"],
        ["--tilt", "45"],
        ["--leading", "9"],
        ["--offset", "1,2"],
        ["--offset", "x"],
    ],
)
def test_synth_bad_parameters_fail_with_one_line(tmp_path, capsys, args):
    assert main(["synth", *args, "-o", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("treeskel: error: ")
    assert not (tmp_path / "x.ply").exists()


def test_synth_refuses_unknown_output_format(tmp_path, capsys):
    assert main(["synth", "--points", "10000", "-o", str(tmp_path / "x.xyz")]) == 2
    assert "ply" in capsys.readouterr().err


def test_bundled_example_is_what_its_readme_command_makes():
    from pathlib import Path

    ex = Path(__file__).resolve().parents[2] / "examples"
    tree = make_tree(SynthParams(seed=2026, n_points=150_000))
    truth = load_truth(ex / "orchard-tree.truth")
    assert np.array_equal(truth.labels, tree.labels), "regenerate examples/ with the command in examples/README.md"
    # Same graph; positions and lengths to within float noise (the last bit differs between CPUs' maths libraries).
    ref, made = truth.reference, tree.reference
    assert [(n.id, n.kind, n.leading_branch) for n in ref.nodes] == [(n.id, n.kind, n.leading_branch) for n in made.nodes]
    assert [(e.source, e.target) for e in ref.edges] == [(e.source, e.target) for e in made.edges]
    assert np.allclose([n.xyz for n in ref.nodes], [n.xyz for n in made.nodes], rtol=0, atol=1e-9)
    assert np.allclose([e.length for e in ref.edges], [e.length for e in made.edges], rtol=0, atol=1e-9)
    cloud = read(ex / "orchard-tree.laz")
    assert np.abs(cloud.xyz - tree.cloud.xyz).max() < 1e-4
