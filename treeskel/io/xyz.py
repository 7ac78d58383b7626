"""XYZ text: one point per line, values separated by spaces, tabs, commas or semicolons.

An optional first row names the columns (``x y z r g b``, ``"x","y","z"``, ``//X,Y,Z,R,G,B``...).
Named columns: x/y/z, r/g/b or red/green/blue (colour), i/intensity; any other name is kept as an
extra field. Without a header the first three columns are x, y, z; three more integer columns in
0-255 or 0-65535 are colour; the rest are extra fields ``col4``, ``col5``... (1-based column number).
Lines starting with ``#`` or ``//`` after the first are comments.

Examples
--------
>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "a.xyz")
>>> _ = open(path, "w").write("x,y,z,red,green,blue\\n1,2,3,255,0,0\\n4,5,6,0,255,0\\n")
>>> c = read_xyz(path)
>>> c.xyz.tolist(), c.rgb.tolist()
([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[255, 0, 0], [0, 255, 0]])
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudReadError
from treeskel.io import _text
from treeskel.io._base import (
    DEFAULT_MAX_POINTS,
    HeaderInfo,
    colour_to_uint8,
    display_name,
    field_roles,
    file_size,
    finish_cloud,
)

SNIFF_BYTES = 1 << 16
COLOUR = {"r": 0, "g": 1, "b": 2, "red": 0, "green": 1, "blue": 2}
INTENSITY = {"i", "intensity", "scalar_intensity"}


def sniff(head: bytes) -> bool:
    """Looks like text whose first data line holds at least three numbers."""
    if not head or b"\0" in head:
        return False
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as err:
        if err.start < len(head) - 4:  # a multibyte character cut at the end of the sample is fine
            return False
    return True


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _layout(path: str, name: str, size: int) -> tuple[list[str] | None, int, int, int, str]:
    """(header names or None, column count, byte offset of the data, its line number, separator)."""
    with open(path, "rb") as f:
        head = f.read(min(size, SNIFF_BYTES))
    if not sniff(head):
        raise CloudReadError(f"{name}: not a text point file (binary content)")
    lines = head.split(b"\n")
    if len(head) == SNIFF_BYTES and len(lines) > 1:
        lines.pop()  # possibly cut
    offset = 0
    names = None
    for number, line in enumerate(lines, start=1):
        start, offset = offset, offset + len(line) + 1
        stripped = line.strip()
        if not stripped:
            continue
        tokens = _text.split_tokens(stripped)
        if all(_is_number(t) for t in tokens):
            if names is not None and len(names) != len(tokens):
                raise CloudReadError(
                    f"{name}: header row names {len(names)} columns but line {number} has {len(tokens)} values"
                )
            if len(tokens) < 3:
                raise CloudReadError(f"{name}: line {number} has {len(tokens)} values, need at least x y z")
            sep = "," if b"," in stripped else ";" if b";" in stripped else "whitespace"
            return names, len(tokens), start, number, sep
        is_comment = stripped.startswith((b"#", b"//"))
        if names is None:
            candidate = [t.decode("utf-8", "replace").strip("\"'").lstrip("/#").strip() for t in tokens]
            candidate = [c for c in candidate if c] if is_comment else candidate
            if not is_comment or {"x", "y", "z"} <= {c.lower() for c in candidate}:
                names = candidate
                continue
        if is_comment:
            continue
        raise CloudReadError(f"{name}: line {number} is not numeric: {stripped[:60]!r}")
    raise CloudReadError(f"{name}: no points (no numeric lines found)")


def _roles(names: list[str] | None, ncols: int, name: str) -> tuple[list[int], list[int] | None, int | None, dict]:
    if names is None:
        extra = {f"col{i + 1}": i for i in range(3, ncols)}
        return [0, 1, 2], None, None, extra
    return field_roles(
        names, colour_names=COLOUR, intensity_names=INTENSITY,
        missing=lambda axis: f"{name}: header row ({', '.join(names)[:80]}) has no {axis!r} column",
    )


def _looks_like_colour(cols: np.ndarray) -> bool:
    if len(cols) == 0 or not np.all(np.isfinite(cols)) or np.any(cols < 0) or np.any(cols != np.rint(cols)):
        return False
    return float(cols.max()) <= 65535


def read_xyz_header(path: str) -> HeaderInfo:
    """Column layout and line count of an XYZ text file (reads the file once, without parsing)."""
    name, size = display_name(path), file_size(path)
    names, ncols, start, _, sep = _layout(path, name, size)
    with open(path, "rb") as f:
        f.seek(start)
        count = _text.count_lines(f)
    fields = tuple(names) if names else ("x", "y", "z", *(f"col{i + 1}" for i in range(3, ncols)))
    facts = {"header_row": names is not None, "separator": sep, "columns": ncols}
    return HeaderInfo("xyz", os.fspath(path), size, count, fields, None, facts)


def read_xyz(path: str, *, units: str = "m", max_points: int = DEFAULT_MAX_POINTS, min_points: int = 1) -> Cloud:
    """Read an XYZ text file (see :func:`treeskel.io.read`)."""
    name, size = display_name(path), file_size(path)
    names, ncols, start, first_line, sep = _layout(path, name, size)
    with open(path, "rb") as f:
        # A cheap newline count first, so rows are parsed straight into one array (no list of blocks
        # to concatenate); blank and comment lines only make the estimate a little high.
        f.seek(start)
        estimate = min(_text.count_lines(f), max_points + 1)
        data = np.empty((estimate, ncols), dtype=np.float64)
        total = 0
        f.seek(start)
        for block in _text.iter_rows(f, ncols, name=name, first_line=first_line, skip_comments=True):
            if total + len(block) > max_points:
                raise CloudReadError(
                    f"{name}: more than the limit of {max_points:,} points (raise max_points to read it)"
                )
            if total + len(block) > len(data):  # the file grew while we read it
                data = np.concatenate([data[:total], np.empty((total + len(block) - len(data), ncols))])
            data[total : total + len(block)] = block
            total += len(block)
    if total == 0:
        raise CloudReadError(f"{name}: no points")
    data = data[:total]
    xyz_i, colour_i, intensity_i, extra_i = _roles(names, ncols, name)
    if names is None and ncols >= 6 and _looks_like_colour(data[:, 3:6]):
        colour_i = [3, 4, 5]
        extra_i = {k: i for k, i in extra_i.items() if i >= 6}
    xyz = np.ascontiguousarray(data[:, xyz_i])
    rgb = None
    if colour_i is not None:
        cols = data[:, colour_i]
        if _looks_like_colour(cols):
            cols = cols.astype(np.int64)
        rgb = colour_to_uint8(cols)
    intensity = None if intensity_i is None else data[:, intensity_i].astype(np.float32)
    extra = {}
    for k, i in extra_i.items():
        col = data[:, i]
        integral = np.all(np.isfinite(col)) and np.all(col == np.rint(col)) and np.all(np.abs(col) < 2**31)
        extra[k] = col.astype(np.int32) if integral else col.copy()
    del data
    header: dict[str, Any] = {
        "format": "xyz",
        "header_row": names is not None,
        "separator": sep,
        "fields": list(names) if names else None,
        "point_count": total,
    }
    return finish_cloud(
        name, xyz, rgb=rgb, intensity=intensity, extra=extra, fmt="xyz", path=os.fspath(path),
        units=units, header=header, min_points=min_points,
    )  # fmt: skip
