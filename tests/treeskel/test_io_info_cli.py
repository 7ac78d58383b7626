"""``treeskel info FILE``: text and JSON output, and one-line errors with exit code 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from treeskel import io
from treeskel.cloud import Cloud


@pytest.fixture()
def main(monkeypatch):
    """The real dispatcher with only the ``info`` command (the others are tested beside their modules)."""
    from treeskel import cli

    monkeypatch.setattr(cli, "BUILTIN_COMMANDS", ("info",))
    return cli.main


@pytest.fixture()
def laz(tmp_path):
    path = tmp_path / "tree.laz"
    cloud = Cloud(np.array([[500000.0, 5e6, 1.0], [500002.0, 5e6 + 1, 4.0]]), rgb=np.full((2, 3), 200, np.uint8))
    io.write(cloud, path, fields={"label": np.array([2, 10], np.int32)})
    return path


def test_info_text(laz, capsys, main):
    assert main(["info", str(laz)]) == 0
    out = capsys.readouterr().out
    assert "points:     2" in out
    assert "x  500000.0000 .. 500002.0000  (2.000)" in out
    assert "label (int32)" in out
    assert "point_format: 7" in out


def test_info_json_with_units(laz, capsys, main):
    assert main(["info", str(laz), "--json", "--units", "cm"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == "laz" and summary["points"] == 2
    assert summary["bounds_m"][0][0] == pytest.approx(5000.0)
    assert summary["colour"] is True and summary["extra"] == {"label": "int32"}


def test_info_header_only(laz, capsys, main):
    assert main(["info", str(laz), "--header-only", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["bounds_from"] == "header" and "colour" not in summary


def test_info_bad_file_is_one_line_exit_2(tmp_path, capsys, main):
    path = tmp_path / "bad.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "treeskel: error: bad.ply: no points (the PLY file has no vertex element)"


def test_info_help_explains_itself(capsys, main):
    with pytest.raises(SystemExit):
        main(["info", "--help"])
    out = capsys.readouterr().out
    assert "--units" in out and "--header-only" in out and "LAS/LAZ" in out
