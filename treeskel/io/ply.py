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

import mmap
import os
import struct
from dataclasses import dataclass, field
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

MAGIC = b"ply"
MAX_HEADER_BYTES = 1 << 20
TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
    # Not in the PLY spec but written by some tools (pyntcloud writes numpy bools as one byte).
    "bool": "u1", "int64": "i8", "uint64": "u8",
}  # fmt: skip
STRUCT_CODES = {
    "i1": "b",
    "u1": "B",
    "i2": "h",
    "u2": "H",
    "i4": "i",
    "u4": "I",
    "i8": "q",
    "u8": "Q",
    "f4": "f",
    "f8": "d",
}
ENCODINGS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
COLOUR_NAMES = {
    "red": 0, "green": 1, "blue": 2, "r": 0, "g": 1, "b": 2,
    "diffuse_red": 0, "diffuse_green": 1, "diffuse_blue": 2,
}  # fmt: skip
IGNORED_NAMES = {"alpha", "diffuse_alpha", "a"}
INTENSITY_NAMES = {"intensity", "scalar_intensity"}


@dataclass
class Property:
    name: str
    type: str  # PLY type name as written
    list_count: str | None = None  # PLY type of a list's length, None for a scalar

    @property
    def is_list(self) -> bool:
        return self.list_count is not None


@dataclass
class Element:
    name: str
    count: int
    props: list[Property] = field(default_factory=list)


@dataclass
class PlyHeader:
    encoding: str
    version: str
    elements: list[Element]
    body_start: int
    comments: list[str]


def sniff(head: bytes) -> bool:
    return head[:3] == MAGIC and head[3:4] in (b"\n", b"\r", b" ", b"\t")


def _parse_header(path: str, name: str, size: int) -> PlyHeader:
    with open(path, "rb") as f:
        buf = f.read(min(size, MAX_HEADER_BYTES))
    if not sniff(buf[:8]):
        raise CloudReadError(f"{name}: not a PLY file (does not start with 'ply')")
    end = buf.find(b"end_header")
    while end > 0 and buf[end - 1 : end] not in (b"\n", b"\r"):
        end = buf.find(b"end_header", end + 1)
    if end < 0:
        if size > MAX_HEADER_BYTES:
            raise CloudReadError(f"{name}: PLY header longer than {MAX_HEADER_BYTES} bytes")
        raise CloudReadError(f"{name}: PLY header has no end_header line")
    nl = buf.find(b"\n", end)
    body_start = len(buf) if nl < 0 else nl + 1
    text = buf[:end].decode("latin-1").replace("\r", "\n")
    encoding = version = None
    elements: list[Element] = []
    comments: list[str] = []
    for line in text.split("\n")[1:]:
        tokens = line.split()
        if not tokens:
            continue
        kw = tokens[0]
        if kw in ("comment", "obj_info"):
            comments.append(line.strip()[len(kw) :].strip())
        elif kw == "format":
            if len(tokens) < 2 or tokens[1] not in ENCODINGS:
                raise CloudReadError(f"{name}: unknown PLY format line {line.strip()!r}")
            encoding, version = tokens[1], (tokens[2] if len(tokens) > 2 else "1.0")
        elif kw == "element":
            if len(tokens) != 3 or not tokens[2].isdigit():
                raise CloudReadError(f"{name}: bad PLY element line {line.strip()!r}")
            elements.append(Element(tokens[1], int(tokens[2])))
        elif kw == "property":
            if not elements:
                raise CloudReadError(f"{name}: PLY property before any element")
            if len(tokens) == 5 and tokens[1] == "list":
                elements[-1].props.append(Property(tokens[4], tokens[3], tokens[2]))
            elif len(tokens) == 3:
                elements[-1].props.append(Property(tokens[2], tokens[1]))
            else:
                raise CloudReadError(f"{name}: bad PLY property line {line.strip()!r}")
        else:
            raise CloudReadError(f"{name}: unexpected PLY header line {line.strip()[:60]!r}")
    if encoding is None:
        raise CloudReadError(f"{name}: PLY header has no format line")
    return PlyHeader(encoding, version, elements, body_start, comments[:20])


def _dtype(el: Element, endian: str, name: str) -> np.dtype:
    fields = []
    for i, p in enumerate(el.props):
        if p.is_list:
            raise CloudReadError(f"{name}: list property {p.name!r} in element {el.name!r} is not supported")
        if p.type not in TYPES:
            raise CloudReadError(f"{name}: unknown PLY type {p.type!r} of property {p.name!r}")
        fields.append((f"p{i}", endian + TYPES[p.type]))
    return np.dtype(fields)


def _skip_binary_element(path: str, el: Element, offset: int, endian: str, size: int, name: str) -> int:
    """Offset just past an element with list properties, walking its records (bounded by the file size)."""
    for p in el.props:
        for t in (p.type, p.list_count):
            if t is not None and t not in TYPES:
                raise CloudReadError(f"{name}: unknown PLY type {t!r} in element {el.name!r}")
    if el.count > size - offset:
        raise CloudReadError(f"{name}: element {el.name!r} claims {el.count:,} records in {size - offset:,} bytes")
    sizes = [np.dtype(TYPES[p.type]).itemsize for p in el.props]
    counts = [None if p.list_count is None else endian + STRUCT_CODES[TYPES[p.list_count]] for p in el.props]
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        for _ in range(el.count):
            for item, ct in zip(sizes, counts, strict=True):
                if ct is None:
                    offset += item
                    continue
                width = struct.calcsize(ct)
                if offset + width > size:
                    raise CloudReadError(f"{name}: truncated in element {el.name!r}")
                (k,) = struct.unpack_from(ct, mm, offset)
                if k < 0:
                    raise CloudReadError(f"{name}: negative list length in element {el.name!r}")
                offset += width + k * item
            if offset > size:
                raise CloudReadError(f"{name}: truncated in element {el.name!r}")
    return offset


def _vertex(h: PlyHeader, name: str) -> tuple[Element, int]:
    """The vertex element and its index, or the "no points" error."""
    for i, el in enumerate(h.elements):
        if el.name == "vertex":
            if el.count == 0:
                raise CloudReadError(f"{name}: no points")
            return el, i
    raise CloudReadError(f"{name}: no points (the PLY file has no vertex element)")


def _roles(el: Element, name: str) -> tuple[list[int], list[int | None], int | None, dict[str, int]]:
    """Which property index holds x/y/z, r/g/b, intensity and each extra field."""
    lowered = [p.name.lower() for p in el.props]
    xyz = []
    for axis in "xyz":
        if axis not in lowered:
            raise CloudReadError(f"{name}: PLY vertex element has no {axis!r} property")
        xyz.append(lowered.index(axis))
    colour: list[int | None] = [None, None, None]
    intensity = None
    extra: dict[str, int] = {}
    for i, low in enumerate(lowered):
        if i in xyz or low in IGNORED_NAMES:
            continue
        if low in COLOUR_NAMES and colour[COLOUR_NAMES[low]] is None:
            colour[COLOUR_NAMES[low]] = i
        elif low in INTENSITY_NAMES and intensity is None:
            intensity = i
        else:
            key = el.props[i].name
            while key in extra:
                key += "_"
            extra[key] = i
    if any(c is None for c in colour):
        # A lone "r" or "b" is not colour; keep whatever was found as an extra field.
        for c in colour:
            if c is not None:
                extra[el.props[c].name] = c
        colour = [None, None, None]
    return xyz, colour, intensity, extra


def _vertex_offset(path: str, h: PlyHeader, index: int, size: int, name: str) -> int:
    endian = ENCODINGS[h.encoding]
    offset = h.body_start
    for el in h.elements[:index]:
        if el.count == 0:
            continue
        if any(p.is_list for p in el.props):
            offset = _skip_binary_element(path, el, offset, endian, size, name)
        else:
            offset += el.count * _dtype(el, endian, name).itemsize
        if offset > size:
            raise CloudReadError(f"{name}: element {el.name!r} extends past the end of the file")
    return offset


def read_ply_header(path: str) -> HeaderInfo:
    """Header facts of a PLY file; checks the vertex count against the file size."""
    name, size = display_name(path), file_size(path)
    h = _parse_header(path, name, size)
    el, index = _vertex(h, name)
    _roles(el, name)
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
        rec = _dtype(el, ENCODINGS[h.encoding], name).itemsize
        offset = _vertex_offset(path, h, index, size, name)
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
    h = _parse_header(path, name, size)
    el, index = _vertex(h, name)
    n = el.count
    check_count(name, n, min_points=min_points, max_points=max_points)
    xyz_i, colour_i, intensity_i, extra_i = _roles(el, name)
    ascii_mode = h.encoding == "ascii"
    if ascii_mode:
        types = [np.dtype(TYPES.get(p.type, "f8")) for p in el.props]
    else:
        dtype = _dtype(el, ENCODINGS[h.encoding], name)
        types = [dtype[i] for i in range(len(el.props))]
    xyz = np.empty((n, 3), dtype=np.float64)
    has_colour = colour_i[0] is not None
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
    """A field as a PLY/LAS storable array: bool -> uint8, 64-bit ints narrowed when they fit."""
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
