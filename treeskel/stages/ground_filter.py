"""Stage 3: the ground/tree random forest.

Features per point (levelled frame): the height above the ground plane (paper), the height above the
lowest point of its 0.25 m and 1 m x/y column (the plane is one plane; a meadow undulates), and the
verticality (paper), surface variation and linearity of its 8 cm and 15 cm neighbourhoods (grass is
rough, bark is smooth, the stem base is vertical). Points higher than ``GroundFilterParams
.max_height`` above the plane are tree without asking the forest, which keeps the forest to the
band where the question is open. By default the forest classifies 1 cm voxels (mean feature rows;
``predict_voxel``), which is about three times fewer rows than points; 0 classifies every point.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = features(np.c_[rng.uniform(-1, 1, (500, 2)), rng.uniform(0, 0.02, 500)])
>>> X.shape == (500, len(FEATURE_NAMES))
True
"""

from __future__ import annotations

import numpy as np

from treeskel.params import GroundFilterParams
from treeskel.stages import forest
from treeskel.stages.branch_classifier import voxel_rows
from treeskel.stages.features import moments_at

FEATURE_NAMES = (
    "height", "height_above_column_min_25", "height_above_column_min_100",
    "verticality_8", "surface_variation_8", "linearity_8",
    "verticality_15", "surface_variation_15", "linearity_15",
)  # fmt: skip


def _above_column_min(xyz: np.ndarray, size: float) -> np.ndarray:
    ij = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / size).astype(np.int64)
    _, col = np.unique(ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1], return_inverse=True)
    col = col.ravel()
    zmin = np.full(col.max() + 1, np.inf)
    np.minimum.at(zmin, col, xyz[:, 2])
    return xyz[:, 2] - zmin[col]


def features(xyz: np.ndarray) -> np.ndarray:
    """Ground/tree feature matrix, shape (n, len(FEATURE_NAMES)), float32, of levelled points."""
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.zeros((len(xyz), len(FEATURE_NAMES)), dtype=np.float32)
    if len(xyz) == 0:
        return out
    out[:, 0] = xyz[:, 2]
    out[:, 1] = _above_column_min(xyz, 0.25)
    out[:, 2] = _above_column_min(xyz, 1.0)
    for k, (radius, grid) in enumerate(((0.08, 0.02), (0.15, 0.0375))):
        _, l1, l2, l3, nz = moments_at(xyz, radius, grid)
        total = np.where(l1 + l2 + l3 > 0, l1 + l2 + l3, 1.0)
        out[:, 3 + 3 * k] = 1.0 - nz
        out[:, 4 + 3 * k] = l3 / total
        out[:, 5 + 3 * k] = np.where(l1 > 0, (l1 - l2) / np.where(l1 > 0, l1, 1.0), 1.0)
    return out


def band_features(xyz: np.ndarray, params: GroundFilterParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the points the forest is asked about (the rest are tree) and their features.

    Neighbourhoods see the points up to 0.3 m above the band, so features at the band's top edge
    do not depend on where the band was cut. Training and classification both use this function.
    """
    params = params or GroundFilterParams()
    cand = np.flatnonzero(xyz[:, 2] <= params.max_height)
    ctx = np.flatnonzero(xyz[:, 2] <= params.max_height + 0.3)
    if len(cand) == 0:
        return cand, np.zeros((0, len(FEATURE_NAMES)), np.float32)
    return cand, features(xyz[ctx])[np.searchsorted(ctx, cand)]


def classify(model, xyz: np.ndarray, params: GroundFilterParams | None = None) -> np.ndarray:
    """Boolean mask, True for ground, of levelled points; ``model``'s class 1 is ground.

    With ``params.predict_voxel > 0`` the forest classifies voxels (mean feature rows, as in
    training) and every point takes its voxel's class.
    """
    params = params or GroundFilterParams()
    is_ground = np.zeros(len(xyz), dtype=bool)
    cand, X = band_features(xyz, params)
    if len(cand):
        rows, inverse = voxel_rows(xyz[cand], X, params.predict_voxel)
        is_ground[cand] = (forest.predict(model, rows) == 1)[inverse]
    return is_ground
