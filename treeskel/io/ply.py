"""PLY point clouds (ASCII, binary little- and big-endian), read and written with numpy only.

Only the ``vertex`` element is read; faces and other elements are skipped by size. Every size the
header claims is checked against the file size before anything is allocated, and binary vertices are
read in blocks so a read costs about the memory of the returned arrays.

Examples
--------
>>> import numpy as np, tempfile, os
>>> from treeskel.cloud import Cloud
>>> path = os.path.join(tempfile.mkdtemp(), "a.ply")
>>> write_ply(Cloud(np.arange(9.0).reshape(3, 3)), path)
>>> read_ply(path).xyz[1].tolist()
[3.0, 4.0, 5.0]
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError, CloudWriteError
from treeskel.io import _text
from treeskel.io._base import (
    CHUNK_POINTS,
    DEFAULT_MAX_POINTS,
    HeaderInfo,
    check_count,
    colour_to_uint8,
    display_name,
    file_size,
    finish_cloud,
    native,
)
from treeskel.io.ply_header import (
    ENCODINGS,
    TYPES,
    parse_header,
    record_dtype,
    roles,
    vertex_element,
    vertex_offset,
)


def read_ply_header(path: str) -> HeaderInfo:
    """Header facts of a PLY file; checks the vertex count against the file size."""
    name, size = display_name(path), file_size(path)
    h = parse_header(path, name, size)
    el, index = vertex_element(h, name)
    roles(el, name)
    facts: dict[str, Any] = {
        "encoding": h.encoding,
        "version": h.version,
        "elements": {e.name: e.count for e in h.elements},
    }
    if h.comments:
        facts["comments"] = h.comments
    if h.encoding == "ascii":
        ncols = len(el.props)
        if any(p.is_list for p in el.props):
            raise CloudReadError(f"{name}: list properties in the vertex element are not supported")
        # Every ASCII value takes at least one digit and one separator.
        if el.count * 2 * ncols > size - h.body_start:
            raise CloudReadError(
                f"{name}: header claims {el.count:,} vertices but the file has only {size - h.body_start:,} bytes of data"
            )
    else:
        rec = record_dtype(el, ENCODINGS[h.encoding], name).itemsize
        offset = vertex_offset(path, h, index, size, name)
        need = el.count * rec
        if offset + need > size:
            raise CloudReadError(
                f"{name}: header claims {el.count:,} vertices ({need:,} bytes) but only {max(size - offset, 0):,} bytes follow"
            )
        facts["vertex_offset"] = offset
        facts["record_bytes"] = rec
    facts["property_types"] = {p.name: p.type for p in el.props}
    return HeaderInfo("ply", os.fspath(path), size, el.count, tuple(p.name for p in el.props), None, facts)


def read_ply(path: str, *, units: str = "m", max_points: int = DEFAULT_MAX_POINTS, min_points: int = 1) -> Cloud:
    """Read the vertices of a PLY file (see :func:`treeskel.io.read`)."""
    name, size = display_name(path), file_size(path)
    info = read_ply_header(path)
    h = parse_header(path, name, size)
    el, index = vertex_element(h, name)
    n = el.count
    check_count(name, n, min_points=min_points, max_points=max_points)
    xyz_i, colour_i, intensity_i, extra_i = roles(el, name)
    ascii_mode = h.encoding == "ascii"
    if ascii_mode:
        types = [np.dtype(TYPES.get(p.type, "f8")) for p in el.props]
    else:
        dtype = record_dtype(el, ENCODINGS[h.encoding], name)
        types = [dtype[i] for i in range(len(el.props))]
    xyz = np.empty((n, 3), dtype=np.float64)
    has_colour = colour_i is not None
    raw_rgb = np.empty((n, 3), dtype=np.result_type(*[types[c] for c in colour_i])) if has_colour else None
    intensity = np.empty(n, dtype=np.float32) if intensity_i is not None else None
    extra = {k: np.empty(n, dtype=native(np.empty(0, types[i])).dtype) for k, i in extra_i.items()}

    def store(start: int, columns) -> None:
        stop = start + len(columns(0))
        for axis, i in enumerate(xyz_i):
            xyz[start:stop, axis] = columns(i)
        if raw_rgb is not None:
            for axis, i in enumerate(colour_i):
                raw_rgb[start:stop, axis] = columns(i)
        if intensity is not None:
            intensity[start:stop] = columns(intensity_i)
        for k, i in extra_i.items():
            extra[k][start:stop] = columns(i)

    with open(path, "rb") as f:
        if ascii_mode:
            f.seek(h.body_start)
            skip = sum(e.count for e in h.elements[:index])
            got = 0
            for block in _text.iter_rows(f, len(el.props), name=name, skip=skip, limit=n):
                store(got, lambda i, b=block: b[:, i])
                got += len(block)
            if got < n:
                raise CloudReadError(f"{name}: truncated: header claims {n:,} vertices, file has {got:,}")
        else:
            f.seek(info.facts["vertex_offset"])
            for start in range(0, n, CHUNK_POINTS):
                m = min(CHUNK_POINTS, n - start)
                rec = np.fromfile(f, dtype=dtype, count=m)
                if len(rec) != m:
                    raise CloudReadError(f"{name}: truncated vertex data")
                store(start, lambda i, r=rec: r[f"p{i}"])
    for k, i in extra_i.items():
        if el.props[i].type == "bool":
            extra[k] = extra[k] != 0
    header = {
        "format": "ply",
        "encoding": h.encoding,
        "version": h.version,
        "point_count": n,
        "fields": [p.name for p in el.props],
        "property_types": {p.name: p.type for p in el.props},
        "elements": {e.name: e.count for e in h.elements},
    }
    return finish_cloud(
        name, xyz, rgb=None if raw_rgb is None else colour_to_uint8(raw_rgb), intensity=intensity,
        extra=extra, fmt="ply", path=os.fspath(path), units=units, header=header, min_points=min_points,
    )  # fmt: skip


WRITE_TYPES = {
    np.dtype("f8"): "double", np.dtype("f4"): "float", np.dtype("i4"): "int", np.dtype("u4"): "uint",
    np.dtype("i2"): "short", np.dtype("u2"): "ushort", np.dtype("i1"): "char", np.dtype("u1"): "uchar",
}  # fmt: skip
RESERVED = {"x", "y", "z", "red", "green", "blue", "intensity"}


def writable_field(key: str, values: np.ndarray, n: int, reserved: set[str]) -> np.ndarray:
    """A field as a PLY/LAS storable array: bool -> uint8, 64-bit ints narrowed when they fit, float16 -> float32."""
    if not key or any(c.isspace() for c in key):
        raise CloudWriteError(f"field name {key!r} must be non-empty without spaces")
    if key.lower() in reserved:
        raise CloudWriteError(f"field name {key!r} clashes with a standard field")
    a = np.asarray(values)
    if a.shape != (n,):
        raise CloudWriteError(f"field {key!r} must have shape ({n},), got {a.shape}")
    if a.dtype == np.bool_:
        return a.astype(np.uint8)
    if a.dtype.kind in "iu" and a.dtype.itemsize == 8:
        lo, hi = (int(a.min()), int(a.max())) if n else (0, 0)
        for t in (np.int32, np.uint32):
            if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max:
                return a.astype(t)
        if max(abs(lo), abs(hi)) < 2**53:
            return a.astype(np.float64)
        raise CloudWriteError(f"field {key!r} has 64-bit integers too large to store")
    if a.dtype.kind not in "iuf":
        raise CloudWriteError(f"field {key!r} has unsupported type {a.dtype}")
    if a.dtype.kind == "f" and a.dtype.itemsize not in (4, 8):  # float16, longdouble
        return a.astype(np.float32 if a.dtype.itemsize < 4 else np.float64)
    return native(a)


def write_ply(
    cloud: Cloud, path: str, *, fields: dict[str, np.ndarray] | None = None, encoding: str = "binary_little_endian"
) -> None:
    """Write a cloud as PLY: x y z double, red green blue uchar, intensity float, then extra fields.

    ``encoding`` is ``"binary_little_endian"`` (default), ``"binary_big_endian"`` or ``"ascii"``.
    """
    if encoding not in ENCODINGS:
        raise CloudWriteError(f"unknown PLY encoding {encoding!r}; use one of {', '.join(ENCODINGS)}")
    n = len(cloud)
    merged = {**cloud.extra, **(fields or {})}
    extras = {k: writable_field(k, v, n, RESERVED) for k, v in merged.items()}
    endian = ENCODINGS[encoding] or "<"
    cols: list[tuple[str, np.dtype]] = [(a, np.dtype("f8")) for a in "xyz"]
    if cloud.rgb is not None:
        cols += [(c, np.dtype("u1")) for c in ("red", "green", "blue")]
    if cloud.intensity is not None:
        cols.append(("intensity", np.dtype("f4")))
    cols += [(k, v.dtype) for k, v in extras.items()]
    header = ["ply", f"format {encoding} 1.0", "comment written by treeskel", f"element vertex {n}"]
    header += [f"property {WRITE_TYPES[t]} {k}" for k, t in cols]
    header.append("end_header")
    dtype = np.dtype([(k, t.newbyteorder(endian) if t.itemsize > 1 else t) for k, t in cols])
    fmt = " ".join("%.17g" if t == np.float64 else "%.9g" if t.kind == "f" else "%d" for _, t in cols)
    try:
        with open(path, "wb") as f:
            f.write(("\n".join(header) + "\n").encode("ascii"))
            for start in range(0, n, CHUNK_POINTS):
                sl = slice(start, min(n, start + CHUNK_POINTS))
                rec = np.empty(sl.stop - sl.start, dtype=dtype)
                for axis, a in enumerate("xyz"):
                    rec[a] = cloud.xyz[sl, axis]
                if cloud.rgb is not None:
                    for axis, c in enumerate(("red", "green", "blue")):
                        rec[c] = cloud.rgb[sl, axis]
                if cloud.intensity is not None:
                    rec["intensity"] = cloud.intensity[sl]
                for k, v in extras.items():
                    rec[k] = v[sl]
                if encoding == "ascii":
                    np.savetxt(f, rec, fmt=fmt)
                else:
                    f.write(rec.tobytes())
    except OSError as err:
        raise CloudWriteError(f"cannot write {path}: {err.strerror or err}") from None
