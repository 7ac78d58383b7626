"""``treeskel info FILE``: what is in a point cloud file (points, bounds, fields, format, header facts)."""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from treeskel.io import DEFAULT_MAX_POINTS, FORMATS, read, read_header
from treeskel.io._base import UNIT_SCALES

DESCRIPTION = """\
Show what a point cloud file holds: its format and header facts (PLY encoding, LAS version and point
format, scales, offsets), the number of points, the bounding box in metres, and the per-point fields
(colour, intensity and any extra fields such as labels).

The whole file is read and checked (NaN coordinates, truncation...), exactly as the pipeline would read
it; use --header-only to look at the header alone, which is instant even for huge files.
Formats: PLY (ascii/binary), LAS/LAZ 1.0-1.4 (incl. COPC), XYZ text (.xyz .txt .asc .csv .tsv)."""

EPILOG = """\
examples:
  treeskel info tree.laz
  treeskel info scan.ply --units mm        # coordinates were written in millimetres
  treeskel info points.txt --format xyz --json"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "info",
        help="show points, bounds, fields and format of a point cloud file",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", help="a .ply, .las, .laz or XYZ text file")
    p.add_argument("--format", choices=sorted(FORMATS), help="read as this format instead of detecting it")
    p.add_argument(
        "--units", choices=list(UNIT_SCALES), default="m", help="unit of the file's coordinates (default: m)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--header-only", action="store_true", help="read only the header (fast; no bounds for PLY/XYZ)")
    p.add_argument(
        "--max-points",
        type=int,
        default=DEFAULT_MAX_POINTS,
        help=f"refuse larger files (default: {DEFAULT_MAX_POINTS:,})",
    )
    p.set_defaults(func=run)


def summarise(path: str, *, format: str | None, units: str, header_only: bool, max_points: int) -> dict[str, Any]:
    """The facts ``info`` prints, as a JSON-friendly dictionary."""
    head = read_header(path, format=format)
    out: dict[str, Any] = {
        "file": os.fspath(path),
        "file_size": head.file_size,
        "format": head.format,
        "points": head.point_count,
        "fields": list(head.fields),
        "header": head.facts,
    }
    if head.bounds is not None:
        scale = UNIT_SCALES[units]
        out["bounds_m"] = [[v * scale for v in corner] for corner in head.bounds]
        out["bounds_from"] = "header"
    if header_only:
        return out
    cloud = read(path, format=format, units=units, max_points=max_points)
    lo, hi = cloud.bounds()
    out.update(
        points=len(cloud),
        bounds_m=[lo.tolist(), hi.tolist()],
        bounds_from="points",
        size_m=(hi - lo).tolist(),
        colour=cloud.rgb is not None,
        intensity=cloud.intensity is not None,
        extra={k: str(v.dtype) for k, v in cloud.extra.items()},
        units_in_file=units,
    )
    return out


def _text(s: dict[str, Any]) -> str:
    lines = [
        f"file:       {s['file']} ({s['file_size']:,} bytes)",
        f"format:     {s['format']}",
        f"points:     {s['points']:,}",
    ]
    if "bounds_m" in s:
        lo, hi = s["bounds_m"]
        label = "bounds (m):" if s["bounds_from"] == "points" else "bounds (header, m):"
        lines.append(label)
        for axis, a, b in zip("xyz", lo, hi, strict=True):
            lines.append(f"  {axis}  {a:.4f} .. {b:.4f}  ({b - a:.3f})")
    lines.append(f"fields:     {', '.join(s['fields'])}")
    if "colour" in s:
        lines.append(f"colour:     {'yes' if s['colour'] else 'no'}")
        lines.append(f"intensity:  {'yes' if s['intensity'] else 'no'}")
        lines.append(f"extra:      {', '.join(f'{k} ({t})' for k, t in s['extra'].items()) or 'none'}")
    lines.append("header:")
    for key, value in s["header"].items():
        lines.append(f"  {key}: {value}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    summary = summarise(
        args.file, format=args.format, units=args.units, header_only=args.header_only, max_points=args.max_points
    )
    print(json.dumps(summary, indent=2, default=str) if args.json else _text(summary))
    return 0
