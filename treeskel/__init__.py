"""treeskel: skeletons, point labels and pruning candidates for point clouds of orchard trees.

The public API is small and lives in a few modules:

- :mod:`treeskel.io`: :func:`treeskel.io.read` and :func:`treeskel.io.write` for PLY, LAS/LAZ and XYZ text.
- :mod:`treeskel.cloud`: :class:`treeskel.cloud.Cloud`, the one in-memory point cloud type.
- :mod:`treeskel.synth`: synthetic orchard trees with ground truth.
- :mod:`treeskel.evaluate`: the method paper's node/edge/point metrics.
- :mod:`treeskel.pipeline`: :func:`treeskel.pipeline.run`, cloud in, tree graph and labels out.
- :mod:`treeskel.schema` and :mod:`treeskel.params`: the pydantic result and parameter models.

Every error the library raises on purpose is a :class:`treeskel.errors.TreeskelError`.

This module imports nothing heavy so that the service can import the models cheaply.
"""

__version__ = "0.1.0"
