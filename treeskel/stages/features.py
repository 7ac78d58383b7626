"""Stage 6a: the 20 multi-scale geometric features of the paper's Table 1.

Eigen-features follow CloudCompare's definitions, with l1 >= l2 >= l3 the eigenvalues of the
neighbourhood covariance (spherical neighbourhood of radius r, the point itself included):

============================  ===========================================
PCA1, PCA2                    l1 / (l1+l2+l3), l2 / (l1+l2+l3)
omnivariance                  (l1 l2 l3)^(1/3)  (raw eigenvalues, m^2)
linearity, planarity          (l1 - l2) / l1, (l2 - l3) / l1
surface variation             l3 / (l1+l2+l3)
normal change rate            l3 / (l1+l2+l3)  (CloudCompare's curvature of that name; the same
                              formula as surface variation, kept because the paper lists both)
verticality                   1 - |n_z|, n the eigenvector of l3
number of neighbours          points within r; by default divided by (r / spacing)^2, the
                              cloud's own sampling density (``normalise_counts``), so sparse and
                              dense clouds give the same values (raw counts: the paper's)
cylinder distance             distance to the trunk cylinder's axis minus its radius (negative
                              inside), 0 for every point when no trunk was found
============================  ===========================================

Beyond Table 1, ``circle_radii`` adds the branch's cross-section at each of those radii
(:mod:`treeskel.stages.cross_section`: fitted radius, residual and sector cover, three columns per
radius after the 20), evaluated at the centroids of 2 cm voxels (:data:`~treeskel.stages.cross_section.GRID`).

Scaling: a radius is evaluated on voxel centroids of edge ``grid`` (``BranchClassifierParams
.feature_grids``, default r/4 from 4 cm on, the 5 mm subsample itself at 2 cm), each centroid
weighted by the points it stands for, so counts and covariances keep the full density while a query
visits about 50 centroids at every radius. Each point takes the value of its voxel's centroid.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0, 1, 2001)
>>> line = np.c_[t, np.zeros_like(t), np.zeros_like(t)]
>>> f = compute(line, radii=(0.02, 0.04, 0.08, 0.15), grids=(0, 0, 0, 0), cylinder=None)
>>> names = list(FEATURE_NAMES)
>>> round(float(f[1000, names.index("linearity_2")]), 3), round(float(f[1000, names.index("planarity_8")]), 3)
(1.0, 0.0)
"""

from __future__ import annotations

import numpy as np

from treeskel.stages import cross_section
from treeskel.stages.grid import radius_moments, voxel_centroids

FEATURE_NAMES = (
    "neighbours_2", "neighbours_4", "neighbours_8", "neighbours_15",
    "pca1_2", "pca1_4", "pca1_8",
    "pca2_2", "pca2_8",
    "omnivariance_2", "omnivariance_4", "omnivariance_8", "omnivariance_15",
    "linearity_2", "linearity_4",
    "verticality_15",
    "planarity_8",
    "normal_change_rate_8",
    "surface_variation_8",
    "cylinder_distance",
)  # fmt: skip

#: Bumped whenever a feature's definition changes; recorded with every model, and a model of another
#: version is refused (``treeskel train --if-missing`` retrains it): a definition can change under the
#: same feature name.
FEATURES_VERSION = 3


def feature_names(normalise_counts: bool = True, circle_radii=()) -> tuple[str, ...]:
    """Column names of :func:`compute`; relative counts are named ``relative_neighbours_<r>``, the
    cross-section columns follow (:func:`treeskel.stages.cross_section.feature_names`)."""
    names = FEATURE_NAMES
    if normalise_counts:
        names = tuple(f"relative_{n}" if n.startswith("neighbours_") else n for n in FEATURE_NAMES)
    return names + cross_section.feature_names(circle_radii)


def count_scale(xyz: np.ndarray, k: int = 8) -> float:
    """The cloud's sampling spacing: the median over its points of the mean distance to the k nearest."""
    from treeskel.stages.grid import knn_mean_distance

    if len(xyz) <= k:
        return 1.0
    d = knn_mean_distance(xyz, k)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if len(d) else 1.0


def moments_at(xyz: np.ndarray, radius: float, grid: float) -> tuple[np.ndarray, ...]:
    """Neighbour count, eigenvalues and normal |z| per point at ``radius``, on a ``grid`` voxel level.

    ``grid = 0`` uses the points themselves. Returns five arrays of shape (n,).

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.random.default_rng(0).random((5000, 3))
    >>> c0 = moments_at(xyz, 0.2, 0)[0]
    >>> c1 = moments_at(xyz, 0.2, 0.05)[0]
    >>> bool(abs(c0.mean() / c1.mean() - 1) < 0.1)
    True
    """
    if grid <= 0:
        return radius_moments(xyz, xyz, np.ones(len(xyz)), radius)
    centroids, weights, inverse = voxel_centroids(xyz, grid)
    return tuple(a[inverse] for a in radius_moments(centroids, centroids, weights, radius))


def cylinder_distance(xyz: np.ndarray, cylinder) -> np.ndarray:
    """Distance of each point to the cylinder's axis minus its radius (negative inside); zeros without one."""
    if cylinder is None:
        return np.zeros(len(xyz))
    rel = xyz - np.asarray(cylinder.point)
    axis = np.asarray(cylinder.axis)
    radial = rel - np.outer(rel @ axis, axis)
    return np.linalg.norm(radial, axis=1) - cylinder.radius


def compute(
    xyz: np.ndarray,
    radii: tuple[float, float, float, float] = (0.02, 0.04, 0.08, 0.15),
    grids: tuple[float, float, float, float] = (0.0, 0.01, 0.02, 0.0375),
    cylinder=None,
    progress=None,
    normalise_counts: bool = False,
    circle_radii=(),
) -> np.ndarray:
    """The Table 1 feature matrix, shape (n, 20 + 3 * len(circle_radii)), float32, columns in
    :func:`feature_names` order.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Levelled coordinates (z up) of the subsampled tree points.
    radii : four floats
        The 2, 4, 8 and 15 cm radii of the paper (in that order).
    grids : four floats
        Voxel edge each radius is evaluated on (0: the points themselves).
    cylinder : object with ``point``, ``axis``, ``radius``, or None
        The trunk cylinder, for ``cylinder_distance``.
    progress : callable(float), optional
        Called with the fraction done.
    normalise_counts : bool
        Multiply each neighbour count by ``(spacing / r)^2`` (:func:`count_scale`): about the
        share of a flat disc of radius r that is filled, independent of how densely the cloud was
        sampled (on a twig thinner than r it falls with the twig's radius). False: raw counts
        (CloudCompare, paper).
    circle_radii : floats
        Neighbourhood radii of the cross-section columns, m; empty: Table 1 alone (paper).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.zeros((len(xyz), len(FEATURE_NAMES) + 3 * len(circle_radii)), dtype=np.float32)
    if len(xyz) == 0:
        return out
    spacing = count_scale(xyz) if normalise_counts else None
    col = {name: i for i, name in enumerate(FEATURE_NAMES)}
    tags = ("2", "4", "8", "15")
    for level, (tag, radius, grid) in enumerate(zip(tags, radii, grids, strict=True)):
        count, l1, l2, l3, nz = moments_at(xyz, radius, grid)
        total = l1 + l2 + l3
        safe_total = np.where(total > 0, total, 1.0)
        safe_l1 = np.where(l1 > 0, l1, 1.0)
        values = {
            "neighbours": count if spacing is None else count * (spacing / radius) ** 2,
            "pca1": np.where(total > 0, l1 / safe_total, 1.0),
            "pca2": l2 / safe_total,
            "omnivariance": np.cbrt(l1 * l2 * l3),
            "linearity": np.where(l1 > 0, (l1 - l2) / safe_l1, 1.0),
            "planarity": (l2 - l3) / safe_l1,
            "surface_variation": l3 / safe_total,
            "normal_change_rate": l3 / safe_total,
            "verticality": 1.0 - nz,
        }
        for kind, value in values.items():
            name = f"{kind}_{tag}"
            if name in col:
                out[:, col[name]] = value
        if progress is not None:
            progress((level + 1) / 5)
    out[:, col["cylinder_distance"]] = cylinder_distance(xyz, cylinder)
    if len(circle_radii):
        query, _, inverse = voxel_centroids(xyz, cross_section.GRID)
        weights = np.ones(len(xyz))
        for k, radius in enumerate(circle_radii):
            start = len(FEATURE_NAMES) + 3 * k
            out[:, start : start + 3] = cross_section.circle_features(query, xyz, weights, radius)[inverse]
    if progress is not None:
        progress(1.0)
    return out
