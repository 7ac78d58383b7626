"""GLB export: the container and every accessor are valid glTF 2.0, the content is what was asked for."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from treeskel.errors import TreeskelError
from treeskel.pruning import find_candidates
from treeskel.pruning.examples import sprout_tree
from treeskel.render.glb import LINES, POINTS, TRIANGLES, accessor_array, export, read


def _validate(doc: dict, blob: bytes) -> None:
    """The checks a loader relies on: references resolve, accessors fit, bounds and indices are right."""
    assert doc["asset"]["version"] == "2.0"
    assert sum(b["byteLength"] for b in doc.get("buffers", [])) <= len(blob)
    for view in doc.get("bufferViews", []):
        assert view["buffer"] == 0 and view["byteOffset"] % 4 == 0
        assert view["byteOffset"] + view["byteLength"] <= doc["buffers"][0]["byteLength"]
    for i, acc in enumerate(doc.get("accessors", [])):
        data = accessor_array(doc, blob, i)
        assert len(data) == acc["count"] > 0
        if "min" in acc:
            assert np.allclose(data.min(axis=0), acc["min"]) and np.allclose(data.max(axis=0), acc["max"])
    for node in doc["nodes"]:
        for c in node.get("children", []):
            assert 0 < c < len(doc["nodes"])
        if "mesh" in node:
            assert node["mesh"] < len(doc["meshes"])
    for mesh in doc.get("meshes", []):
        for prim in mesh["primitives"]:
            counts = {doc["accessors"][a]["count"] for a in prim["attributes"].values()}
            assert len(counts) == 1  # every attribute of a primitive has one value per vertex
            pos = doc["accessors"][prim["attributes"]["POSITION"]]
            assert pos["type"] == "VEC3" and pos["componentType"] == 5126 and "min" in pos and "max" in pos
            assert prim["material"] < len(doc["materials"])
            if "indices" in prim:
                idx = accessor_array(doc, blob, prim["indices"])
                assert idx.max() < pos["count"]
                if prim["mode"] == LINES:
                    assert len(idx) % 2 == 0
            if prim["mode"] == TRIANGLES:
                assert pos["count"] % 3 == 0
            for name in prim["attributes"]:
                assert name in ("POSITION", "NORMAL", "COLOR_0") or name.startswith("_")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    g = sprout_tree()
    report = find_candidates(g)
    rng = np.random.default_rng(0)
    pos = np.array([n.xyz for n in g.nodes])
    xyz = pos[rng.integers(0, len(pos), 5000)] + rng.normal(0, 0.01, (5000, 3))
    labels = np.array([10 + (n.leading_branch or 0) if n.kind == "branch" else 2 for n in g.nodes])[
        rng.integers(0, len(pos), 5000)]
    labels[:100] = 0
    path = export(xyz, labels, g, tmp_path_factory.mktemp("glb") / "tree.glb", cuts=report)
    return path, g, report, xyz, labels


def test_glb_container_is_valid(scene):
    path, *_ = scene
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0 and 28 + jlen + blen == len(data)
    doc, blob = read(path)
    _validate(doc, blob)


def test_glb_content(scene):
    path, g, report, xyz, labels = scene
    doc, blob = read(path)
    meshes = {m["name"]: m for m in doc["meshes"]}
    pts = meshes["points"]["primitives"][0]
    assert pts["mode"] == POINTS
    assert doc["accessors"][pts["attributes"]["POSITION"]]["count"] == len(xyz)
    colours = accessor_array(doc, blob, pts["attributes"]["COLOR_0"])
    assert colours.min() >= 0 and colours.max() <= 1 and len(np.unique(colours, axis=0)) >= 3
    branch = accessor_array(doc, blob, pts["attributes"]["_BRANCH_ID"]).ravel()
    assert np.array_equal(branch, np.where(labels >= 10, labels - 10, 0).astype(np.float32))
    skel = meshes["skeleton"]["primitives"][0]
    assert skel["mode"] == LINES
    assert doc["accessors"][skel["indices"]]["count"] == 2 * len(g.edges)
    assert doc["accessors"][skel["attributes"]["POSITION"]]["count"] == len(g.nodes)
    cuts = meshes["cuts"]["primitives"]
    assert sum(doc["accessors"][p["attributes"]["POSITION"]]["count"] for p in cuts) == 24 * len(report.candidates)
    # y-up with the trunk base at the origin: the tree stands on y = 0 and rises along +y
    sk = accessor_array(doc, blob, skel["attributes"]["POSITION"])
    assert abs(sk[:, 1].min()) < 1e-6 and sk[:, 1].max() > 2.0
    assert doc["scenes"][0]["extras"]["transform"] == g.transform


def test_glb_skeleton_only_and_bad_input(tmp_path):
    g = sprout_tree()
    doc, blob = read(export(None, None, g, tmp_path / "s.glb"))
    _validate(doc, blob)
    assert [m["name"] for m in doc["meshes"]] == ["skeleton"]
    with pytest.raises(TreeskelError):
        export(np.zeros((5, 2)), None, g, tmp_path / "x.glb")
    with pytest.raises(TreeskelError):
        export(np.zeros((5, 3)), np.zeros(4), g, tmp_path / "x.glb")
    (tmp_path / "bad.glb").write_bytes(b"glTF" + b"\x00" * 30)
    with pytest.raises(TreeskelError):
        read(tmp_path / "bad.glb")
