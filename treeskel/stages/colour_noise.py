"""Stage 4: the colour-noise random forest (CIELAB, paper) for clouds with colour.

Photogrammetric fringe around thin branches takes the colour of the sky behind them. Features per
point: its CIELAB L*, a*, b* (paper), the difference from the mean colour of its 3 cm and 10 cm
voxels (a fringe point is off-colour for its place, a pale bark patch is not), and two geometric
context values, the neighbour count and surface variation at 4 cm (fringe floats off the bark).

Examples
--------
>>> import numpy as np
>>> lab = rgb_to_lab(np.array([[255, 255, 255], [0, 0, 0]], dtype=np.uint8))
>>> (np.round(lab, 1) + 0.0).tolist()
[[100.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
"""

from __future__ import annotations

import numpy as np

from treeskel.stages import forest
from treeskel.stages.features import moments_at
from treeskel.stages.grid import voxel_centroids

FEATURE_NAMES = (
    "L", "a", "b",
    "dL_3", "da_3", "db_3",
    "dL_10", "da_10", "db_10",
    "neighbours_4", "surface_variation_4",
)  # fmt: skip

_D65 = np.array([0.95047, 1.0, 1.08883])
_RGB_TO_XYZ = np.array(
    [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]]
)


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB (uint8, 0-255) to CIELAB (D65), float32 of shape (n, 3)."""
    c = np.asarray(rgb, dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    t = (lin @ _RGB_TO_XYZ.T) / _D65
    f = np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)
    lab = np.c_[116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])]
    return lab.astype(np.float32)


def features(xyz: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Colour-noise feature matrix, shape (n, len(FEATURE_NAMES)), float32."""
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.zeros((len(xyz), len(FEATURE_NAMES)), dtype=np.float32)
    if len(xyz) == 0:
        return out
    lab = rgb_to_lab(rgb)
    out[:, 0:3] = lab
    for k, size in enumerate((0.03, 0.10)):
        _, counts, inverse = voxel_centroids(xyz, size)
        for ch in range(3):
            mean = np.bincount(inverse, weights=lab[:, ch]) / counts
            out[:, 3 + 3 * k + ch] = lab[:, ch] - mean[inverse]
    count, l1, l2, l3, _ = moments_at(xyz, 0.04, 0.01)
    total = l1 + l2 + l3
    out[:, 9] = count
    out[:, 10] = l3 / np.where(total > 0, total, 1.0)
    return out


def classify(model, xyz: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Boolean mask, True for colour noise; ``model``'s class 1 is noise."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    return forest.predict(model, features(xyz, rgb)) == 1
