"""Hostile and broken inputs made here: every one must end in CloudReadError with a readable line."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from treeskel import io
from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError


def _cloud(n: int = 100, seed: int = 0, rgb: bool = True) -> Cloud:
    rng = np.random.default_rng(seed)
    colour = rng.integers(0, 256, (n, 3), dtype=np.uint8) if rgb else None
    return Cloud(rng.uniform(-5, 5, (n, 3)) + [500000, 5400000, 200], rgb=colour)


def _fails(path, match: str, **kw) -> str:
    with pytest.raises(CloudReadError, match=match) as info:
        io.read(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 300
    return msg


@pytest.mark.parametrize("suffix", [".ply", ".las", ".laz", ".xyz", ".txt", ""])
def test_empty_file(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    _fails(path, "empty file")
    with pytest.raises(CloudReadError):
        io.read_header(path)


def test_missing_file_and_directory(tmp_path):
    _fails(tmp_path / "nope.ply", "no such file")
    _fails(tmp_path, "not a regular file")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "no end_header"),
        (b"ply\nformat ascii 1.0\nend_header\n", "no points"),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
            "no points",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
            "claims 2 vertices",
        ),
        (
            b"ply\nformat binary_big_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
            "claims 99,999,999,999 vertices",
        ),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty quux z\nend_header\n"
            + bytes(12),
            "unknown PLY type 'quux'",
        ),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n", "no 'z'"),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\nproperty float z\nend_header\n"
            + bytes(20),
            "list property",
        ),
        (b"ply\nformat xml 1.0\nelement vertex 1\nend_header\n", "unknown PLY format"),
        (b"ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", "bad PLY element"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 x\n",
            "not numeric",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1.000 2.000 3.000\n4.000 5.000 6.000\n",
            "truncated",
        ),
    ],
)
def test_broken_ply(tmp_path, text, match):
    path = tmp_path / "broken.ply"
    path.write_bytes(text)
    _fails(path, match)


def test_truncated_binary_ply_is_refused_by_the_header_check(tmp_path):
    path = tmp_path / "t.ply"
    io.write(_cloud(), path)
    data = path.read_bytes()
    path.write_bytes(data[:-10])
    with pytest.raises(CloudReadError, match="only"):
        io.read_header(path)
    _fails(path, "claims 100 vertices")


def _las_bytes(tmp_path, n=100, suffix=".las") -> bytes:
    path = tmp_path / f"src{suffix}"
    io.write(_cloud(n), path, fields={"label": np.arange(n, dtype=np.int32)})
    return path.read_bytes()


def test_las_header_count_beyond_file_size(tmp_path):
    data = bytearray(_las_bytes(tmp_path))
    struct.pack_into("<Q", data, 247, 10**12)  # LAS 1.4 point count
    path = tmp_path / "lie.las"
    path.write_bytes(bytes(data))
    with pytest.raises(CloudReadError, match="claims 1,000,000,000,000 points"):
        io.read_header(path)
    _fails(path, "claims")


def test_truncated_las_body(tmp_path):
    path = tmp_path / "cut.las"
    path.write_bytes(_las_bytes(tmp_path)[:-7])
    _fails(path, "bytes of point data follow")


def test_las_header_only_and_short(tmp_path):
    data = _las_bytes(tmp_path)
    (tmp_path / "short.las").write_bytes(data[:100])
    _fails(tmp_path / "short.las", "too short")
    offset = struct.unpack_from("<I", data, 96)[0]
    (tmp_path / "head.las").write_bytes(data[:offset])
    _fails(tmp_path / "head.las", "claims 100 points")


def test_garbage_vlr_count_is_repaired_not_hung(tmp_path):
    data = bytearray(_las_bytes(tmp_path))
    struct.pack_into("<I", data, 100, 0xFFFFFFF0)
    path = tmp_path / "vlrs.las"
    path.write_bytes(bytes(data))
    cloud = io.read(path)
    assert len(cloud) == 100
    np.testing.assert_array_equal(cloud.extra["label"], np.arange(100))
    assert "VLRs" in cloud.source.header["repaired"][0]


def test_garbage_evlr_count_is_repaired(tmp_path):
    data = bytearray(_las_bytes(tmp_path))
    struct.pack_into("<QI", data, 235, len(data) - 30, 0xFFFFFFF0)  # EVLR start near the end, huge count
    path = tmp_path / "evlrs.las"
    path.write_bytes(bytes(data))
    assert len(io.read(path)) == 100


@pytest.mark.parametrize("where", ["middle", "truncate", "chunk_table"])
def test_corrupt_laz_is_a_read_error(tmp_path, where):
    data = bytearray(_las_bytes(tmp_path, n=60000, suffix=".laz"))
    rng = np.random.default_rng(3)
    if where == "middle":
        data[len(data) // 2 : len(data) // 2 + 300] = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
    elif where == "truncate":
        del data[len(data) // 2 :]
    else:
        offset = struct.unpack_from("<I", data, 96)[0]
        data[offset : offset + 8] = b"\x00" * 8  # chunk table pointer
    path = tmp_path / f"{where}.laz"
    path.write_bytes(bytes(data))
    if where == "middle":
        # LAZ has no checksums: damage inside a chunk may decode to wrong values. The reader must
        # still either fail cleanly or return exactly the declared number of points.
        try:
            assert len(io.read(path)) == 60000
        except CloudReadError as err:
            assert "\n" not in str(err)
        return
    _fails(path, "corrupt|truncated|chunk table")


def test_laz_claiming_absurd_point_count(tmp_path):
    data = bytearray(_las_bytes(tmp_path, suffix=".laz"))
    struct.pack_into("<Q", data, 247, 2**40)
    path = tmp_path / "absurd.laz"
    path.write_bytes(bytes(data))
    _fails(path, "compressed bytes")


def test_wrong_extension(tmp_path):
    las = tmp_path / "really_las.ply"
    las.write_bytes(_las_bytes(tmp_path))
    _fails(las, "extension says PLY but the content is LAS")
    assert len(io.read(las, format="las")) == 100
    ply = tmp_path / "really_ply.laz"
    io.write(_cloud(), tmp_path / "x.ply")
    ply.write_bytes((tmp_path / "x.ply").read_bytes())
    _fails(ply, "extension says LAZ but the content is PLY")
    _fails(ply, "not a LAS/LAZ file", format="laz")
    text = tmp_path / "points.las"
    text.write_text("1 2 3\n4 5 6\n")
    _fails(text, "content is XYZ")


def test_unknown_format(tmp_path):
    path = tmp_path / "blob.bin"
    path.write_bytes(bytes(range(256)) * 4)
    _fails(path, "unknown format")
    _fails(path, "unknown format 'e57'", format="e57")
    (tmp_path / "b.xyz").write_bytes(b"\x00\x01" * 100)
    _fails(tmp_path / "b.xyz", "unknown format")


@pytest.mark.parametrize("suffix", [".ply", ".xyz"])
def test_nan_and_inf_coordinates_are_counted(tmp_path, suffix):
    xyz = np.zeros((10, 3))
    xyz[2, 1] = np.nan
    xyz[5, 0] = np.inf
    xyz[5, 2] = np.nan
    path = tmp_path / f"nan{suffix}"
    if suffix == ".ply":
        io.write(Cloud(xyz), path)
    else:
        np.savetxt(path, xyz)
    _fails(path, "2 of 10 points have NaN or infinite coordinates")


def test_point_limits(tmp_path):
    path = tmp_path / "c.ply"
    io.write(_cloud(100), path)
    _fails(path, "more than the limit of 50", max_points=50)
    _fails(path, "fewer than the 1000 required", min_points=1000)
    assert len(io.read(path, max_points=100, min_points=100)) == 100
    las = tmp_path / "c.laz"
    io.write(_cloud(100), las)
    _fails(las, "more than the limit", max_points=99)
    xyz = tmp_path / "c.xyz"
    np.savetxt(xyz, np.zeros((100, 3)))
    _fails(xyz, "more than the limit", max_points=99)


def test_max_points_is_checked_before_reading_the_body(tmp_path):
    # A huge binary PLY would take seconds to read; refusing it must not touch the vertices.
    path = tmp_path / "big.ply"
    header = b"ply\nformat binary_little_endian 1.0\nelement vertex 2000000\nproperty double x\nproperty double y\nproperty double z\nend_header\n"
    with open(path, "wb") as f:
        f.write(header)
        f.truncate(len(header) + 2_000_000 * 24)  # sparse file: no data written
    _fails(path, "more than the limit of 1,000", max_points=1000)


def test_bad_arguments(tmp_path):
    path = tmp_path / "c.ply"
    io.write(_cloud(10), path)
    _fails(path, "unknown units", units="inch")
    _fails(path, "invalid point limits", max_points=0)


# --- fuzz: random damage to valid files never escapes as anything but CloudReadError -----------

_SEEDS: dict[str, bytes] = {}


def _seed_files(tmp_dir) -> dict[str, bytes]:
    if not _SEEDS:
        cloud = _cloud(40)
        fields = {"label": np.arange(40, dtype=np.int32)}
        for name, kw in [
            ("a.ply", {}),
            ("b.ply", {"encoding": "ascii"}),
            ("c.ply", {"encoding": "binary_big_endian"}),
            ("d.las", {}),
            ("e.laz", {}),
        ]:
            io.write(cloud, tmp_dir / name, fields=fields, **kw)
            _SEEDS[name] = (tmp_dir / name).read_bytes()
        np.savetxt(tmp_dir / "f.xyz", cloud.xyz, header="x y z", comments="")
        _SEEDS["f.xyz"] = (tmp_dir / "f.xyz").read_bytes()
    return _SEEDS


@pytest.mark.timeout(120)
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    name=st.sampled_from(["a.ply", "b.ply", "c.ply", "d.las", "e.laz", "f.xyz"]),
    edits=st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), min_size=1, max_size=8),
    cut=st.one_of(st.none(), st.integers(0, 3000)),
)
def test_damaged_files_fail_cleanly(tmp_path_factory, name, edits, cut):
    tmp = tmp_path_factory.mktemp("fuzz", numbered=True)
    data = bytearray(_seed_files(tmp_path_factory.getbasetemp())[name])
    for pos, value in edits:
        if pos < len(data):
            data[pos] = value
    if cut is not None:
        del data[cut:]
    path = tmp / name
    path.write_bytes(bytes(data))
    for call in (io.read_header, io.read):
        try:
            call(path)
        except CloudReadError as err:
            assert "\n" not in str(err)
