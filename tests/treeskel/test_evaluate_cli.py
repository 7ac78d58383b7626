"""``treeskel evaluate`` end to end: files in, table and JSON out, one-line errors with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.treeskel.test_evaluate_graphs import moved, orchard_tree
from treeskel import cli
from treeskel.evaluate import reduce_to_forks


@pytest.fixture
def run(monkeypatch, capsys):
    """Call the real ``treeskel`` entry point; returns (exit code, stdout, stderr)."""
    try:
        cli.build_parser()
    except ModuleNotFoundError as err:  # another command's module is not written yet: run ours alone
        if not (err.name or "").startswith("treeskel.cli."):
            raise
        monkeypatch.setattr(cli, "BUILTIN_COMMANDS", ("evaluate",))

    def call(*argv: str) -> tuple[int, str, str]:
        code = cli.main(list(argv))
        out = capsys.readouterr()
        return code, out.out, out.err

    return call


@pytest.fixture
def files(tmp_path):
    sk = orchard_tree()
    ref = reduce_to_forks(sk)
    paths = {
        "skeleton": tmp_path / "skeleton.json",
        "reference": tmp_path / "reference.json",
        "moved": tmp_path / "moved.json",
    }
    paths["skeleton"].write_text(sk.model_dump_json())
    paths["reference"].write_text(ref.model_dump_json())
    fork = next(n.id for n in ref.nodes if n.leading_branch == 1)
    paths["moved"].write_text(moved(sk, fork, (0.1, 0, 0)).model_dump_json())
    truth = np.repeat(np.array([0, 2, 3, 11, 12, 13], dtype=np.int32), 50)
    pred = truth.copy()
    pred[truth == 12] = 14  # renumbered
    pred[np.flatnonzero(truth == 11)[:10]] = 4  # unassigned
    np.save(tmp_path / "pred.npy", pred)
    np.savez(tmp_path / "truth.npz", labels=truth)
    paths.update(pred=tmp_path / "pred.npy", truth=tmp_path / "truth.npz", tmp=tmp_path)
    return paths


def test_help_explains_inputs_and_metrics(capsys, run):
    with pytest.raises(SystemExit) as exit_:
        run("evaluate", "--help")
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for words in ("REFERENCE.json", "--truth-labels", "50 mm", "docs/reference-graph.md", "length-weighted", "exit status"):
        assert words.lower() in text.lower()


def test_scores_printed_beside_the_paper_and_written_as_json(run, files):
    out_json = files["tmp"] / "scores.json"
    code, out, err = run(
        "evaluate", str(files["skeleton"]), str(files["reference"]), "--labels", str(files["pred"]),
        "--truth-labels", str(files["truth"]), "--skeleton-reference", str(files["skeleton"]), "--json", str(out_json),
    )
    assert code == 0 and err == ""
    assert "81.03 %" in out and "95.19 %" in out and "LB 3" in out
    report = json.loads(out_json.read_text())
    from treeskel.evaluate import EvaluationReport

    assert EvaluationReport.model_validate(report).model_dump(mode="json") == report  # the JSON round-trips
    assert report["graph"]["overall"]["nodes_true_pct"] == 100
    assert report["points"]["overall_accuracy"] == pytest.approx(100 * (1 - 10 / 200))
    assert report["points"]["leading_branch_map"] == {"1": 1, "4": 2, "3": 3}
    assert report["skeleton"]["f1"] == 100


def test_a_degraded_graph_scores_lower(run, files):
    out_json = files["tmp"] / "moved.json.out"
    code, _, _ = run("evaluate", str(files["moved"]), str(files["reference"]), "--json", str(out_json))
    assert code == 0
    assert json.loads(out_json.read_text())["graph"]["overall"]["nodes_true_pct"] < 100
    # a wider tolerance forgives the 10 cm move
    code, _, _ = run("evaluate", str(files["moved"]), str(files["reference"]), "--tolerance", "0.12", "--json", str(out_json))
    assert json.loads(out_json.read_text())["graph"]["overall"]["nodes_true_pct"] == 100


def test_labels_in_a_point_cloud_file(run, files):
    from treeskel.cloud import Cloud
    from treeskel.io import write

    truth = np.load(files["pred"])
    ply = files["tmp"] / "labels.ply"
    write(Cloud(np.zeros((truth.size, 3)) + np.arange(truth.size)[:, None]), str(ply), fields={"label": truth})
    code, out, _ = run("evaluate", str(files["skeleton"]), str(files["reference"]), "--labels", str(ply),
                       "--truth-labels", str(files["pred"]))
    assert code == 0 and "point assignment OA                  100.00 %" in out


def bad_inputs(files):
    t = files["tmp"]
    (t / "notjson.json").write_text("{nope")
    (t / "badref.json").write_text(json.dumps({"root": 0, "nodes": [{"id": 0, "xyz": [0, 0], "kind": "trunk"}], "edges": []}))
    (t / "noedges.json").write_text(json.dumps({"root": 0, "nodes": [{"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}], "edges": []}))
    np.savez(t / "wrongkey.npz", codes=np.zeros(3, int))
    np.save(t / "bad_codes.npy", np.array([0, 7, 2]))
    np.save(t / "short.npy", np.array([0, 2]))
    sk, ref = str(files["skeleton"]), str(files["reference"])
    return [
        (("evaluate", str(t / "missing.json"), ref), "graph file not found"),
        (("evaluate", sk, str(t / "notjson.json")), "is not JSON"),
        (("evaluate", sk, str(t / "badref.json")), "nodes.0.xyz"),
        (("evaluate", sk, str(t / "noedges.json")), "at least two nodes"),
        (("evaluate", sk, ref, "--labels", str(files["pred"])), "go together"),
        (("evaluate", sk, ref, "--labels", str(files["pred"]), "--truth-labels", str(t / "wrongkey.npz")), "no array named 'labels'"),
        (("evaluate", sk, ref, "--labels", str(t / "bad_codes.npy"), "--truth-labels", str(files["pred"])), "unknown label code 7"),
        (("evaluate", sk, ref, "--labels", str(t / "short.npy"), "--truth-labels", str(files["truth"])), "2 points but truth labels have 300"),
        (("evaluate", sk, ref, "--labels", str(t / "x.npy"), "--truth-labels", str(files["truth"])), "labels file not found"),
        (("evaluate", sk, ref, "--labels", str(t / "notjson.json"), "--truth-labels", str(files["truth"])), "labels"),
        (("evaluate", sk, ref, "--tolerance", "-1"), "--tolerance"),
        (("evaluate", sk, ref, "--spur-length", "5"), "--spur-length"),
        (("evaluate", sk, ref, "--json", str(t / "no" / "dir" / "x.json")), "cannot write"),
    ]


def test_bad_input_is_one_line_and_exit_2(run, files):
    for argv, message in bad_inputs(files):
        code, out, err = run(*argv)
        assert code == 2, argv
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("treeskel: error:"), (argv, err)
        assert message in lines[0], (argv, err)


def test_console_script_help():
    # the installed command, when every built-in command module exists
    proc = subprocess.run([sys.executable, "-c", "from treeskel.cli import main; main(['evaluate', '--help'])"],
                          capture_output=True, text=True, timeout=60)
    if "ModuleNotFoundError: No module named 'treeskel.cli." in proc.stderr:
        pytest.skip("another command module of the CLI is not written yet")
    assert proc.returncode == 0 and "REFERENCE.json" in proc.stdout


@pytest.mark.parametrize("compress", [False, True])
def test_a_saved_synthetic_truth_scores_100_from_its_files(run, tmp_path, compress):
    synth = pytest.importorskip("treeskel.synth")
    tree = synth.make_tree(synth.SynthParams(seed=5, n_points=20_000))
    d = synth.save_truth(tree, tmp_path / "truth", compress=compress)
    labels = d / ("labels.npz" if compress else "labels.npy")
    out_json = tmp_path / "scores.json"
    code, out, err = run("evaluate", str(d / "skeleton.json"), str(d / "reference_graph.json"), "--labels", str(labels),
                         "--truth-labels", str(labels), "--skeleton-reference", str(d / "skeleton.json"), "--json", str(out_json))
    assert code == 0, err
    report = json.loads(out_json.read_text())
    assert report["graph"]["overall"]["nodes_true_pct"] == report["graph"]["overall"]["edges_true_pct"] == 100
    assert report["points"]["overall_accuracy"] == 100 and report["skeleton"]["f1"] == 100
