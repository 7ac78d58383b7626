"""Robust circle fits to branch and trunk cross-sections.

A scan or a photogrammetric cloud often sees a branch from one side only and has holes, so a
centroid-based radius is biased. :func:`fit_circle` samples three-point circles (RANSAC), keeps the
consensus, refines it by a Huber-weighted geometric least-squares fit and reports how much of the
circumference the inliers cover. When that coverage is too small to trust the curvature (an arc
under ~90 degrees), :func:`width_radius` gives a coverage-aware fallback: the half-width of the
points across their widest direction, which is exact for any coverage of 180 degrees or more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np


@dataclass(frozen=True)
class CircleFit:
    """Result of :func:`fit_circle`: centre (2,), radius, RMS residual, inlier count and arc coverage."""

    centre: np.ndarray
    radius: float
    rms: float
    n_inliers: int
    coverage_deg: float


def _circumcircles(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k, 2) and radii (k,) of the circles through point triples; nan when collinear."""
    ax, ay = p1[:, 0], p1[:, 1]
    bx, by = p2[:, 0], p2[:, 1]
    cx, cy = p3[:, 0], p3[:, 1]
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    centres = np.stack([ux, uy], axis=1)
    radii = np.hypot(ax - ux, ay - uy)
    bad = np.abs(d) < 1e-15
    radii[bad] = np.nan
    return centres, radii


def _coverage(uv: np.ndarray, centre: np.ndarray, bins: int = 24) -> float:
    ang = np.arctan2(uv[:, 1] - centre[1], uv[:, 0] - centre[0])
    occupied = np.unique(np.floor((ang + np.pi) / (2 * np.pi) * bins).astype(int) % bins)
    return float(len(occupied) * 360.0 / bins)


@nb.njit(cache=True)
def _refine_kernel(u, v, cx, cy, r, huber, iterations):  # pragma: no cover - compiled
    n = len(u)
    for _ in range(iterations):
        sxx = sxy = syy = sx = sy = sw = g0 = g1 = g2 = 0.0
        for k in range(n):
            dx, dy = u[k] - cx, v[k] - cy
            dist = max(np.sqrt(dx * dx + dy * dy), 1e-12)
            res = dist - r
            a = abs(res)
            w = 1.0 if a <= huber else huber / max(a, 1e-15)
            jx, jy = -dx / dist, -dy / dist  # d res / d (cx, cy); d res / d r = -1
            sxx += w * jx * jx
            sxy += w * jx * jy
            syy += w * jy * jy
            sx += w * jx
            sy += w * jy
            sw += w
            g0 += w * jx * res
            g1 += w * jy * res
            g2 += w * res
        # normal equations [[sxx, sxy, -sx], [sxy, syy, -sy], [-sx, -sy, sw]] step = [-g0, -g1, g2]
        a00, a01, a02 = sxx + 1e-12, sxy, -sx
        a11, a12, a22 = syy + 1e-12, -sy, sw + 1e-12
        b0, b1, b2 = -g0, -g1, g2
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if det == 0.0 or not np.isfinite(det):
            break
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        s0 = (c00 * b0 + c01 * b1 + c02 * b2) / det
        s1 = (c01 * b0 + c11 * b1 + c12 * b2) / det
        s2 = (c02 * b0 + c12 * b1 + c22 * b2) / det
        cx, cy, r = cx + s0, cy + s1, r + s2
        if max(abs(s0), abs(s1), abs(s2)) < 1e-7:
            break
    return cx, cy, abs(r)


def _refine(uv: np.ndarray, centre: np.ndarray, radius: float, huber: float, iterations: int = 10):
    """Gauss-Newton on geometric distances with Huber weights (IRLS), the 3x3 normal equations solved
    by their adjugate. Compiled: a cross-section has tens to hundreds of points, where a numpy
    iteration is all call overhead (two fits per node, some 4,000 at 2M input points, took 1.3 s)."""
    u = np.ascontiguousarray(uv[:, 0], dtype=np.float64)
    v = np.ascontiguousarray(uv[:, 1], dtype=np.float64)
    cx, cy, r = _refine_kernel(u, v, float(centre[0]), float(centre[1]), float(radius), float(huber), iterations)
    return np.array([cx, cy]), r


def fit_circle(
    uv: np.ndarray,
    *,
    tolerance: float = 0.003,
    relative_tolerance: float = 0.1,
    max_radius: float = 1.0,
    iterations: int = 64,
    seed: int = 0,
    max_points: int = 600,
) -> CircleFit | None:
    """Fit a circle to 2-D cross-section points, robust to outliers, holes and one-sided coverage.

    Parameters
    ----------
    uv : ndarray of shape (m, 2)
        Points projected into the plane normal to the branch axis, metres.
    tolerance, relative_tolerance : float
        A point is an inlier when its distance to the circle is under
        ``max(tolerance, relative_tolerance * w)``, ``w`` the half-width of the points.
    max_radius : float
        Circles larger than this are rejected (a near-straight arc fits any huge circle).
    iterations : int
        Number of three-point samples.
    seed : int
        Seed of the sampler: the same input and seed give the same fit.
    max_points : int
        Larger inputs are thinned by a fixed-seed random subset first.

    Returns
    -------
    CircleFit or None
        None when fewer than 5 points are given or no plausible circle exists.

    Examples
    --------
    >>> t = np.linspace(0, np.pi, 60)  # a half circle of radius 5 cm
    >>> fit = fit_circle(np.c_[0.05 * np.cos(t), 0.05 * np.sin(t)])
    >>> round(fit.radius, 4), fit.coverage_deg >= 150
    (0.05, True)
    """
    uv = np.asarray(uv, dtype=float)
    if len(uv) < 5:
        return None
    rng = np.random.default_rng(seed)
    if len(uv) > max_points:
        uv = uv[np.sort(rng.choice(len(uv), max_points, replace=False))]
    origin = uv.mean(axis=0)
    uv = uv - origin
    m = len(uv)
    triples = rng.integers(0, m, size=(iterations, 3))
    triples = triples[(triples[:, 0] != triples[:, 1]) & (triples[:, 0] != triples[:, 2]) & (triples[:, 1] != triples[:, 2])]
    if len(triples) == 0:
        return None
    centres, radii = _circumcircles(uv[triples[:, 0]], uv[triples[:, 1]], uv[triples[:, 2]])
    # The tolerance scales with the data's own width, never with a hypothesis' radius: otherwise
    # huge circles would win by swallowing everything within their wide band.
    width = width_radius(uv) or 0.0
    tol = max(tolerance, relative_tolerance * width)
    # An arc narrower than ~60 degrees cannot pin its curvature; cap the radius accordingly.
    r_cap = min(max_radius, 4.0 * max(width, tolerance))
    ok = np.isfinite(radii) & (radii < r_cap) & (radii > 1e-4)
    if not ok.any():
        return None
    centres, radii = centres[ok], radii[ok]
    dist = np.linalg.norm(uv[None, :, :] - centres[:, None, :], axis=2)
    res = np.abs(dist - radii[:, None])
    # MSAC score: truncated squared residuals, so ties between equal inlier counts go to the tighter fit.
    cost = np.minimum(res, tol).__pow__(2).sum(axis=1)
    best = int(np.argmin(cost))
    mask = res[best] < tol
    if mask.sum() < 5:
        return None
    c, r = _refine(uv[mask], centres[best], radii[best], huber=tol / 2)
    # One re-selection with the refined circle, then a final refinement.
    d = np.hypot(*(uv - c).T)
    mask = np.abs(d - r) < tol
    if mask.sum() < 5 or not (1e-4 < r < r_cap):
        return None
    c, r = _refine(uv[mask], c, r, huber=tol / 2)
    if not (1e-4 < r < r_cap):
        return None
    res = np.hypot(*(uv[mask] - c).T) - r
    return CircleFit(
        centre=c + origin,
        radius=float(r),
        rms=float(np.sqrt(np.mean(res**2))),
        n_inliers=int(mask.sum()),
        coverage_deg=_coverage(uv[mask], c),
    )


def width_radius(uv: np.ndarray, low: float = 2.0, high: float = 98.0) -> float | None:
    """Half the robust extent of cross-section points along their widest direction.

    Exact for any arc of 180 degrees or more and an underestimate below; a fallback when a circle
    fit cannot be trusted.

    Examples
    --------
    >>> t = np.linspace(0, np.pi, 200)
    >>> round(width_radius(np.c_[0.04 * np.cos(t), 0.04 * np.sin(t)], 0, 100), 3)
    0.04
    """
    uv = np.asarray(uv, dtype=float)
    if len(uv) < 3:
        return None
    centred = uv - uv.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    proj = centred @ vecs[:, -1]
    lo, hi = np.percentile(proj, [low, high])
    return float((hi - lo) / 2)


def plane_basis(axis: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) spanning the plane normal to ``axis``, chosen deterministically."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    return np.stack([u, v])


def fit_ellipse(uv: np.ndarray) -> tuple[np.ndarray, float, float] | None:
    """Direct least-squares ellipse fit (Fitzgibbon; the numerically stable Halir-Flusser form).

    Returns the centre (2,) and the two semi-axes (a >= b), or None when the conic is not an ellipse.
    Trunks are slightly elliptical; a circle fit to an ellipse seen over part of its circumference
    is biased by the part that is missing, the ellipse's ``a + b`` (twice its mean radius) is not.

    Examples
    --------
    >>> t = np.linspace(0, 1.4 * np.pi, 300)
    >>> c, a, b = fit_ellipse(np.c_[0.11 * np.cos(t) + 1, 0.09 * np.sin(t)])
    >>> round(a, 3), round(b, 3), round(float(c[0]), 3)
    (0.11, 0.09, 1.0)
    """
    uv = np.asarray(uv, dtype=float)
    if len(uv) < 6:
        return None
    origin = uv.mean(axis=0)
    scale = float(np.abs(uv - origin).max()) or 1.0
    x, y = ((uv - origin) / scale).T
    d1 = np.column_stack([x * x, x * y, y * y])
    d2 = np.column_stack([x, y, np.ones_like(x)])
    s1, s2, s3 = d1.T @ d1, d1.T @ d2, d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
    except np.linalg.LinAlgError:
        return None
    m = s1 + s2 @ t
    m = np.array([m[2] / 2, -m[1], m[0] / 2])
    vals, vecs = np.linalg.eig(m)
    vecs = np.real(vecs)
    cond = 4 * vecs[0] * vecs[2] - vecs[1] ** 2
    ok = np.flatnonzero(cond > 0)
    if len(ok) == 0:
        return None
    a1 = vecs[:, ok[0]]
    A, B, C = a1
    D, E, F = t @ a1
    den = B * B - 4 * A * C
    if den >= 0:
        return None
    cx = (2 * C * D - B * E) / den
    cy = (2 * A * E - B * D) / den
    # value of the conic at the centre gives the scale of the axes
    f0 = A * cx * cx + B * cx * cy + C * cy * cy + D * cx + E * cy + F
    lam = np.linalg.eigvalsh(np.array([[A, B / 2], [B / 2, C]]))
    if f0 == 0 or np.any(-f0 / lam <= 0):
        return None
    axes = np.sqrt(-f0 / lam) * scale
    return np.array([cx, cy], dtype=float) * scale + origin, float(axes.max()), float(axes.min())
