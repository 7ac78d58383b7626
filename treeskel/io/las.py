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

import io
import os
import struct
from typing import Any

import laspy
import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError, CloudWriteError
from treeskel.io._base import (
    CHUNK_POINTS,
    DEFAULT_MAX_POINTS,
    HeaderInfo,
    check_count,
    colour_to_uint8,
    display_name,
    file_size,
    finish_cloud,
)

MAGIC = b"LASF"
# Minimum record size of each point format (laspy accepts longer records: the rest is extra bytes).
RECORD_BYTES = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}
HEADER_BYTES = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}
COLOUR_FORMATS = {2, 3, 5, 7, 8, 10}
# LAZ rarely beats ~1-2 bytes per point; 20 points per compressed byte is far beyond any real file and
# stops a tiny file from making us (or lazrs) allocate for billions of points before decoding fails.
MAX_LAZ_POINTS_PER_BYTE = 20
VLR_HEADER, EVLR_HEADER = 54, 60
BACKENDS = (laspy.LazBackend.LazrsParallel, laspy.LazBackend.Lazrs)


def sniff(head: bytes) -> bool:
    return head[:4] == MAGIC


def is_compressed(head: bytes) -> bool:
    return len(head) > 104 and bool(head[104] & 0xC0)


def _text(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("ascii", "replace").strip()


def _scan(path: str, name: str, size: int) -> tuple[dict[str, Any], bytes | None]:
    """Validated header facts, and a repaired copy of the header bytes when counts had to be fixed."""
    if size < 227:
        raise CloudReadError(f"{name}: {size} bytes, too short for a LAS header (227 bytes)")
    with open(path, "rb") as f:
        head = f.read(375)
        if not sniff(head):
            raise CloudReadError(f"{name}: not a LAS/LAZ file (does not start with 'LASF')")
        major, minor = head[24], head[25]
        if major != 1 or minor not in HEADER_BYTES:
            raise CloudReadError(f"{name}: unsupported LAS version {major}.{minor}")
        header_size, offset, n_vlrs = struct.unpack_from("<HII", head, 94)
        pf_byte, rec_len, legacy_count = struct.unpack_from("<BHI", head, 104)
        pf = pf_byte & 0x3F
        if header_size < HEADER_BYTES[minor] or header_size > size:
            raise CloudReadError(f"{name}: bad header size {header_size} for LAS {major}.{minor}")
        if not header_size <= offset <= size:
            raise CloudReadError(f"{name}: point data offset {offset} outside the file ({size} bytes)")
        if pf not in RECORD_BYTES:
            raise CloudReadError(f"{name}: unknown LAS point format {pf}")
        if rec_len < RECORD_BYTES[pf]:
            raise CloudReadError(f"{name}: record length {rec_len} too short for point format {pf}")
        scales = struct.unpack_from("<3d", head, 131)
        offsets = struct.unpack_from("<3d", head, 155)
        mx, nx, my, ny, mz, nz = struct.unpack_from("<6d", head, 179)
        count = legacy_count
        evlr_start = n_evlrs = 0
        if minor >= 4:
            evlr_start, n_evlrs, count64 = struct.unpack_from("<QIQ", head, 235)
            count = count64 or legacy_count
        # Walk the VLRs: each must fit between the header and the point data.
        vlrs = []
        laszip = None
        pos = header_size
        f.seek(pos)
        while len(vlrs) < n_vlrs and pos + VLR_HEADER <= offset:
            rec = f.read(VLR_HEADER)
            user, record_id, length = struct.unpack_from("<16sHH", rec, 2)
            if pos + VLR_HEADER + length > offset:
                break
            vlrs.append((_text(user), record_id, length))
            if _text(user).lower() == "laszip encoded" and record_id == 22204:
                laszip = f.read(length)
            pos += VLR_HEADER + length
            f.seek(pos)
        evlrs = []
        if n_evlrs:
            pos = evlr_start
            while len(evlrs) < n_evlrs and offset <= pos and pos + EVLR_HEADER <= size:
                f.seek(pos)
                rec = f.read(EVLR_HEADER)
                user, record_id, length = struct.unpack_from("<16sHQ", rec, 2)
                if pos + EVLR_HEADER + length > size:
                    break
                evlrs.append((_text(user), record_id, length))
                pos += EVLR_HEADER + length
    compressed = bool(pf_byte & 0xC0)
    users = {u.lower() for u, _, _ in vlrs + evlrs}
    facts: dict[str, Any] = {
        "version": f"{major}.{minor}",
        "point_format": pf,
        "compressed": compressed,
        "record_length": rec_len,
        "point_count": count,
        "scales": list(scales),
        "offsets": list(offsets),
        "system_identifier": _text(head[26:58]),
        "generating_software": _text(head[58:90]),
        "vlrs": [f"{u}:{r}" for u, r, _ in vlrs][:30],
        "evlrs": [f"{u}:{r}" for u, r, _ in evlrs][:30],
        "crs": "lasf_projection" in users,
        "copc": "copc" in users,
        "bounds": [[nx, ny, nz], [mx, my, mz]],
    }
    if not all(np.isfinite(scales)) or 0.0 in scales or not all(np.isfinite(offsets)):
        raise CloudReadError(f"{name}: invalid scales {list(scales)} or offsets {list(offsets)}")
    if compressed:
        if laszip is None:
            raise CloudReadError(f"{name}: compressed LAZ without a laszip VLR")
        body = max(size - offset, 0)
        if count > body * MAX_LAZ_POINTS_PER_BYTE:
            raise CloudReadError(f"{name}: header claims {count:,} points in {body:,} compressed bytes")
        facts["laszip"] = _check_laszip(path, name, laszip, offset, size, count, rec_len)
    else:
        end = offset + count * rec_len
        if end > size:
            raise CloudReadError(
                f"{name}: header claims {count:,} points ({count * rec_len:,} bytes) "
                f"but only {size - offset:,} bytes of point data follow"
            )
    patched = None
    notes = []
    if len(vlrs) != n_vlrs:
        notes.append(f"header claims {n_vlrs:,} VLRs, {len(vlrs)} fit before the points")
    if len(evlrs) != n_evlrs:
        notes.append(f"header claims {n_evlrs:,} EVLRs, {len(evlrs)} fit in the file")
    if notes:
        facts["repaired"] = notes
        fixed = bytearray(head[:header_size])
        struct.pack_into("<I", fixed, 100, len(vlrs))
        if minor >= 4:
            struct.pack_into("<I", fixed, 243, len(evlrs))
        patched = bytes(fixed)
    return facts, patched


def _check_laszip(path: str, name: str, vlr: bytes, offset: int, size: int, count: int, rec_len: int) -> dict:
    """Validate the laszip VLR and chunk table: lazrs aborts the whole process (it cannot be caught)
    when a garbage chunk count makes it allocate gigabytes, so these counts are bounded here first."""
    if len(vlr) < 34:
        raise CloudReadError(f"{name}: laszip VLR too short ({len(vlr)} bytes)")
    compressor, coder, vmaj, vmin, _rev, _opt, chunk_size = struct.unpack_from("<HHBBHII", vlr, 0)
    (n_items,) = struct.unpack_from("<H", vlr, 32)
    if compressor not in (1, 2, 3) or coder != 0:
        raise CloudReadError(f"{name}: unsupported LAZ compressor {compressor} / coder {coder}")
    if len(vlr) < 34 + 6 * n_items or n_items == 0:
        raise CloudReadError(f"{name}: laszip VLR lists {n_items} items in {len(vlr)} bytes")
    items = [struct.unpack_from("<HHH", vlr, 34 + 6 * i) for i in range(n_items)]
    if sum(s for _, s, _ in items) != rec_len:
        raise CloudReadError(
            f"{name}: laszip items ({sum(s for _, s, _ in items)} bytes) do not match the record length {rec_len}"
        )
    facts = {"compressor": compressor, "version": f"{vmaj}.{vmin}", "chunk_size": chunk_size}
    if compressor == 1 or count == 0:
        return facts
    if chunk_size == 0:
        raise CloudReadError(f"{name}: laszip chunk size 0")
    # lazrs allocates a whole chunk up front.
    if chunk_size != 0xFFFFFFFF and chunk_size > max(count, 1_000_000):
        raise CloudReadError(f"{name}: laszip chunk size {chunk_size:,} exceeds the {count:,} points of the file")
    with open(path, "rb") as f:
        f.seek(offset)
        raw = f.read(8)
        if len(raw) < 8:
            raise CloudReadError(f"{name}: truncated before the LAZ chunk table offset")
        (table,) = struct.unpack("<q", raw)
        if table == -1 and size >= 8:  # writer could not seek back: the offset is in the last 8 bytes
            f.seek(size - 8)
            (table,) = struct.unpack("<q", f.read(8))
        if not offset + 8 <= table <= size - 8:
            raise CloudReadError(f"{name}: LAZ chunk table offset {table} outside the file")
        f.seek(table)
        _version, n_chunks = struct.unpack("<II", f.read(8))
    # Each chunk starts with one raw point record, so the chunk data bounds the chunk count.
    data_bytes = table - offset - 8
    variable = chunk_size == 0xFFFFFFFF
    limit = (
        data_bytes // max(rec_len, 1) if variable else min(-(-count // chunk_size) + 1, data_bytes // max(rec_len, 1))
    )
    if n_chunks > max(limit, 1):
        raise CloudReadError(f"{name}: LAZ chunk table claims {n_chunks:,} chunks in {data_bytes:,} bytes of points")
    if not variable and count > n_chunks * chunk_size:
        raise CloudReadError(
            f"{name}: header claims {count:,} points but {n_chunks} chunks hold at most {n_chunks * chunk_size:,}"
        )
    facts["chunks"] = n_chunks
    return facts


class _PatchedFile(io.RawIOBase):
    """A read-only file whose first bytes are replaced by a repaired header."""

    def __init__(self, path: str, head: bytes):
        self._f = open(path, "rb")
        self._head = head
        self._pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, pos: int, whence: int = 0) -> int:
        self._pos = self._f.seek(pos, whence)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def readinto(self, b) -> int:
        view = memoryview(b).cast("B")
        if self._pos < len(self._head):
            k = min(len(view), len(self._head) - self._pos)
            view[:k] = self._head[self._pos : self._pos + k]
            self._pos = self._f.seek(self._pos + k)
            return k
        k = self._f.readinto(view)
        self._pos += k or 0
        return k

    def close(self) -> None:
        self._f.close()
        super().close()


def _open(path: str, patched: bytes | None):
    stream = open(path, "rb") if patched is None else io.BufferedReader(_PatchedFile(path, patched))
    return laspy.open(stream, laz_backend=BACKENDS)


def read_las_header(path: str) -> HeaderInfo:
    """Header facts of a LAS/LAZ file, validated against the file size (no points are read)."""
    name, size = display_name(path), file_size(path)
    facts, patched = _scan(path, name, size)
    with _open(path, patched) as reader:
        h = reader.header
        fields = tuple(h.point_format.dimension_names)
        facts["extra_dimensions"] = list(h.point_format.extra_dimension_names)
        if h.point_count != facts["point_count"]:
            raise CloudReadError(f"{name}: inconsistent point counts in the LAS header")
    lo, hi = facts.pop("bounds")
    fmt = "laz" if facts["compressed"] else "las"
    return HeaderInfo(fmt, os.fspath(path), size, facts["point_count"], fields, (tuple(lo), tuple(hi)), facts)


def read_las(path: str, *, units: str = "m", max_points: int = DEFAULT_MAX_POINTS, min_points: int = 1) -> Cloud:
    """Read a LAS/LAZ file (see :func:`treeskel.io.read`)."""
    name = display_name(path)
    info = read_las_header(path)
    facts = dict(info.facts)
    n = info.point_count
    check_count(name, n, min_points=min_points, max_points=max_points)
    _, patched = _scan(path, name, info.file_size)
    xyz = np.empty((n, 3), dtype=np.float64)
    rgb16 = np.empty((n, 3), dtype=np.uint16) if facts["point_format"] in COLOUR_FORMATS else None
    classification = np.empty(n, dtype=np.uint8)
    intensity = np.empty(n, dtype=np.float32)
    extra: dict[str, np.ndarray] = {}
    skipped = []
    with _open(path, patched) as reader:
        scales, offsets = reader.header.scales, reader.header.offsets
        names = list(reader.header.point_format.extra_dimension_names)
        got = 0
        for points in reader.chunk_iterator(CHUNK_POINTS):
            m = len(points)
            if got + m > n:
                raise CloudReadError(f"{name}: more points than the header's {n:,}")
            arr = points.array
            sl = slice(got, got + m)
            for axis, dim in enumerate("XYZ"):
                np.multiply(arr[dim], scales[axis], out=xyz[sl, axis])
                xyz[sl, axis] += offsets[axis]
            intensity[sl] = arr["intensity"]
            classification[sl] = points.classification
            if rgb16 is not None:
                for axis, dim in enumerate(("red", "green", "blue")):
                    rgb16[sl, axis] = arr[dim]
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
    if rgb16 is not None:
        if rgb16.any():
            rgb = colour_to_uint8(rgb16)
        else:
            facts["rgb_ignored"] = "all zero"
        del rgb16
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
        units=units, header=facts, min_points=min_points, check_finite=False,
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
