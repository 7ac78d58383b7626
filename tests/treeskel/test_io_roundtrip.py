"""Property tests: what the writers write, the reader reads back (PLY binary/ascii, LAS, LAZ)."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from treeskel import io
from treeskel.cloud import Cloud
from treeskel.errors import CloudWriteError

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def clouds(draw, *, integral_intensity: bool = False) -> tuple[Cloud, dict[str, np.ndarray]]:
    n = draw(st.integers(1, 300))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # Scene offsets from local (0) to UTM-sized (x ~ 5e5, y ~ 5e6), extents from mm to 100 m.
    offset = np.array([draw(st.sampled_from([0.0, -1234.5, 512345.678])), draw(st.sampled_from([0.0, 5412345.9])), 0.0])
    extent = draw(st.sampled_from([0.01, 1.0, 30.0, 100.0]))
    xyz = offset + rng.uniform(-extent, extent, size=(n, 3))
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8) if draw(st.booleans()) else None
    intensity = None
    if draw(st.booleans()):
        values = rng.integers(0, 65536, n) if integral_intensity else rng.uniform(0, 1000, n)
        intensity = values.astype(np.float32)
    fields = {}
    if draw(st.booleans()):
        fields["label"] = rng.integers(-1, 40, n).astype(draw(st.sampled_from([np.int32, np.int64, np.uint8])))
    if draw(st.booleans()):
        fields["score"] = rng.normal(size=n).astype(draw(st.sampled_from([np.float32, np.float64])))
    return Cloud(xyz, rgb=rgb, intensity=intensity), fields


def _roundtrip(cloud: Cloud, fields: dict, suffix: str, **kw) -> Cloud:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "cloud" + suffix)
        io.write(cloud, path, fields=fields, **kw)
        assert io.read_header(path).point_count == len(cloud)
        return io.read(path)


def _check_fields(back: Cloud, fields: dict) -> None:
    assert set(back.extra) == set(fields)
    for key, values in fields.items():
        np.testing.assert_array_equal(back.extra[key], values)


@SETTINGS
@given(clouds(), st.sampled_from(["binary_little_endian", "binary_big_endian", "ascii"]))
def test_ply_roundtrip_is_exact(data, encoding):
    cloud, fields = data
    back = _roundtrip(cloud, fields, ".ply", encoding=encoding)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    assert back.source.header["encoding"] == encoding
    if cloud.rgb is None:
        assert back.rgb is None
    else:
        np.testing.assert_array_equal(back.rgb, cloud.rgb)
    if cloud.intensity is None:
        assert back.intensity is None
    else:
        np.testing.assert_array_equal(back.intensity, cloud.intensity)
    _check_fields(back, fields)


@SETTINGS
@given(clouds(integral_intensity=True), st.sampled_from([".las", ".laz"]))
def test_las_roundtrip_within_a_tenth_of_a_millimetre(data, suffix):
    cloud, fields = data
    back = _roundtrip(cloud, fields, suffix)
    assert back.source.format == suffix[1:]
    assert np.abs(back.xyz - cloud.xyz).max() < 1e-4
    # LAS always stores colour and intensity; all-zero means "none recorded".
    if cloud.rgb is None or not cloud.rgb.any():
        assert back.rgb is None
    else:
        np.testing.assert_array_equal(back.rgb, cloud.rgb)
    if cloud.intensity is None or not cloud.intensity.any():
        assert back.intensity is None
    else:
        np.testing.assert_array_equal(back.intensity, cloud.intensity)
    _check_fields(back, fields)


def test_las_keeps_float_extra_fields_and_clips_intensity(tmp_path):
    cloud = Cloud(np.zeros((3, 3)) + [500000.0, 5e6, 100.0], intensity=np.array([-5, 1.6, 70000], dtype=np.float32))
    path = tmp_path / "a.las"
    io.write(cloud, path, fields={"height": np.array([0.5, 1.25, 2.0])})
    back = io.read(path)
    np.testing.assert_array_equal(back.intensity, [0, 2, 65535])
    np.testing.assert_array_equal(back.extra["height"], [0.5, 1.25, 2.0])
    assert back.source.header["point_format"] == 6


def test_las_colour_is_16_bit_scaled(tmp_path):
    import laspy

    cloud = Cloud(np.zeros((2, 3)), rgb=np.array([[255, 1, 0], [128, 64, 32]], dtype=np.uint8))
    io.write(cloud, tmp_path / "c.las")
    las = laspy.read(tmp_path / "c.las")
    assert las.header.point_format.id == 7
    np.testing.assert_array_equal(las.red, [65535, 128 * 257])


def test_write_refuses_bad_fields(tmp_path):
    cloud = Cloud(np.zeros((3, 3)))
    with pytest.raises(CloudWriteError, match="shape"):
        io.write(cloud, tmp_path / "a.ply", fields={"label": np.zeros(2)})
    with pytest.raises(CloudWriteError, match="clashes"):
        io.write(cloud, tmp_path / "a.las", fields={"X": np.zeros(3, np.uint8)})
    with pytest.raises(CloudWriteError, match="clashes"):
        io.write(cloud, tmp_path / "a.ply", fields={"red": np.zeros(3, np.uint8)})
    with pytest.raises(CloudWriteError, match="type"):
        io.write(cloud, tmp_path / "a.ply", fields={"name": np.array(["a", "b", "c"])})
    with pytest.raises(CloudWriteError, match="format"):
        io.write(cloud, tmp_path / "a.obj")
    with pytest.raises(CloudWriteError, match="cannot write"):
        io.write(cloud, tmp_path / "missing" / "a.ply")


def test_las_writer_widens_scale_for_huge_extents(tmp_path):
    cloud = Cloud(np.array([[0.0, 0.0, 0.0], [1.0e6, 2.0, 3.0]]))
    io.write(cloud, tmp_path / "wide.las")
    back = io.read(tmp_path / "wide.las")
    assert np.abs(back.xyz - cloud.xyz).max() <= 0.5e-3


def test_las_fields_named_like_standard_dimensions(tmp_path):
    # e.g. a PDAL-written PLY carries classification, gps_time and return_number as vertex properties
    n = 4
    extra = {
        "classification": np.array([2, 2, 5, 0], np.uint8),
        "gps_time": np.arange(n) * 1.5,
        "return_number": np.arange(n),
        "Classification": np.full(n, 300),
        "a_very_long_field_name_beyond_the_las_limit": np.ones(n),
    }
    io.write(Cloud(np.zeros((n, 3)), extra=extra), tmp_path / "s.las")
    back = io.read(tmp_path / "s.las")
    np.testing.assert_array_equal(back.extra["classification"], extra["classification"])
    np.testing.assert_array_equal(back.extra["return_number_extra"], np.arange(n))
    np.testing.assert_array_equal(back.extra["Classification_extra"], np.full(n, 300))
    assert "a_very_long_field_name_beyond_th" in back.extra
    assert "gps_time" not in back.extra  # stored in the standard dimension, which the reader does not return
