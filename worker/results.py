"""Writing a pipeline result to storage: the library's files plus a LAS export, and their ETags."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np


def save_result(result, cloud, workdir: Path, storage, prefix: str) -> dict[str, str]:
    """Save ``result`` (a ``treeskel.result.Result``) under ``prefix``; returns file name -> ETag (content hash)."""
    from treeskel import io

    result.save(workdir, cloud, pictures=True)  # preview.png and scene.glb are served by the API
    if not (workdir / "labels.las").exists():
        io.write(cloud, workdir / "labels.las", fields={"label": np.asarray(result.labels, np.int32)})
    etags = {}
    for item in sorted(workdir.iterdir()):
        digest = hashlib.sha256()
        with open(item, "rb") as f:
            while block := f.read(1 << 20):
                digest.update(block)
        etags[item.name] = digest.hexdigest()[:32]
    storage.put_dir(workdir, prefix)
    return etags
