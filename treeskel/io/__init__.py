"""Read and write point clouds: PLY, LAS/LAZ (incl. COPC) and XYZ text.

One registry table, :data:`FORMATS`, maps a format name to its sniffer, readers and writer; the
functions here pick the entry and turn every failure into :class:`~treeskel.errors.CloudReadError`
with a one-line message. The format comes from ``format=`` or from the file's first bytes; a file
whose extension names another format than its content is refused, so a mislabelled upload is caught.

What a read returns:

- ``xyz`` float64 metres (``units`` scales mm/cm files), in file order; NaN/Inf coordinates are refused.
- ``rgb`` uint8 whatever the stored width: the values decide (max <= 255 kept, <= 65535 divided by 257,
  floats <= 1 times 255). LAS always stores colour and intensity, so all-zero colour or intensity
  means "not recorded" and is returned as ``None``.
- ``extra``: every other PLY vertex property / XYZ column, LAS extra bytes, and LAS ``classification``
  when any point is classified. Other standard LAS dimensions (GPS time, returns...) are not kept.
- ``source.header``: format facts (PLY encoding, LAS version, point format, scales, offsets, VLRs,
  repairs made to lying VLR counts, the original field names, the point count).

Examples
--------
>>> import numpy as np, tempfile, os
>>> from treeskel.cloud import Cloud
>>> path = os.path.join(tempfile.mkdtemp(), "tree.laz")
>>> cloud = Cloud(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
>>> write(cloud, path, fields={"label": np.array([2, 10], dtype=np.int32)})
>>> back = read(path)
>>> back.extra["label"].tolist(), back.source.format
([2, 10], 'laz')
>>> read_header(path).point_count
2
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError, CloudWriteError, TreeskelError
from treeskel.io import las, las_header, ply, ply_header, xyz
from treeskel.io._base import DEFAULT_MAX_POINTS, UNIT_SCALES, HeaderInfo, display_name, file_size

__all__ = ["DEFAULT_MAX_POINTS", "FORMATS", "HeaderInfo", "detect_format", "read", "read_header", "write"]


@dataclass(frozen=True)
class Format:
    """One row of the registry: how to recognise, read and write a format."""

    name: str
    extensions: tuple[str, ...]
    family: str  # formats of one family share a reader (LAS and LAZ)
    read: Callable[..., Cloud]
    read_header: Callable[[str], HeaderInfo]
    write: Callable[..., None] | None


def _write_laz(cloud: Cloud, path: str, *, fields=None) -> None:
    las.write_las(cloud, path, fields=fields, compress=True)


def _write_las(cloud: Cloud, path: str, *, fields=None) -> None:
    las.write_las(cloud, path, fields=fields, compress=False)


FORMATS: dict[str, Format] = {
    "ply": Format("ply", (".ply",), "ply", ply.read_ply, ply.read_ply_header, ply.write_ply),
    "las": Format("las", (".las",), "las", las.read_las, las.read_las_header, _write_las),
    "laz": Format("laz", (".laz", ".copc.laz"), "las", las.read_las, las.read_las_header, _write_laz),
    "xyz": Format(
        "xyz", (".xyz", ".txt", ".asc", ".csv", ".tsv", ".pts"), "xyz", xyz.read_xyz, xyz.read_xyz_header, None
    ),
}
SNIFF_BYTES = 512


def _by_extension(path: str) -> Format | None:
    low = os.fspath(path).lower()
    for fmt in FORMATS.values():
        if any(low.endswith(ext) for ext in fmt.extensions):
            return fmt
    return None


def detect_format(path: str | os.PathLike) -> str:
    """The format name of a file from its first bytes, checked against its extension.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.xyz")
    >>> _ = open(p, "w").write("1 2 3\\n")
    >>> detect_format(p)
    'xyz'
    """
    path = os.fspath(path)
    name = display_name(path)
    size = file_size(path)
    if size == 0:
        raise CloudReadError(f"{name}: empty file")
    try:
        with open(path, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError as err:
        raise CloudReadError(f"{name}: cannot open ({err.strerror or err})") from None
    if ply_header.sniff(head):
        found = "ply"
    elif las_header.sniff(head):
        found = "laz" if las_header.is_compressed(head) else "las"
    elif xyz.sniff(head):
        found = "xyz"
    else:
        raise CloudReadError(f"{name}: unknown format (not PLY, LAS/LAZ or XYZ text)")
    by_ext = _by_extension(path)
    if by_ext is not None and by_ext.family != FORMATS[found].family:
        raise CloudReadError(
            f"{name}: the extension says {by_ext.name.upper()} but the content is {found.upper()} "
            f"(pass format={found!r} to read it anyway)"
        )
    return found


def _entry(path: str, format: str | None) -> Format:
    if format is None:
        return FORMATS[detect_format(path)]
    key = format.lower().lstrip(".")
    if key not in FORMATS:
        raise CloudReadError(f"unknown format {format!r}; known: {', '.join(FORMATS)}")
    return FORMATS[key]


def _guarded(path: str, call: Callable):
    """Run a reader; anything that is not already a CloudReadError becomes one (one line)."""
    name = display_name(path)
    try:
        return call()
    except CloudReadError:
        raise
    except TreeskelError as err:
        raise CloudReadError(f"{name}: {err}") from err
    except MemoryError:
        raise CloudReadError(f"{name}: not enough memory to read this file") from None
    except (KeyboardInterrupt, SystemExit, GeneratorExit, NameError, ImportError, AttributeError):
        raise  # interrupts, and programming errors that no file content can cause
    except BaseException as err:  # lazrs reports corrupt chunks as a pyo3 PanicException (a BaseException)
        detail = " ".join(str(err).split())[:200] or type(err).__name__
        raise CloudReadError(f"{name}: corrupt or unreadable file ({detail})") from err


def read(
    path: str | os.PathLike,
    *,
    format: str | None = None,
    units: str = "m",
    max_points: int = DEFAULT_MAX_POINTS,
    min_points: int = 1,
) -> Cloud:
    """Read a point cloud file into a :class:`~treeskel.cloud.Cloud` (metres, float64, input order).

    Parameters
    ----------
    path : str or PathLike
    format : {"ply", "las", "laz", "xyz"}, optional
        Skip detection (and the extension check) and read as this format.
    units : {"mm", "cm", "m"}
        The unit the file's coordinates are in; they are scaled to metres.
    max_points : int
        Refuse files with more points (checked from the header before reading the body).
    min_points : int
        Refuse files with fewer points.

    Raises
    ------
    CloudReadError
        For every file that cannot be read: empty, truncated, hostile header, NaN/Inf coordinates,
        unknown format, content that disagrees with the extension, too few or too many points.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.xyz")
    >>> _ = open(p, "w").write("1000 2000 3000\\n")
    >>> read(p, units="mm").xyz.tolist()
    [[1.0, 2.0, 3.0]]
    """
    path = os.fspath(path)
    if units not in UNIT_SCALES:
        raise CloudReadError(f"unknown units {units!r}; use one of {', '.join(UNIT_SCALES)}")
    if max_points < 1 or min_points < 0:
        raise CloudReadError(f"invalid point limits min_points={min_points}, max_points={max_points}")
    entry = _guarded(path, lambda: _entry(path, format))
    return _guarded(path, lambda: entry.read(path, units=units, max_points=max_points, min_points=min_points))


def read_header(path: str | os.PathLike, *, format: str | None = None) -> HeaderInfo:
    """Read and validate only the header: cheap enough to vet uploads before accepting them.

    Declared point counts are checked against the file size (a header that claims more points than
    the file can hold raises :class:`CloudReadError`).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from treeskel.cloud import Cloud
    >>> p = os.path.join(tempfile.mkdtemp(), "a.ply")
    >>> write(Cloud(np.zeros((5, 3))), p)
    >>> h = read_header(p)
    >>> h.format, h.point_count, h.fields
    ('ply', 5, ('x', 'y', 'z'))
    """
    path = os.fspath(path)
    entry = _guarded(path, lambda: _entry(path, format))
    return _guarded(path, lambda: entry.read_header(path))


def write(
    cloud: Cloud,
    path: str | os.PathLike,
    *,
    format: str | None = None,
    fields: dict[str, np.ndarray] | None = None,
    encoding: str = "binary_little_endian",
) -> None:
    """Write a cloud as PLY or LAS/LAZ, with extra per-point ``fields`` (e.g. ``{"label": int32}``).

    Parameters
    ----------
    cloud : Cloud
    path : str or PathLike
    format : {"ply", "las", "laz"}, optional
        Defaults to the extension's format.
    fields : dict of str to ndarray of shape (n,), optional
        Added to (and overriding) ``cloud.extra``. PLY: vertex properties; LAS/LAZ: extra bytes.
    encoding : str
        PLY only: ``"binary_little_endian"`` (default), ``"binary_big_endian"`` or ``"ascii"``.

    Raises
    ------
    CloudWriteError
        Unknown format, a field of the wrong length or type, an unwritable path.
    """
    path = os.fspath(path)
    entry = FORMATS.get(format.lower().lstrip(".")) if format else _by_extension(path)
    if entry is None or entry.write is None:
        raise CloudWriteError(f"cannot write {display_name(path)}: choose format 'ply', 'las' or 'laz'")
    if entry.name == "ply":
        ply.write_ply(cloud, path, fields=fields, encoding=encoding)
    else:
        entry.write(cloud, path, fields=fields)
