"""``treeskel process``: bad input gives one readable line and a non-zero exit; a good run writes the files."""

import subprocess
import sys
from pathlib import Path

import pytest

from tests.treeskel._trees import default_models_problem
from treeskel.cli.process import parse_set
from treeskel.schema import PruningReport, TreeGraph

MODELS_PROBLEM = default_models_problem()


def _cli(*args, cwd=None):
    return subprocess.run(
        [str(Path(sys.executable).parent / "treeskel"), *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def _main(capsys, *args):
    """The CLI in this process (same code path as the console script, minus the start-up time)."""
    from treeskel.cli import main

    code = main(list(args))
    err = capsys.readouterr().err
    return subprocess.CompletedProcess(args, code, "", err)


def _one_error_line(proc):
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("treeskel: error:")
    assert "Traceback" not in proc.stderr
    return lines[0]


def test_missing_file_from_the_console_script(tmp_path):
    proc = _cli("process", str(tmp_path / "nope.ply"), "-o", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert "nope.ply" in _one_error_line(proc)


def test_not_a_cloud(tmp_path, capsys):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"this is not a ply file\n")
    _one_error_line(_main(capsys, "process", str(bad), "-o", str(tmp_path / "out")))


@pytest.mark.parametrize(
    "override, words",
    [("graph.max_gap=-1", "graph.max_gap"), ("graph.nope=1", "graph.nope"), ("graphmax_gap", "--set"), ("seed=x", "seed")],
)
def test_bad_parameters(tmp_path, capsys, override, words):
    line = _one_error_line(_main(capsys, "process", str(tmp_path / "x.ply"), "-o", str(tmp_path / "o"), "--set", override))
    assert words in line


def test_bad_params_file(tmp_path, capsys):
    p = tmp_path / "p.json"
    p.write_text("{not json")
    line = _one_error_line(_main(capsys, "process", str(tmp_path / "x.ply"), "-o", str(tmp_path / "o"), "--params", str(p)))
    assert "p.json" in line


def test_missing_model_directory(tmp_path, capsys):
    from treeskel import io
    from treeskel.synth import SynthParams, make_tree

    cloud = make_tree(SynthParams(seed=1003, n_points=10_000)).cloud
    path = tmp_path / "t.ply"
    io.write(cloud, path)
    _one_error_line(_main(capsys, "process", str(path), "-o", str(tmp_path / "o"), "--models", str(tmp_path / "none")))


def test_set_values_are_json_or_text():
    assert parse_set(["graph.bridge_holes=false", "nodes.algorithm=lloyd"]) == {
        "graph": {"bridge_holes": False},
        "nodes": {"algorithm": "lloyd"},
    }


@pytest.mark.slow
@pytest.mark.skipif(MODELS_PROBLEM is not None, reason=str(MODELS_PROBLEM))
def test_a_run_writes_the_result_files(tmp_path):
    from treeskel import io
    from treeskel.synth import SynthParams, make_tree

    cloud = make_tree(SynthParams(seed=1004, n_points=40_000)).cloud
    path = tmp_path / "t.laz"
    io.write(cloud, path)
    proc = _cli("process", str(path), "-o", str(tmp_path / "out"), "--set", "seed=1")
    assert proc.returncode == 0, proc.stderr
    assert "leading_branches" in proc.stderr and "pruning" in proc.stderr  # one progress line per stage
    names = ("graph.json", "labels.npy", "result.json", "pruning.json", "labels.ply", "labels.laz", "preview.png", "scene.glb")
    for name in names:
        assert (tmp_path / "out" / name).is_file()
    assert PruningReport.model_validate_json((tmp_path / "out" / "pruning.json").read_text()).profile
    assert TreeGraph.model_validate_json((tmp_path / "out" / "graph.json").read_text()).segments


@pytest.mark.slow
@pytest.mark.skipif(MODELS_PROBLEM is not None, reason=str(MODELS_PROBLEM))
def test_no_pictures_skips_the_png_and_glb(tmp_path, capsys):
    from treeskel import io
    from treeskel.synth import SynthParams, make_tree

    path = tmp_path / "t.ply"
    io.write(make_tree(SynthParams(seed=1005, n_points=25_000)).cloud, path)
    proc = _main(capsys, "process", str(path), "-o", str(tmp_path / "out"), "--no-pictures", "--quiet")
    assert proc.returncode == 0, proc.stderr
    written = {p.name for p in (tmp_path / "out").iterdir()}
    assert written == {"graph.json", "labels.npy", "result.json", "pruning.json", "labels.ply", "labels.laz"}
