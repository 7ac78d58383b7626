"""Cheap, safe checks of an uploaded cloud before it is accepted: format, point count, bounds.

The API never parses whole clouds with the library's readers (those run in the workers). It reads
the PLY header text or the LAS public header block, checks that the counts the header declares fit
in the bytes that arrived, and for uncompressed data computes bounds and rejects non-finite
coordinates by scanning the coordinate columns in chunks (never the whole file in memory).

Every rejection is a :class:`~service.problems.Problem`: 415 for a file that is no PLY or LAS/LAZ,
422 for a broken one (truncated, counts beyond the file, zero points, NaN), 413 for too many points.

Examples
--------
>>> import io, tempfile, numpy as np
>>> body = np.array([(0, 0, 0), (1, 2, 3)], dtype="<f4").tobytes()
>>> head = b"ply\\nformat binary_little_endian 1.0\\nelement vertex 2\\n"
>>> head += b"property float x\\nproperty float y\\nproperty float z\\nend_header\\n"
>>> f = tempfile.NamedTemporaryFile(delete=False); _ = f.write(head + body); f.close()
>>> info = sniff(f.name)
>>> info.format, info.n_points, info.bounds
('ply', 2, ((0.0, 0.0, 0.0), (1.0, 2.0, 3.0)))
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from service.problems import Problem

MAX_PLY_HEADER = 64 * 1024
CHUNK_POINTS = 1 << 20
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


@dataclass(frozen=True)
class CloudInfo:
    format: str
    n_points: int
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]


def _broken(detail: str) -> Problem:
    return Problem(422, "invalid-cloud", "The file is not a readable point cloud", detail)


def sniff(path: str | os.PathLike, *, max_points: int | None = None, filename: str | None = None) -> CloudInfo:
    """Validate an uploaded file and describe it; raises :class:`Problem` when it must be rejected."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic[:3] == b"ply":
        info = _sniff_ply(path, size)
    elif magic == b"LASF":
        info = _sniff_las(path, size, filename)
    else:
        raise Problem(415, "unsupported-format", "Unsupported cloud format",
                      "the file is neither PLY (starts with 'ply') nor LAS/LAZ (starts with 'LASF')")
    if info.n_points == 0:
        raise _broken("the cloud has zero points")
    if max_points is not None and info.n_points > max_points:
        raise Problem(413, "too-many-points", "Too many points",
                      f"the cloud has {info.n_points} points; this service accepts at most {max_points}")
    return info


def _parse_ply_header(path, size: int) -> tuple[str, list[tuple[str, int, list[tuple[str, str | None, str]]]], int]:
    with open(path, "rb") as f:
        head = f.read(MAX_PLY_HEADER)
    end = head.find(b"end_header")
    if end < 0:
        raise _broken("PLY header has no 'end_header' within the first 64 KiB")
    nl = head.find(b"\n", end)
    if nl < 0:
        raise _broken("PLY header is truncated after 'end_header'")
    try:
        lines = head[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise _broken("PLY header is not ASCII text") from None
    encoding, elements = None, []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            encoding = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise _broken(f"PLY element count is not an integer: {line!r}") from None
            if count < 0:
                raise _broken(f"PLY element count is negative: {line!r}")
            elements.append((words[1], count, []))
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], words[2], words[3]))
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                elements[-1][2].append((words[2], None, words[1]))
            else:
                raise _broken(f"PLY property line not understood: {line!r}")
        else:
            raise _broken(f"PLY header line not understood: {line!r}")
    if encoding not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _broken(f"PLY format {encoding!r} is not ascii or binary")
    return encoding, elements, nl + 1


def _sniff_ply(path, size: int) -> CloudInfo:
    encoding, elements, body_start = _parse_ply_header(path, size)
    vertex = [e for e in elements if e[0] == "vertex"]
    if not vertex:
        raise _broken("PLY has no 'vertex' element")
    _, n, props = vertex[0]
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise _broken("PLY vertex element lacks x, y and z properties")
    if any(p[1] is not None for p in props):
        raise _broken("PLY vertex element has list properties")
    before = elements[: elements.index(vertex[0])]
    if encoding == "ascii":
        return CloudInfo("ply", n, _ascii_bounds(path, body_start, sum(e[1] for e in before), n, names))
    if any(p[1] is not None for e in before for p in e[2]):
        raise _broken("PLY elements with list properties before the vertices are not supported")
    order = "<" if encoding == "binary_little_endian" else ">"
    dtype = np.dtype([(name, order + _PLY_TYPES[t]) for name, _, t in props])
    offset = body_start + sum(e[1] * np.dtype([(p[0], order + _PLY_TYPES[p[2]]) for p in e[2]]).itemsize for e in before)
    need = offset + n * dtype.itemsize
    if need > size:
        raise _broken(f"PLY header declares {n} vertices ({need} bytes) but the file has only {size} bytes (truncated?)")
    return CloudInfo("ply", n, _binary_bounds(path, offset, n, dtype, ("x", "y", "z")))


def _binary_bounds(path, offset: int, n: int, dtype: np.dtype, cols, scale=(1.0, 1.0, 1.0), shift=(0.0, 0.0, 0.0)):
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    with open(path, "rb") as f:
        f.seek(offset)
        for start in range(0, n, CHUNK_POINTS):
            block = np.fromfile(f, dtype=dtype, count=min(CHUNK_POINTS, n - start))
            for i, col in enumerate(cols):
                values = block[col].astype(np.float64) * scale[i] + shift[i]
                if not np.isfinite(values).all():
                    raise _broken(f"coordinate {col} has non-finite values (NaN or infinity)")
                lo[i], hi[i] = min(lo[i], values.min()), max(hi[i], values.max())
    return tuple(map(float, lo)), tuple(map(float, hi))


def _ascii_bounds(path, body_start: int, skip_lines: int, n: int, names: list[str]):
    cols = [names.index(c) for c in ("x", "y", "z")]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    with open(path, "rb") as f:
        f.seek(body_start)
        for _ in range(skip_lines):
            if not f.readline():
                raise _broken("PLY ascii body ends before the vertex list")
        seen = 0
        while seen < n:
            rows = []
            for _ in range(min(CHUNK_POINTS // 8, n - seen)):
                line = f.readline()
                if not line:
                    raise _broken(f"PLY header declares {n} vertices but the file has only {seen + len(rows)} (truncated?)")
                words = line.split()
                if len(words) < len(names):
                    raise _broken(f"PLY vertex line {seen + len(rows) + 1} has {len(words)} values, expected {len(names)}")
                rows.append([words[c] for c in cols])
            try:
                xyz = np.array(rows, dtype=np.float64)
            except ValueError:
                raise _broken("PLY ascii vertex line holds a value that is not a number") from None
            if not np.isfinite(xyz).all():
                raise _broken("coordinates have non-finite values (NaN or infinity)")
            lo, hi = np.minimum(lo, xyz.min(axis=0)), np.maximum(hi, xyz.max(axis=0))
            seen += len(rows)
    return tuple(map(float, lo)), tuple(map(float, hi))


_LAS_HEADER = struct.Struct("<4sHH16sBB32s32sHHHIIBHI5I3d3d6d")


def _sniff_las(path, size: int, filename: str | None) -> CloudInfo:
    with open(path, "rb") as f:
        head = f.read(375)
    if len(head) < _LAS_HEADER.size:
        raise _broken(f"LAS header is truncated ({len(head)} of at least {_LAS_HEADER.size} bytes)")
    fields = _LAS_HEADER.unpack_from(head)
    major, minor = fields[4], fields[5]
    header_size, data_offset, _n_vlrs, point_format, record_len, legacy_count = fields[10:16]
    scale, shift = fields[21:24], fields[24:27]
    maxx, minx, maxy, miny, maxz, minz = fields[27:33]
    if major != 1 or minor > 4:
        raise _broken(f"LAS version {major}.{minor} is not 1.0-1.4")
    if header_size < _LAS_HEADER.size or header_size > size or data_offset < header_size:
        raise _broken(f"LAS header size {header_size} / point data offset {data_offset} are inconsistent")
    count = legacy_count
    if minor >= 4 and len(head) >= 255:
        count = struct.unpack_from("<Q", head, 247)[0] or legacy_count
    compressed = bool(point_format & 0x80) or (filename or "").lower().endswith(".laz")
    base_format = point_format & 0x3F
    if base_format > 10 or record_len < 20:
        raise _broken(f"LAS point format {base_format} with record length {record_len} is not valid")
    if not all(np.isfinite(v) for v in (*scale, *shift, maxx, minx, maxy, miny, maxz, minz)) or 0 in scale:
        raise _broken("LAS header scales, offsets or bounds are not finite")
    if data_offset > size:
        raise _broken(f"LAS point data offset {data_offset} is beyond the end of the file ({size} bytes)")
    if compressed:
        # LAZ cannot be checked exactly without decompressing; even identical points cost LASzip
        # more than 1/100 byte each, so a header claiming more is lying about its count.
        if count and (size - data_offset) * 100 < count:
            raise _broken(f"LAZ header declares {count} points but carries only {size - data_offset} bytes of point data")
        return CloudInfo("laz", count, ((minx, miny, minz), (maxx, maxy, maxz)))
    need = data_offset + count * record_len
    if need > size:
        raise _broken(f"LAS header declares {count} points ({need} bytes) but the file has only {size} bytes (truncated?)")
    dtype = np.dtype([("X", "<i4"), ("Y", "<i4"), ("Z", "<i4"), ("rest", f"V{record_len - 12}")])
    return CloudInfo("las", count, _binary_bounds(path, data_offset, count, dtype, ("X", "Y", "Z"), scale, shift))
