"""LAS and LAZ (1.0-1.4, point formats 0-10, COPC) through laspy with the lazrs backend.

laspy trusts the header: a garbage VLR count makes it loop for hours and a point count larger than
the file makes it allocate what the header says. So the header and the VLR/EVLR chains are first read
and walked here with ``struct`` against the file size; laspy only sees a file whose counts have been
checked (VLR and EVLR counts that do not fit are repaired to the records that do). Points are then
read in chunks into preallocated arrays so a read costs about the memory of the result.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from treeskel.cloud import Cloud
>>> path = os.path.join(tempfile.mkdtemp(), "a.las")
>>> write_las(Cloud(np.array([[500000.0, 5e6, 10.0], [500001.25, 5e6, 11.0]])), path)
>>> read_las(path).xyz[1].tolist()
[500001.25, 5000000.0, 11.0]
"""

from __future__ import annotations

import os

import laspy
import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError, CloudWriteError
from treeskel.io._base import (
    CHUNK_POINTS,
    DEFAULT_MAX_POINTS,
    HeaderInfo,
    check_count,
    display_name,
    file_size,
    finish_cloud,
)
from treeskel.io.las_header import BACKENDS, COLOUR_FORMATS, open_reader, scan


def read_las_header(path: str) -> HeaderInfo:
    """Header facts of a LAS/LAZ file, validated against the file size (no points are read)."""
    name, size = display_name(path), file_size(path)
    facts, patched = scan(path, name, size)
    with open_reader(path, patched) as reader:
        h = reader.header
        fields = tuple(h.point_format.dimension_names)
        facts["extra_dimensions"] = list(h.point_format.extra_dimension_names)
        if h.point_count != facts["point_count"]:
            raise CloudReadError(f"{name}: inconsistent point counts in the LAS header")
    lo, hi = facts.pop("bounds")
    fmt = "laz" if facts["compressed"] else "las"
    return HeaderInfo(fmt, os.fspath(path), size, facts["point_count"], fields, (tuple(lo), tuple(hi)), facts)


def _scale_xyz(arr: np.ndarray, scales, offsets, out: np.ndarray) -> None:
    """out = X * scale + offset for the three axes in one pass.

    X, Y, Z are the first three int32 of every LAS record, so a strided (m, 3) view of the records
    feeds one ufunc call instead of three strided column writes.
    """
    if arr.flags.c_contiguous and arr.dtype.fields["X"][1] == 0 and arr.dtype.fields["Z"][1] == 8:
        ints = np.ndarray((len(arr), 3), dtype="<i4", buffer=arr, strides=(arr.strides[0], 4))
        np.multiply(ints, np.asarray(scales), out=out)
        out += np.asarray(offsets)
        return
    for axis, dim in enumerate("XYZ"):
        np.multiply(arr[dim], scales[axis], out=out[:, axis])
        out[:, axis] += offsets[axis]


def read_las(path: str, *, units: str = "m", max_points: int = DEFAULT_MAX_POINTS, min_points: int = 1) -> Cloud:
    """Read a LAS/LAZ file (see :func:`treeskel.io.read`)."""
    name = display_name(path)
    info = read_las_header(path)
    facts = dict(info.facts)
    n = info.point_count
    check_count(name, n, min_points=min_points, max_points=max_points)
    _, patched = scan(path, name, info.file_size)
    xyz = np.empty((n, 3), dtype=np.float64)
    has_rgb = facts["point_format"] in COLOUR_FORMATS
    # 16-bit colour is converted chunk by chunk both ways (v/257 and v as is); the "as is" copy is
    # dropped as soon as a value above 255 shows the file really uses 16 bits (see colour_to_uint8).
    rgb_scaled = np.empty((n, 3), dtype=np.uint8) if has_rgb else None
    rgb_raw = np.empty((n, 3), dtype=np.uint8) if has_rgb else None
    rgb_max = 0
    classification = np.empty(n, dtype=np.uint8)
    intensity = np.empty(n, dtype=np.float32)
    extra: dict[str, np.ndarray] = {}
    skipped = []
    with open_reader(path, patched) as reader:
        scales, offsets = reader.header.scales, reader.header.offsets
        names = list(reader.header.point_format.extra_dimension_names)
        got = 0
        for points in reader.chunk_iterator(CHUNK_POINTS):
            m = len(points)
            if got + m > n:
                raise CloudReadError(f"{name}: more points than the header's {n:,}")
            arr = points.array
            sl = slice(got, got + m)
            _scale_xyz(arr, scales, offsets, xyz[sl])
            intensity[sl] = arr["intensity"]
            classification[sl] = points.classification
            if has_rgb:
                for axis, dim in enumerate(("red", "green", "blue")):
                    channel = arr[dim]
                    rgb_max = max(rgb_max, int(channel.max()) if m else 0)
                    rgb_scaled[sl, axis] = (channel.astype(np.uint32) + 128) // 257
                    if rgb_max <= 255:
                        rgb_raw[sl, axis] = channel
                if rgb_max > 255:
                    rgb_raw = None
            for key in names:
                values = np.asarray(points[key])
                if values.ndim != 1:
                    if key not in skipped:
                        skipped.append(key)
                    continue
                if key not in extra:
                    extra[key] = np.empty(n, dtype=values.dtype)
                extra[key][sl] = values
            got += m
    if got != n:
        raise CloudReadError(f"{name}: truncated: header claims {n:,} points, {got:,} could be read")
    rgb = None
    if has_rgb:
        if rgb_max == 0:
            facts["rgb_ignored"] = "all zero"
        else:
            rgb = rgb_raw if rgb_max <= 255 else rgb_scaled
        del rgb_raw, rgb_scaled
    if not intensity.any():
        intensity = None
    # Classification is kept (as an extra field) only when a file actually classifies its points.
    if classification.any() and "classification" not in extra:
        extra = {"classification": classification, **extra}
    del classification
    if skipped:
        facts["skipped_extra_dimensions"] = skipped
    facts["format"] = info.format
    facts["fields"] = list(info.fields)
    facts["bounds"] = [list(info.bounds[0]), list(info.bounds[1])] if info.bounds else None
    return finish_cloud(
        name, xyz, rgb=rgb, intensity=intensity, extra=extra, fmt=info.format, path=os.fspath(path),
        units=units, header=facts, min_points=min_points,
    )  # fmt: skip


def choose_scales(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (whole metres at the centre) and scales (0.1 mm, coarser only for > 200 km extents).

    A 0.1 mm scale keeps every coordinate within 0.05 mm of its float64 value; int32 records then
    reach 214 km either side of the offset.
    """
    if len(xyz) == 0:
        return np.zeros(3), np.full(3, 1e-4)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    offsets = np.round((lo + hi) / 2.0)
    half = np.maximum(hi - offsets, offsets - lo)
    scales = np.full(3, 1e-4)
    while np.any(half / scales > 2**31 - 16):
        scales = np.where(half / scales > 2**31 - 16, scales * 10, scales)
    return offsets, scales


# Standard dimensions an extra field of the same name is stored in (when its values fit losslessly).
STANDARD_TARGETS = {
    "classification": np.uint8, "user_data": np.uint8, "scan_angle": np.int16,
    "point_source_id": np.uint16, "gps_time": np.float64,
}  # fmt: skip


def _fits(values: np.ndarray, dtype) -> bool:
    if np.dtype(dtype).kind == "f":
        return values.dtype.kind in "iuf"
    if values.dtype.kind not in "iu" and not (values.dtype.kind == "f" and np.all(values == np.rint(values))):
        return False
    info = np.iinfo(dtype)
    return len(values) == 0 or (info.min <= values.min() and values.max() <= info.max)


def _plan_fields(merged: dict[str, np.ndarray], pf: int, n: int) -> tuple[dict, dict]:
    """Split fields into standard LAS dimensions and extra bytes.

    A field named like a standard dimension (``classification``, ``gps_time``... e.g. from a PDAL
    PLY) goes into that dimension when its values fit; otherwise, and for bit-field names such as
    ``return_number``, it is kept as extra bytes named ``<name>_extra``. Names are cut to LAS's 32 bytes.
    """
    from treeskel.io.ply import writable_field

    taken = {d.lower() for d in laspy.PointFormat(pf).dimension_names} | {"x", "y", "z"}
    standard: dict[str, np.ndarray] = {}
    extras: dict[str, np.ndarray] = {}
    for key, raw in merged.items():
        values = writable_field(key, raw, n, {"x", "y", "z", "red", "green", "blue", "intensity"})
        low = key.lower()
        if low in STANDARD_TARGETS and low not in standard and _fits(values, STANDARD_TARGETS[low]):
            standard[low] = values.astype(STANDARD_TARGETS[low])
            continue
        name = key if low not in taken else f"{key}_extra"
        name = name.encode()[:32].decode("utf-8", "ignore")
        while name.lower() in taken or name in extras:
            name = name[:30] + f"_{len(extras) % 10}"
        extras[name] = values
    return standard, extras


def write_las(
    cloud: Cloud, path: str, *, fields: dict[str, np.ndarray] | None = None, compress: bool | None = None
) -> None:
    """Write LAS 1.4 (point format 7 with colour, 6 without); LAZ when ``compress`` or the name ends in .laz.

    Extra fields become LAS extra bytes (``classification``, ``gps_time``, ``user_data``,
    ``scan_angle`` and ``point_source_id`` go into the standard dimensions when they fit); intensity
    is rounded and clipped to the 16-bit LAS range; colour is stored 16-bit (``v * 257``).
    """
    n = len(cloud)
    if compress is None:
        compress = os.fspath(path).lower().endswith(".laz")
    if n and not np.isfinite(cloud.xyz).all():
        raise CloudWriteError("cannot write NaN or infinite coordinates to LAS")
    pf = 7 if cloud.rgb is not None else 6
    standard, extras = _plan_fields({**cloud.extra, **(fields or {})}, pf, n)
    header = laspy.LasHeader(point_format=pf, version="1.4")
    header.generating_software = "treeskel"
    offsets, scales = choose_scales(cloud.xyz)
    header.offsets, header.scales = offsets, scales
    for k, v in extras.items():
        header.add_extra_dim(laspy.ExtraBytesParams(name=k, type=v.dtype))
    try:
        with laspy.open(path, mode="w", header=header, do_compress=compress, laz_backend=BACKENDS) as writer:
            for start in range(0, max(n, 1), CHUNK_POINTS):
                sl = slice(start, min(n, start + CHUNK_POINTS))
                m = sl.stop - sl.start
                if m <= 0:
                    break
                rec = laspy.ScaleAwarePointRecord.zeros(m, header=header)
                for axis, dim in enumerate("XYZ"):
                    rec.array[dim] = np.rint((cloud.xyz[sl, axis] - offsets[axis]) / scales[axis]).astype(np.int32)
                if cloud.rgb is not None:
                    for axis, dim in enumerate(("red", "green", "blue")):
                        rec.array[dim] = cloud.rgb[sl, axis].astype(np.uint16) * 257
                if cloud.intensity is not None:
                    rec.array["intensity"] = np.clip(np.rint(np.nan_to_num(cloud.intensity[sl])), 0, 65535)
                for k, v in {**standard, **extras}.items():
                    rec.array[k] = v[sl]
                writer.write_points(rec)
    except OSError as err:
        raise CloudWriteError(f"cannot write {path}: {err.strerror or err}") from None
