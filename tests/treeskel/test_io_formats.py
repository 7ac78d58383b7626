"""Format variants the reader must understand: PLY dialects, XYZ text layouts, LAS details, units."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treeskel import io
from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError

PTS = np.array([[1.5, -2.25, 3.0], [4.0, 5.0, 6.125], [7.0, 8.5, 9.0]])


def _ply(path, header_lines: list[str], body: bytes, encoding="binary_little_endian", newline="\n"):
    head = newline.join(["ply", f"format {encoding} 1.0", *header_lines, "end_header"]) + newline
    path.write_bytes(head.encode() + body)
    return path


def test_ply_crlf_header_trailing_space_and_odd_property_order(tmp_path):
    rec = np.zeros(3, dtype=[("z", "<f4"), ("nx", "<f4"), ("x", "<f4"), ("y", "<f4")])
    rec["x"], rec["y"], rec["z"], rec["nx"] = PTS[:, 0], PTS[:, 1], PTS[:, 2], 0.5
    lines = ["element vertex 3", "property float z", "property float nx", "property float x", "property float y"]
    head = ("ply \r\nformat binary_little_endian 1.0\r\n" + "\r\n".join(lines) + "\r\nend_header\r\n").encode()
    path = tmp_path / "crlf.ply"
    path.write_bytes(head + rec.tobytes())
    cloud = io.read(path)
    np.testing.assert_array_equal(cloud.xyz, PTS)
    np.testing.assert_array_equal(cloud.extra["nx"], [0.5] * 3)
    assert cloud.source.header["fields"] == ["z", "nx", "x", "y"]


def test_ply_big_endian_double_with_uint16_colour_and_alpha(tmp_path):
    rec = np.zeros(
        3, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("r", ">u2"), ("g", ">u2"), ("b", ">u2"), ("a", ">u2")]
    )
    for i, k in enumerate("xyz"):
        rec[k] = PTS[:, i]
    rec["r"], rec["g"], rec["b"], rec["a"] = [65535, 0, 257], [0, 65535, 514], [0, 0, 771], 65535
    lines = ["element vertex 3", *[f"property double {k}" for k in "xyz"]]
    lines += ["property ushort red", "property ushort green", "property ushort blue", "property ushort alpha"]
    cloud = io.read(_ply(tmp_path / "be.ply", lines, rec.tobytes(), "binary_big_endian"))
    np.testing.assert_array_equal(cloud.xyz, PTS)
    np.testing.assert_array_equal(cloud.rgb, [[255, 0, 0], [0, 255, 0], [1, 2, 3]])
    assert cloud.extra == {}  # alpha is dropped


def test_ply_faces_before_vertices_are_skipped(tmp_path):
    faces = b"".join(np.array([k], np.uint8).tobytes() + np.arange(k, dtype="<i4").tobytes() for k in (3, 4, 0))
    rec = PTS.astype("<f4").tobytes()
    lines = ["element face 3", "property list uchar int vertex_indices", "element vertex 3"]
    lines += [f"property float {k}" for k in "xyz"] + ["element edge 1", "property int a"]
    cloud = io.read(_ply(tmp_path / "faces.ply", lines, faces + rec + bytes(4)))
    np.testing.assert_allclose(cloud.xyz, PTS)


def test_ply_ascii_with_diffuse_colour_intensity_and_faces(tmp_path):
    lines = ["element vertex 3", *[f"property float {k}" for k in "xyz"]]
    lines += ["property uchar diffuse_red", "property uchar diffuse_green", "property uchar diffuse_blue"]
    lines += [
        "property float scalar_Intensity",
        "property int label",
        "element face 1",
        "property list uchar int vertex_indices",
    ]
    body = b"1.5 -2.25 3 10 20 30 0.5 7\n4 5 6.125 40 50 60 1 8\n\n7 8.5 9 70 80 90 2 9\n3 0 1 2\n"
    cloud = io.read(_ply(tmp_path / "a.ply", lines, body, "ascii"))
    np.testing.assert_array_equal(cloud.xyz, PTS)
    np.testing.assert_array_equal(cloud.rgb[:, 0], [10, 40, 70])
    np.testing.assert_array_equal(cloud.intensity, [0.5, 1, 2])
    assert cloud.extra["label"].dtype == np.int32
    np.testing.assert_array_equal(cloud.extra["label"], [7, 8, 9])


def test_ply_float_colour_in_unit_range(tmp_path):
    rec = np.zeros(
        2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "<f4"), ("green", "<f4"), ("blue", "<f4")]
    )
    rec["red"] = [1.0, 0.5]
    lines = ["element vertex 2", *[f"property float {k}" for k in ("x", "y", "z", "red", "green", "blue")]]
    cloud = io.read(_ply(tmp_path / "f.ply", lines, rec.tobytes()))
    np.testing.assert_array_equal(cloud.rgb[:, 0], [255, 128])


def test_ply_bool_property_is_one_byte(tmp_path):
    rec = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("flag", "u1")])
    rec["flag"] = [1, 0, 1]
    lines = ["element vertex 3", *[f"property float {k}" for k in "xyz"], "property bool flag"]
    cloud = io.read(_ply(tmp_path / "b.ply", lines, rec.tobytes()))
    assert cloud.extra["flag"].tolist() == [True, False, True]


@pytest.mark.parametrize(
    ("text", "rgb", "extra"),
    [
        (b"1.5 -2.25 3\n4 5 6.125\n7 8.5 9\n", None, {}),
        (b"x,y,z\r\n1.5,-2.25,3\r\n4,5,6.125\r\n7,8.5,9\r\n", None, {}),
        (b'"x" "y" "z"\n1.5 -2.25 3\n4 5 6.125\n\n7 8.5 9', None, {}),
        (
            b"X\tY\tZ\tRed\tGreen\tBlue\n1.5\t-2.25\t3\t1\t2\t3\n4\t5\t6.125\t4\t5\t6\n7\t8.5\t9\t7\t8\t9\n",
            [1, 4, 7],
            {},
        ),
        (
            b"//X,Y,Z,R,G,B,Scalar\n1.5,-2.25,3,1,2,3,0.5\n4,5,6.125,4,5,6,1\n7,8.5,9,7,8,9,2\n",
            [1, 4, 7],
            {"Scalar": [0.5, 1, 2]},
        ),
        (b"# scan export\n1.5 -2.25 3 10 20 30\n4 5 6.125 40 50 60\n# note\n7 8.5 9 70 80 90\n", [10, 40, 70], {}),
        (b"1.5 -2.25 3 257 0 0 5\n4 5 6.125 514 0 0 6\n7 8.5 9 65535 0 0 7\n", [1, 2, 255], {"col7": [5, 6, 7]}),
        (b"1.5 -2.25 3 0.1\n4 5 6.125 0.2\n7 8.5 9 0.3\n", None, {"col4": [0.1, 0.2, 0.3]}),
        (b"1.5 -2.25 3 0.5 0.1 0.9\n4 5 6.125 0 0 0\n7 8.5 9 1 1 1\n", None, {"col4": [0.5, 0, 1]}),
    ],
)
def test_xyz_layouts(tmp_path, text, rgb, extra):
    path = tmp_path / "pts.txt"
    path.write_bytes(text)
    cloud = io.read(path)
    np.testing.assert_array_equal(cloud.xyz, PTS)
    if rgb is None:
        assert cloud.rgb is None
    else:
        np.testing.assert_array_equal(cloud.rgb[:, 0], rgb)
    for key, values in extra.items():
        np.testing.assert_allclose(cloud.extra[key], values)
    assert io.read_header(path).point_count >= 3


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (b"1 2 3\n4 5\n6 7 8\n", "line 2 has 2 values, expected 3"),
        (b"1 2\n3 4\n", "need at least x y z"),
        (b"x y z\n", "no points"),
        (b"a b c\n1 2 3\n", "no 'x' column"),
        (b"x y z\n1 2 3\n4 5 six\n", "line 3 is not numeric"),
        (b"x y z\n1 2 3 4\n", "header row names 3 columns but line 2 has 4"),
    ],
)
def test_xyz_errors(tmp_path, text, match):
    path = tmp_path / "bad.xyz"
    path.write_bytes(text)
    with pytest.raises(CloudReadError, match=match):
        io.read(path)


def test_xyz_spans_many_blocks(tmp_path, monkeypatch):
    from treeskel.io import _text

    monkeypatch.setattr(_text, "BLOCK_BYTES", 100)  # many block boundaries, some inside a line
    rng = np.random.default_rng(0)
    pts = np.round(rng.uniform(-1000, 1000, (500, 3)), 3)
    path = tmp_path / "many.xyz"
    np.savetxt(path, pts, fmt="%.3f", header="x y z", comments="")
    np.testing.assert_array_equal(io.read(path).xyz, pts)


@pytest.mark.parametrize(("units", "factor"), [("mm", 0.001), ("cm", 0.01), ("m", 1.0)])
def test_units_scale_to_metres(tmp_path, units, factor):
    path = tmp_path / "u.ply"
    io.write(Cloud(PTS * 1000), path)
    cloud = io.read(path, units=units)
    np.testing.assert_allclose(cloud.xyz, PTS * 1000 * factor)
    assert cloud.source.units == units


def test_las_header_facts_and_bounds(tmp_path):
    path = tmp_path / "h.las"
    cloud = Cloud(PTS + [512000.0, 5400000.0, 0.0], rgb=np.full((3, 3), 9, np.uint8))
    io.write(cloud, path, fields={"label": np.array([1, 2, 3], np.int32)})
    head = io.read_header(path)
    assert head.format == "las" and head.point_count == 3
    assert head.facts["version"] == "1.4" and head.facts["point_format"] == 7
    assert head.facts["extra_dimensions"] == ["label"]
    np.testing.assert_allclose(head.bounds[0], cloud.xyz.min(axis=0), atol=1e-4)
    back = io.read(path)
    for key in ("scales", "offsets", "point_format", "version", "fields", "point_count"):
        assert key in back.source.header


def test_point_order_is_preserved(tmp_path):
    rng = np.random.default_rng(5)
    cloud = Cloud(rng.normal(size=(2000, 3)))
    order = np.arange(2000, dtype=np.int32)
    for name in ("o.ply", "o.laz"):
        io.write(cloud, tmp_path / name, fields={"order": order})
        back = io.read(tmp_path / name)
        np.testing.assert_array_equal(back.extra["order"], order)
        assert np.abs(back.xyz - cloud.xyz).max() < 1e-4


def test_detect_format_by_content(tmp_path):
    io.write(Cloud(PTS), tmp_path / "a.laz")
    (tmp_path / "noext").write_bytes((tmp_path / "a.laz").read_bytes())
    assert io.detect_format(tmp_path / "noext") == "laz"
    assert len(io.read(tmp_path / "noext")) == 3
    # A LAS extension on LAZ content is the same family: accepted.
    (tmp_path / "a.las").write_bytes((tmp_path / "a.laz").read_bytes())
    assert io.read(tmp_path / "a.las").source.format == "laz"


def test_ply_uniform_triangles_before_vertices(tmp_path):
    faces = np.zeros(1000, dtype=[("k", "u1"), ("v", "<i4", (3,)), ("flag", "u1")])
    faces["k"] = 3
    lines = ["element face 1000", "property list uchar int vertex_indices", "property uchar flag", "element vertex 3"]
    lines += [f"property double {k}" for k in "xyz"]
    cloud = io.read(_ply(tmp_path / "tri.ply", lines, faces.tobytes() + PTS.astype("<f8").tobytes()))
    np.testing.assert_array_equal(cloud.xyz, PTS)


def test_text_without_line_breaks_is_refused(tmp_path, monkeypatch):
    from treeskel.io import _text

    monkeypatch.setattr(_text, "MAX_LINE_BYTES", 1000)
    monkeypatch.setattr(_text, "BLOCK_BYTES", 500)
    path = tmp_path / "one_line.xyz"
    path.write_bytes(b"1 2 3\n" + b"4 " * 5000)
    with pytest.raises(CloudReadError, match="longer than 1,000 bytes"):
        io.read(path)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 200),
    sep=st.sampled_from([" ", "\t", ",", ", ", ";", "  "]),
    header=st.sampled_from([None, "x{s}y{s}z", '"X"{s}"Y"{s}"Z"', "//X{s}Y{s}Z"]),
    newline=st.sampled_from(["\n", "\r\n"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_xyz_text_property(n, sep, header, newline, seed):
    import tempfile
    from pathlib import Path

    pts = np.random.default_rng(seed).uniform(-6e5, 6e6, (n, 3))
    lines = ([header.format(s=sep)] if header else []) + [sep.join(repr(float(v)) for v in row) for row in pts]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "p.txt"
        path.write_text(newline.join(lines) + newline, newline="")
        np.testing.assert_array_equal(io.read(path).xyz, pts)


@pytest.mark.parametrize("eight_bit", [True, False])
def test_las_colour_width_is_decided_by_the_values(tmp_path, eight_bit):
    import laspy

    n = 600_000  # several read chunks, the first one without any bright value
    header = laspy.LasHeader(point_format=3, version="1.2")
    las = laspy.LasData(header)
    las.x = las.y = las.z = np.zeros(n)
    red = np.zeros(n, np.uint16)
    red[-1] = 255 if eight_bit else 65535
    red[-2] = 100 if eight_bit else 100 * 257
    las.red, las.green, las.blue = red, red, np.zeros(n, np.uint16)
    las.write(tmp_path / "c.las")
    cloud = io.read(tmp_path / "c.las")
    assert cloud.rgb[-1].tolist() == [255, 255, 0]
    assert cloud.rgb[-2].tolist() == [100, 100, 0]
    assert not cloud.rgb[:-2].any()
