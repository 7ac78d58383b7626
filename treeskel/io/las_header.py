"""LAS/LAZ header validation: everything laspy would trust, checked against the file size first.

laspy trusts the header: a garbage VLR count makes it loop for hours, a point count larger than the
file makes it allocate what the header says, and a garbage laszip chunk table or chunk size makes lazrs
abort the whole process on a failed allocation (an abort cannot be caught). :func:`scan` reads the
public header and walks the VLR/EVLR chains with ``struct``; VLR and EVLR counts that do not fit are
repaired to the records that do, and :func:`open_reader` hands laspy the repaired header.
"""

from __future__ import annotations

import io
import struct
from typing import Any

import laspy
import numpy as np

from treeskel.errors import CloudReadError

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


def scan(path: str, name: str, size: int) -> tuple[dict[str, Any], bytes | None]:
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
        facts["laszip"] = check_laszip(path, name, laszip, offset, size, count, rec_len)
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


def check_laszip(path: str, name: str, vlr: bytes, offset: int, size: int, count: int, rec_len: int) -> dict:
    """Validate the laszip VLR and chunk table: lazrs aborts the whole process (it cannot be caught)
    when a garbage chunk count makes it allocate gigabytes, so these counts are bounded here first."""
    if len(vlr) < 34:
        raise CloudReadError(f"{name}: laszip VLR too short ({len(vlr)} bytes)")
    compressor, coder, vmaj, vmin, _rev, _opt, chunk_size = struct.unpack_from("<HHBBHII", vlr, 0)
    (n_items,) = struct.unpack_from("<H", vlr, 32)
    if compressor not in (1, 2, 3) or coder != 0:
        raise CloudReadError(f"{name}: unsupported LAZ compressor {compressor} / coder {coder}")
    if compressor == 1:  # lazrs only decodes chunked LAZ; it panics on the old point-wise layout
        raise CloudReadError(
            f"{name}: LAZ without chunks (point-wise compressor of LASzip {vmaj}.{vmin}) is not supported; "
            "re-compress it with a current LASzip"
        )
    if len(vlr) < 34 + 6 * n_items or n_items == 0:
        raise CloudReadError(f"{name}: laszip VLR lists {n_items} items in {len(vlr)} bytes")
    items = [struct.unpack_from("<HHH", vlr, 34 + 6 * i) for i in range(n_items)]
    if sum(s for _, s, _ in items) != rec_len:
        raise CloudReadError(
            f"{name}: laszip items ({sum(s for _, s, _ in items)} bytes) do not match the record length {rec_len}"
        )
    facts = {"compressor": compressor, "version": f"{vmaj}.{vmin}", "chunk_size": chunk_size}
    if count == 0:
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


# Layered LAZ (point formats 6-10) can skip decoding the fields treeskel does not keep.
_DS = laspy.DecompressionSelection
KEPT_FIELDS = _DS.XY_RETURNS_CHANNEL | _DS.Z | _DS.CLASSIFICATION | _DS.INTENSITY | _DS.RGB | _DS.ALL_EXTRA_BYTES


def open_reader(path: str, patched: bytes | None) -> laspy.LasReader:
    """laspy reader over the file, or over the file with its repaired header."""
    stream = open(path, "rb") if patched is None else io.BufferedReader(_PatchedFile(path, patched))
    return laspy.open(stream, laz_backend=BACKENDS, decompression_selection=KEPT_FIELDS)
