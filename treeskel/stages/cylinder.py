"""The trunk cylinder: RANSAC on the lower stem, refined by robust least squares.

Used by the cylinder-distance feature (f20) and by the trunk stage. In the levelled frame:

1. Points ``band_low``..``band_high`` above the ground are cut into horizontal slices of
   ``slice_height``. In every slice a 2-D circle is fitted by RANSAC (vectorised batches of
   three-point circles from a fixed seed, radius within ``min_radius``..``max_radius``): a circle
   needs only an arc, so one-sided coverage and holes cost inliers, not the fit.
2. A 3-D line through the slice centres is chosen by RANSAC over pairs of slices (slices whose centre
   or radius disagree are a low branch or a sprout, and are dropped), then fitted by least squares.
3. Axis point, direction and radius are refined together by least squares with a soft-L1 loss on
   the band's points near the cylinder (residual: distance to the axis minus the radius).

A cylinder is returned only when enough slices agree and its tilt is at most ``max_tilt_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from treeskel.params import CylinderParams


@dataclass(frozen=True)
class TrunkCylinder:
    """A fitted trunk cylinder in the levelled frame.

    Attributes
    ----------
    point : ndarray of shape (3,)
        A point on the axis (at the middle height of the fitting band).
    axis : ndarray of shape (3,)
        Unit axis direction, z >= 0.
    radius : float
    n_inliers : int
        Band points within ``CylinderParams.inlier_distance`` of the surface.
    """

    point: np.ndarray
    axis: np.ndarray
    radius: float
    n_inliers: int

    def distance(self, xyz: np.ndarray) -> np.ndarray:
        """Distance of points to the axis minus the radius (negative inside)."""
        rel = np.asarray(xyz) - self.point
        radial = rel - np.outer(rel @ self.axis, self.axis)
        return np.linalg.norm(radial, axis=1) - self.radius


def _circle_ransac(xy: np.ndarray, params: CylinderParams, rng: np.random.Generator):
    """Best circle (cx, cy, r, inliers) of 2-D points, or None."""
    if len(xy) < 10:
        return None
    pts = xy if len(xy) <= 3000 else xy[rng.choice(len(xy), 3000, replace=False)]
    tri = pts[rng.integers(0, len(pts), size=(params.ransac_iterations, 3))]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = 2 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    ok = np.abs(d) > 1e-12
    a, b, c, d = a[ok], b[ok], c[ok], d[ok]
    sa, sb, sc = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
    uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    r = np.hypot(a[:, 0] - ux, a[:, 1] - uy)
    ok = (r >= params.min_radius) & (r <= params.max_radius)
    if not ok.any():
        return None
    ux, uy, r = ux[ok], uy[ok], r[ok]
    dist = np.abs(np.hypot(pts[:, None, 0] - ux, pts[:, None, 1] - uy) - r)
    score = (dist <= params.ransac_tolerance).sum(axis=0)
    i = int(np.argmax(score))
    return ux[i], uy[i], r[i], int(score[i])


def _line_through(centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = centres.mean(axis=0)
    if len(centres) < 2:
        return mean, np.array([0.0, 0.0, 1.0])
    _, _, vt = np.linalg.svd(centres - mean, full_matrices=False)
    axis = vt[0] if vt[0, 2] >= 0 else -vt[0]
    return mean, axis


def fit_trunk(xyz: np.ndarray, params: CylinderParams | None = None, seed: int = 0) -> TrunkCylinder | None:
    """Fit the trunk cylinder to levelled tree points; None when no trunk is found.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Levelled coordinates (ground at z = 0).
    params : CylinderParams, optional
    seed : int

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> t, z = rng.uniform(0, np.pi, 5000), rng.uniform(0, 2, 5000)   # half of the stem seen
    >>> cyl = fit_trunk(np.c_[1 + 0.12 * np.cos(t), 2 + 0.12 * np.sin(t), z])
    >>> round(cyl.radius, 3), np.round(cyl.point[:2], 3).tolist(), round(float(cyl.axis[2]), 3)
    (0.12, [1.0, 2.0], 1.0)
    """
    params = params or CylinderParams()
    xyz = np.asarray(xyz, dtype=np.float64)
    rng = np.random.default_rng(seed)
    band = xyz[(xyz[:, 2] >= params.band_low) & (xyz[:, 2] <= params.band_high)]
    if len(band) < params.min_points:
        return None
    edges = np.arange(params.band_low, params.band_high + 1e-9, params.slice_height)
    circles = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sl = band[(band[:, 2] >= lo) & (band[:, 2] < hi)]
        fit = _circle_ransac(sl[:, :2], params, rng)
        if fit is not None and fit[3] >= 10:
            circles.append((fit[0], fit[1], 0.5 * (lo + hi), fit[2], fit[3]))
    if not circles:
        return None
    circ = np.array(circles)
    centres, radii = circ[:, :3], circ[:, 3]
    # Slice consensus: the line through two slices that most other slices agree with.
    best = np.zeros(len(circ), bool)
    best[int(np.argmax(circ[:, 4]))] = True
    for i in range(len(circ)):
        for j in range(i + 1, len(circ)):
            p, a = _line_through(centres[[i, j]])
            rel = centres - p
            off = np.linalg.norm(rel - np.outer(rel @ a, a), axis=1)
            r_ref = 0.5 * (radii[i] + radii[j])
            agree = (off <= max(params.ransac_tolerance * 3, 0.25 * r_ref)) & (np.abs(radii - r_ref) <= 0.3 * r_ref)
            if agree.sum() > best.sum() or (agree.sum() == best.sum() and circ[agree, 4].sum() > circ[best, 4].sum()):
                best = agree
    if best.sum() < min(params.min_slices, len(circ)):
        return None
    point, axis = _line_through(centres[best]) if best.sum() >= 3 else (centres[best].mean(0), np.array([0.0, 0, 1]))
    radius = float(np.median(radii[best]))
    zmid = 0.5 * (params.band_low + params.band_high)
    point = point + axis * (zmid - point[2]) / axis[2]
    # Robust joint refinement on the points near the first estimate.
    rel = band - point
    dist = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1) - radius
    near = band[np.abs(dist) <= max(3 * params.ransac_tolerance, 0.3 * radius)]
    if len(near) >= 20:
        sub = near if len(near) <= 20000 else near[rng.choice(len(near), 20000, replace=False)]

        def residual(q):
            a = np.array([q[2], q[3], 1.0]) / np.sqrt(1 + q[2] ** 2 + q[3] ** 2)
            r = sub - np.array([q[0], q[1], zmid])
            return np.linalg.norm(r - np.outer(r @ a, a), axis=1) - q[4]

        x0 = [point[0], point[1], axis[0] / axis[2], axis[1] / axis[2], radius]
        sol = least_squares(residual, x0, loss="soft_l1", f_scale=params.ransac_tolerance, max_nfev=50)
        q = sol.x
        if params.min_radius <= q[4] <= params.max_radius:
            point = np.array([q[0], q[1], zmid])
            axis = np.array([q[2], q[3], 1.0]) / np.sqrt(1 + q[2] ** 2 + q[3] ** 2)
            radius = float(q[4])
    if np.degrees(np.arccos(min(1.0, axis[2]))) > params.max_tilt_deg:
        return None
    cyl = TrunkCylinder(point, axis, radius, 0)
    n_in = int((np.abs(cyl.distance(band)) <= params.inlier_distance).sum())
    return TrunkCylinder(point, axis, radius, n_in)
