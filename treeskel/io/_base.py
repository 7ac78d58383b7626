"""Pieces every format module shares: the header summary, limits, unit scaling and the final checks.

Format modules return raw arrays; :func:`finish_cloud` turns them into a :class:`~treeskel.cloud.Cloud`
after the checks that do not depend on the format (point count limits, NaN/Inf, units).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from treeskel.cloud import Cloud, SourceInfo
from treeskel.errors import CloudReadError

DEFAULT_MAX_POINTS = 50_000_000
UNIT_SCALES = {"mm": 0.001, "cm": 0.01, "m": 1.0}
# Rows converted per step: bounds the temporaries of a read to ~10-20 MB whatever the file size
# (laspy holds a chunk's raw records, 20-67 bytes a point, twice).
CHUNK_POINTS = 250_000


@dataclass(frozen=True)
class HeaderInfo:
    """What a file's header says, read without touching the point records.

    Attributes
    ----------
    format : str
        ``"ply"``, ``"las"``, ``"laz"`` or ``"xyz"``.
    path : str
    file_size : int
        Bytes on disk.
    point_count : int
        Points the header declares (for XYZ text: data lines counted).
    fields : tuple of str
        Per-point field names as the file spells them.
    bounds : tuple of two 3-tuples, or None
        ``(min_xyz, max_xyz)`` in the file's units when the header records them (LAS does, PLY does not).
    facts : dict
        Format details worth showing a user (encoding, version, point format, scales, offsets...).

    Examples
    --------
    >>> h = HeaderInfo("ply", "a.ply", 100, 3, ("x", "y", "z"))
    >>> h.to_dict()["point_count"]
    3
    """

    format: str
    path: str
    file_size: int
    point_count: int
    fields: tuple[str, ...]
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    facts: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dictionary."""
        return {
            "format": self.format,
            "path": self.path,
            "file_size": self.file_size,
            "point_count": self.point_count,
            "fields": list(self.fields),
            "bounds": None if self.bounds is None else [list(self.bounds[0]), list(self.bounds[1])],
            "facts": dict(self.facts),
        }


def display_name(path: str | os.PathLike) -> str:
    """The file name used in error messages (the base name keeps messages one short line)."""
    return os.path.basename(os.fspath(path)) or os.fspath(path)


def file_size(path: str | os.PathLike) -> int:
    name = display_name(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise CloudReadError(f"{name}: no such file") from None
    except OSError as err:
        raise CloudReadError(f"{name}: cannot open ({err.strerror or err})") from None
    if not os.path.isfile(path):
        raise CloudReadError(f"{name}: not a regular file")
    return st.st_size


def check_count(name: str, count: int, *, min_points: int, max_points: int) -> None:
    """Point-count limits, checked from the header before any body is read."""
    if count <= 0:
        raise CloudReadError(f"{name}: no points")
    if count < min_points:
        raise CloudReadError(f"{name}: {count} points, fewer than the {min_points} required")
    if count > max_points:
        raise CloudReadError(
            f"{name}: {count:,} points, more than the limit of {max_points:,} (raise max_points to read it)"
        )


def colour_to_uint8(raw: np.ndarray) -> np.ndarray:
    """Scale colour of any width to 0-255.

    Writers disagree on colour width: 16-bit LAS colour is often filled with 8-bit values and PLY colour
    can be any integer type or a float in [0, 1]. The values decide: a maximum up to 255 is kept as is,
    up to 65535 is divided by 257 (so 257*v maps back to v exactly), floats up to 1 are multiplied by 255.
    """
    if raw.dtype == np.uint8:
        return raw
    out = np.empty(raw.shape, dtype=np.uint8)
    if len(raw) == 0:
        return out
    is_float = raw.dtype.kind == "f"
    top = float(np.nanmax(raw)) if is_float else float(raw.max())
    for start in range(0, len(raw), CHUNK_POINTS):
        part = raw[start : start + CHUNK_POINTS]
        if is_float:
            part = np.nan_to_num(part.astype(np.float64), nan=0.0)
            if top <= 1.0:
                part = part * 255.0
            elif top > 255.0:
                part = part * (255.0 / top)
            out[start : start + CHUNK_POINTS] = np.clip(np.rint(part), 0, 255)
        else:
            part = np.clip(part.astype(np.int64), 0, None)
            if top <= 255:
                out[start : start + CHUNK_POINTS] = part
            elif top <= 65535:
                out[start : start + CHUNK_POINTS] = (part + 128) // 257
            else:
                out[start : start + CHUNK_POINTS] = np.clip(np.rint(part * (255.0 / top)), 0, 255)
    return out


def finish_cloud(
    name: str,
    xyz: np.ndarray,
    *,
    rgb: np.ndarray | None,
    intensity: np.ndarray | None,
    extra: dict[str, np.ndarray],
    fmt: str,
    path: str,
    units: str,
    header: dict[str, Any],
    min_points: int,
    check_finite: bool = True,
) -> Cloud:
    """Checks common to every format, then the :class:`Cloud` (``xyz`` is scaled in place)."""
    n = len(xyz)
    if n == 0:
        raise CloudReadError(f"{name}: no points")
    if n < min_points:
        raise CloudReadError(f"{name}: {n} points, fewer than the {min_points} required")
    if check_finite:
        bad = 0
        for start in range(0, n, CHUNK_POINTS):
            bad += int(np.count_nonzero(~np.isfinite(xyz[start : start + CHUNK_POINTS]).all(axis=1)))
        if bad:
            raise CloudReadError(f"{name}: {bad:,} of {n:,} points have NaN or infinite coordinates")
    scale = UNIT_SCALES[units]
    if scale != 1.0:
        xyz *= scale
    header = dict(header)
    header.setdefault("point_count", n)
    return Cloud(
        xyz=xyz,
        rgb=rgb,
        intensity=intensity,
        extra=extra,
        source=SourceInfo(format=fmt, path=path, units=units, header=header),
    )


def native(a: np.ndarray) -> np.ndarray:
    """The same values in native byte order (big-endian PLY fields would otherwise leak out)."""
    if a.dtype.byteorder in ("=", "|") or a.dtype.isnative:
        return a
    return a.astype(a.dtype.newbyteorder("="))


def field_roles(
    names: list[str],
    *,
    colour_names: dict[str, int],
    intensity_names: set[str],
    ignored: set[str] = frozenset(),
    missing: Callable[[str], str],
) -> tuple[list[int], list[int] | None, int | None, dict[str, int]]:
    """Which column holds x/y/z, r/g/b, intensity and each extra field, by case-insensitive name.

    Returns the x/y/z indices, the r/g/b indices (None unless all three are there: a lone "r" is
    kept as an extra field, not taken as colour), the intensity index or None, and extra field
    name -> index (names made unique with trailing underscores). ``missing(axis)`` words the error
    for a missing coordinate.
    """
    low = [n.lower() for n in names]
    xyz = []
    for axis in "xyz":
        if axis not in low:
            raise CloudReadError(missing(axis))
        xyz.append(low.index(axis))
    colour: list[int | None] = [None, None, None]
    intensity = None
    extra: dict[str, int] = {}
    for i, n in enumerate(low):
        if i in xyz or n in ignored:
            continue
        if n in colour_names and colour[colour_names[n]] is None:
            colour[colour_names[n]] = i
        elif n in intensity_names and intensity is None:
            intensity = i
        else:
            key = names[i] or f"col{i + 1}"
            while key in extra:
                key += "_"
            extra[key] = i
    if any(c is None for c in colour):
        for c in colour:
            if c is not None:
                extra[names[c]] = c
        return xyz, None, intensity, extra
    return xyz, colour, intensity, extra
