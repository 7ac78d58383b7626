"""Reading evaluation inputs: graph files and label files, with one-line errors.

Graph files: ``graph.json`` (a :class:`TreeGraph`), or for hand-made references a CSV table with
one row per node (see :func:`reference_from_csv`).

Label files: ``.npy`` (one integer array), ``.npz`` (an array named ``labels``), or a point cloud
(PLY, LAS/LAZ) with a per-point ``label`` field, read with :func:`treeskel.io.read`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import zipfile
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from treeskel.errors import ReferenceFormatError, TreeskelError
from treeskel.evaluate.points import check_labels
from treeskel.schema.graph import Edge, Node, TreeGraph

_MAX_TABLE_BYTES = 64 * 1024 * 1024


def _validation_line(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(p) for p in first.get("loc", ())) or "graph"
    return f"{where}: {first.get('msg', 'invalid')}"


def load_graph(path: str | Path, what: str = "graph") -> TreeGraph:
    """Read a :class:`TreeGraph` JSON file.

    Raises
    ------
    ReferenceFormatError
        Missing file, not JSON, or not a valid graph (the message names the first problem).
    """
    p = Path(path)
    if not p.is_file():
        raise ReferenceFormatError(f"{what} file not found: {p}")
    if p.suffix.lower() in (".csv", ".txt"):
        return reference_from_csv(p, what)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ReferenceFormatError(f"{what} {p} is not JSON: {err}") from None
    try:
        return TreeGraph.model_validate(data)
    except ValidationError as err:
        n = err.error_count()
        more = f" (and {n - 1} more problems)" if n > 1 else ""
        raise ReferenceFormatError(f"{what} {p} is not a tree graph: {_validation_line(err)}{more}") from None


def _number(value: str, column: str, line: int, what: str, *, integer: bool = False) -> float:
    try:
        v = float(value)
    except ValueError:
        raise ReferenceFormatError(f"{what} line {line}: {column} {value!r} is not a number") from None
    if not math.isfinite(v) or (integer and v != int(v)):
        raise ReferenceFormatError(f"{what} line {line}: {column} {value!r} is not {'an integer' if integer else 'finite'}")
    return v


def reference_from_csv(path: str | Path, what: str = "reference") -> TreeGraph:
    r"""Build a reference graph from a CSV table of picked points, one row per node.

    Columns (header row required, comma-, semicolon- or tab-separated, any order): ``id``, ``x``,
    ``y``, ``z``, ``parent`` (the id of the node towards the root; empty or -1 for the root, exactly
    one root), and optionally ``leading_branch`` (empty or 0 on the trunk), ``kind`` (``trunk`` or
    ``branch``; default ``trunk`` where there is no leading branch) and ``radius`` (metres).

    Examples
    --------
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "ref.csv")
    >>> _ = open(path, "w").write("id,x,y,z,parent,leading_branch\n0,0,0,0,,\n1,0,0,1.5,0,\n2,0.5,0,2,1,1\n")
    >>> g = reference_from_csv(path)
    >>> [(e.source, e.target) for e in g.edges], g.nodes[2].leading_branch, g.root
    ([(0, 1), (1, 2)], 1, 0)
    """
    p = Path(path)
    if p.stat().st_size > _MAX_TABLE_BYTES:
        raise ReferenceFormatError(f"{what} {p} is larger than a hand-made reference table can be")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ReferenceFormatError(f"{what} {p} is not a UTF-8 text table") from None
    try:
        dialect = csv.Sniffer().sniff(text.splitlines()[0] if text else "", delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    rows = list(csv.DictReader(io.StringIO(text), dialect=dialect))
    header = {(h or "").strip().lower() for h in (rows[0].keys() if rows else [])}
    missing = [c for c in ("id", "x", "y", "z", "parent") if c not in header]
    if missing:
        raise ReferenceFormatError(f"{what} {p}: the header row needs columns id, x, y, z, parent (missing: {', '.join(missing)})")
    nodes, parents, seen = [], {}, set()
    for line, raw in enumerate(rows, start=2):
        row = {(k or "").strip().lower(): (v or "").strip() for k, v in raw.items()}
        nid = int(_number(row["id"], "id", line, what, integer=True))
        if nid in seen:
            raise ReferenceFormatError(f"{what} line {line}: node id {nid} is not unique")
        seen.add(nid)
        xyz = tuple(_number(row[c], c, line, what) for c in ("x", "y", "z"))
        lb_text = row.get("leading_branch", "")
        lb = int(_number(lb_text, "leading_branch", line, what, integer=True)) if lb_text else 0
        kind = row.get("kind", "") or ("trunk" if lb <= 0 else "branch")
        radius = _number(row["radius"], "radius", line, what) if row.get("radius") else None
        if row["parent"] not in ("", "-1"):
            parents[nid] = int(_number(row["parent"], "parent", line, what, integer=True))
        try:
            nodes.append(Node(id=nid, xyz=xyz, kind=kind, leading_branch=lb if lb > 0 else None, radius=radius))
        except ValidationError as err:
            raise ReferenceFormatError(f"{what} line {line}: {_validation_line(err)}") from None
    roots = [n.id for n in nodes if n.id not in parents]
    if len(roots) != 1:
        raise ReferenceFormatError(f"{what} {p}: exactly one row needs an empty parent (the root), found {len(roots)}")
    pos = {n.id: n.xyz for n in nodes}
    for child, parent in parents.items():
        if parent not in pos:
            raise ReferenceFormatError(f"{what} {p}: node {child} has parent {parent}, which is not a node id")
    edges = [Edge(source=a, target=b, length=math.dist(pos[a], pos[b])) for b, a in parents.items()]
    try:
        return TreeGraph(root=roots[0], nodes=nodes, edges=edges)
    except ValidationError as err:
        raise ReferenceFormatError(f"{what} {p}: {_validation_line(err)}") from None


def load_labels(path: str | Path, what: str = "labels") -> np.ndarray:
    """Read a label file (``.npy``, ``.npz`` with ``labels``, or a PLY/LAS with a ``label`` field).

    Returns
    -------
    ndarray of int64, shape (n,)

    Raises
    ------
    ReferenceFormatError
        Missing or unreadable file, no label array, or codes that are not label codes.
    """
    p = Path(path)
    if not p.is_file():
        raise ReferenceFormatError(f"{what} file not found: {p}")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(p, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                if "labels" not in z.files:
                    raise ReferenceFormatError(f"{what} {p} has no array named 'labels' (it has: {', '.join(z.files) or 'none'})")
                arr = z["labels"]
        else:
            from treeskel.io import read  # the reader raises CloudReadError on bad clouds

            cloud = read(p)
            if "label" not in cloud.extra:
                raise ReferenceFormatError(f"{what} {p} has no per-point 'label' field")
            arr = cloud.extra["label"]
    except TreeskelError as err:
        if isinstance(err, ReferenceFormatError):
            raise
        raise ReferenceFormatError(f"{what} {p}: {err}") from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        raise ReferenceFormatError(f"{what} {p} could not be read: {err}") from None
    except ImportError:
        raise ReferenceFormatError(f"{what} {p}: reading point clouds needs treeskel.io.read") from None
    return check_labels(arr, f"{what} {p}")
