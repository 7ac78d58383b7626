"""Reading evaluation inputs: graph JSON files and label files, with one-line errors.

Label files: ``.npy`` (one integer array), ``.npz`` (an array named ``labels``), or a point cloud
(PLY, LAS/LAZ) with a per-point ``label`` field, read with :func:`treeskel.io.read`.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from treeskel.errors import ReferenceFormatError, TreeskelError
from treeskel.evaluate.points import check_labels
from treeskel.schema.graph import TreeGraph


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
