"""The PNG preview: written, non-trivial, cuts accepted in every form, bad input refused."""

from __future__ import annotations

import numpy as np
import pytest

from treeskel.errors import TreeskelError
from treeskel.render.png import render
from treeskel.schema import Edge, Node, TreeGraph


def _scene():
    rng = np.random.default_rng(1)
    nodes = [Node(id=i, xyz=(0.0, 0.0, 0.3 * i), kind="trunk") for i in range(4)]
    nodes += [Node(id=10 + i, xyz=(0.2 * (i + 1), 0.0, 0.9 + 0.1 * i), kind="branch", leading_branch=1) for i in range(3)]
    edges = [Edge(source=i, target=i + 1, length=0.3) for i in range(3)]
    edges += [Edge(source=3, target=10, length=0.2), Edge(source=10, target=11, length=0.2), Edge(source=11, target=12, length=0.2)]
    graph = TreeGraph(root=0, nodes=nodes, edges=edges)
    trunk = rng.normal(size=(3000, 3)) * [0.05, 0.05, 0.3] + [0, 0, 0.45]
    branch = rng.normal(size=(2000, 3)) * [0.2, 0.02, 0.05] + [0.4, 0, 1.0]
    ground = rng.uniform(-1, 1, size=(2000, 3)) * [1, 1, 0.01]
    xyz = np.concatenate([trunk, branch, ground])
    labels = np.r_[np.full(3000, 2), np.full(2000, 11), np.zeros(2000, int)]
    return xyz, labels, graph


def _pixels(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)


def test_png_written_and_not_blank(tmp_path):
    xyz, labels, graph = _scene()
    out = render(xyz, labels, graph, tmp_path / "sub" / "tree.png", cuts=np.array([[0.3, 0.0, 0.95]]))
    assert out.exists() and out.stat().st_size > 20_000
    img = _pixels(out)
    assert img.shape[0] > 400 and img.shape[1] > 1200
    # Many distinct colours: points of several labels, lines and the cut were drawn, not an empty canvas.
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 50
    assert (rgb.min(axis=1) < 200).mean() > 0.01


def test_png_cut_colour_present(tmp_path):
    xyz, labels, graph = _scene()
    plain = _pixels(render(xyz, labels, graph, tmp_path / "a.png"))
    marked = _pixels(render(xyz, labels, graph, tmp_path / "b.png", cuts=[(0.3, 0.0, 0.95)]))
    def red(img):
        return int(((img[..., 0] > 0.9) & (img[..., 1] < 0.15) & (img[..., 2] < 0.15)).sum())
    assert red(marked) > red(plain) + 20


def test_png_deterministic(tmp_path):
    xyz, labels, graph = _scene()
    a = render(xyz, labels, graph, tmp_path / "a.png", max_points=1000).read_bytes()
    b = render(xyz, labels, graph, tmp_path / "b.png", max_points=1000).read_bytes()
    assert a == b


def test_png_rejects_mismatched_labels(tmp_path):
    xyz, labels, graph = _scene()
    with pytest.raises(TreeskelError):
        render(xyz, labels[:-1], graph, tmp_path / "x.png")
