"""The result of one pipeline run and how it is written to disk.

:meth:`Result.save` writes the files the service returns:

- ``graph.json``: the :class:`~treeskel.schema.TreeGraph` (input frame, levelling transform, node
  radii, branch ``segments`` and ``trunk`` diameters when the geometry ran).
- ``labels.npy``: one int32 label code per input point, in input order (:mod:`treeskel.labels`).
- ``result.json``: the :class:`~treeskel.schema.RunReport` (parameters, models, counts, warnings, timings).
- ``pruning.json``: the :class:`~treeskel.schema.PruningReport` (scored cuts), when the result has one.
- ``labels.ply`` and ``labels.laz``: the input cloud with a ``label`` field, for CloudCompare.
- ``preview.png`` (three views: points by label, skeleton, cuts) and ``scene.glb`` (glTF 2.0 binary:
  points with label colours and a branch id, skeleton lines, cut markers), with ``pictures=True``.

The cloud exports and the pictures need the input cloud.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from treeskel.cloud import Cloud
from treeskel.errors import CloudWriteError
from treeskel.schema import PruningReport, RunReport, TreeGraph

#: Every file :meth:`Result.save` can write.
FILES = ("graph.json", "labels.npy", "result.json", "pruning.json", "labels.ply", "labels.laz", "preview.png", "scene.glb")
#: The pictures, written only with ``pictures=True``.
PICTURES = ("preview.png", "scene.glb")


@dataclass(frozen=True, eq=False)
class Result:
    """Graph, per-point labels and run report of :func:`treeskel.pipeline.run`.

    Attributes
    ----------
    graph : TreeGraph
        The skeleton in the input cloud's coordinates.
    labels : ndarray of shape (n,), int32
        Label code per input point.
    report : RunReport
    pruning : PruningReport or None
        Pruning candidates (:func:`treeskel.pruning.find_candidates`); empty, with a warning, when
        the graph could not be measured.

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> from treeskel.cloud import Cloud
    >>> from treeskel.schema import PruningReport, RunReport, TreeGraph
    >>> g = TreeGraph(root=0, nodes=[{"id": 0, "xyz": (0, 0, 0), "kind": "trunk"}], edges=[])
    >>> r = Result(g, np.zeros(2, np.int32), RunReport(treeskel_version="0", parameters={}, n_input_points=2))
    >>> sorted(p.name for p in r.save(tempfile.mkdtemp(), Cloud(np.zeros((2, 3))), pictures=False).values())
    ['graph.json', 'labels.laz', 'labels.npy', 'labels.ply', 'result.json']
    """

    graph: TreeGraph
    labels: np.ndarray
    report: RunReport
    pruning: PruningReport | None = None

    def save(self, outdir: str | Path, cloud: Cloud | None = None, *, pictures: bool = True) -> dict[str, Path]:
        """Write the result files into ``outdir`` (created if needed); returns name -> path.

        Parameters
        ----------
        outdir : str or Path
        cloud : Cloud, optional
            The input cloud. The PLY/LAZ exports and the pictures need it; without it only the JSON
            and NPY files are written.
        pictures : bool
            Also write ``preview.png`` and ``scene.glb`` (about 2 s for a 1M-point tree).
        """
        from treeskel import io  # the readers/writers are heavier than the result models

        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "graph.json": out / "graph.json",
            "labels.npy": out / "labels.npy",
            "result.json": out / "result.json",
        }
        paths["graph.json"].write_text(self.graph.model_dump_json(indent=1))
        np.save(paths["labels.npy"], np.asarray(self.labels, np.int32))
        paths["result.json"].write_text(json.dumps(self.report.model_dump(mode="json"), indent=1))
        if self.pruning is not None:
            paths["pruning.json"] = out / "pruning.json"
            paths["pruning.json"].write_text(self.pruning.model_dump_json(indent=1))
        if cloud is not None:
            if len(cloud) != len(self.labels):
                raise CloudWriteError(f"cloud has {len(cloud)} points but the result labels {len(self.labels)}")
            fields = {"label": np.asarray(self.labels, np.int32)}
            for name in ("labels.ply", "labels.laz"):
                io.write(cloud, out / name, fields=fields)
                paths[name] = out / name
            if pictures:
                from treeskel.render import glb, png  # matplotlib is only needed here

                paths["preview.png"] = Path(png.render(cloud.xyz, self.labels, self.graph, out / "preview.png", cuts=self.pruning))
                paths["scene.glb"] = Path(glb.export(cloud.xyz, self.labels, self.graph, out / "scene.glb", cuts=self.pruning))
        return paths
