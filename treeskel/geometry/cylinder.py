"""A cylinder fitted to the points of a short piece of branch, for its axis where node centres are off it.

Node centres near a fork or a junction are means of oddly cut cross-sections (the trunk's shell takes
the side of a branch base facing the stem; a geodesic slice cuts a leaning branch obliquely), so a
line through them can be several degrees off the branch. The bark itself pins the axis: its points
lie at one distance from it. :func:`fit_cylinder` refines a first direction by robust least squares
on that distance (soft-L1, so a few points of a side shoot or of fringe do not pull the axis).

Examples
--------
>>> rng = np.random.default_rng(0)
>>> t, s = rng.uniform(0, 2 * np.pi, 800), rng.uniform(0, 0.25, 800)
>>> axis = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
>>> u, v = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 1.0]) / np.sqrt(2)
>>> bark = np.outer(s, axis) + 0.03 * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))
>>> fit = fit_cylinder(bark, np.array([1.0, 0.0, 0.8]))
>>> round(fit.radius, 3), round(float(abs(fit.direction @ axis)), 4)
(0.03, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from treeskel.geometry.circle import plane_basis


@dataclass(frozen=True)
class CylinderFit:
    """Result of :func:`fit_cylinder`: a point on the axis, its unit direction, radius and fit quality.

    ``residual`` is the median absolute distance of the points to the fitted surface, m.
    """

    point: np.ndarray
    direction: np.ndarray
    radius: float
    residual: float


def fit_cylinder(
    points: np.ndarray, direction: np.ndarray, *, tolerance: float = 0.004, max_points: int = 2000, seed: int = 0
) -> CylinderFit | None:
    """Fit a cylinder to ``points`` starting from an axis along ``direction`` through their mean.

    Parameters
    ----------
    points : ndarray of shape (m, 3)
        Bark points of one piece of branch, metres.
    direction : ndarray of shape (3,)
        First estimate of the axis direction (need not be unit); the result points the same way.
    tolerance : float
        Scale of the soft-L1 loss, m: residuals well beyond it count little.
    max_points : int
        Larger inputs are thinned by a fixed-seed random subset first.
    seed : int

    Returns
    -------
    CylinderFit or None
        None for fewer than 10 points or a degenerate direction.
    """
    p = np.asarray(points, float)
    d0 = np.asarray(direction, float)
    norm = float(np.linalg.norm(d0))
    if len(p) < 10 or norm < 1e-12:
        return None
    d0 = d0 / norm
    if len(p) > max_points:
        p = p[np.sort(np.random.default_rng(seed).choice(len(p), max_points, replace=False))]
    c0 = p.mean(axis=0)
    basis = plane_basis(d0)
    r0 = float(np.median(np.linalg.norm((p - c0) @ basis.T, axis=1)))

    def axis_of(x):
        d = d0 + x[0] * basis[0] + x[1] * basis[1]
        return c0 + x[2] * basis[0] + x[3] * basis[1], d / np.linalg.norm(d)

    def residual(x):
        c, d = axis_of(x)
        w = p - c
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1) - x[4]

    sol = least_squares(residual, [0.0, 0.0, 0.0, 0.0, r0], loss="soft_l1", f_scale=tolerance, max_nfev=200)
    point, d = axis_of(sol.x)
    return CylinderFit(point, d, float(sol.x[4]), float(np.median(np.abs(sol.fun))))
