"""Trunk diameters at fixed heights above ground (0.5 m and 1.3 m, the forestry/orchard standards)."""

from __future__ import annotations

import numpy as np

from treeskel.geometry.circle import fit_circle, fit_ellipse, plane_basis
from treeskel.geometry.topology import Topology
from treeskel.schema import TrunkMeasures


def trunk_axis_at(topo: Topology, height: float, window: float) -> tuple[np.ndarray, np.ndarray] | None:
    """A point and unit direction of the trunk axis near ``height`` (PCA of trunk nodes within ``window``)."""
    t = np.flatnonzero(topo.is_trunk)
    if len(t) == 0:
        return None
    p = topo.pos[t]
    near = p[np.abs(p[:, 2] - height) <= window]
    if len(near) < 2:
        near = p[np.argsort(np.abs(p[:, 2] - height))[:3]]
    if len(near) < 2:
        return near[0], np.array([0.0, 0.0, 1.0])
    centre = near.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((near - centre).T))
    d = vecs[:, -1]
    if d[2] < 0:
        d = -d
    if d[2] < 0.5:  # a trunk leaning more than 60 degrees is a fit gone wrong; keep vertical
        d = np.array([0.0, 0.0, 1.0])
    return centre, d


def diameter_at(
    topo: Topology, xyz: np.ndarray, trunk_points: np.ndarray, height: float, *, half_slice: float,
    tolerance: float, max_radius: float, min_points: int, max_points: int,
) -> tuple[float | None, float | None]:
    """Diameter and RMS residual of the circle fit to trunk points in a slice at ``height``."""
    ax = trunk_axis_at(topo, height, window=0.4)
    if ax is None:
        return None, None
    centre, d = ax
    t = np.flatnonzero(topo.is_trunk)
    if topo.pos[t, 2].max() < height - half_slice or topo.pos[t, 2].min() > height + half_slice:
        return None, None
    p = xyz[trunk_points]
    # Slice perpendicular to the local axis; for a near-vertical trunk this is a horizontal slab.
    along = (p - centre) @ d
    target = (height - centre[2]) / max(d[2], 1e-6)
    sl = p[np.abs(along - target) <= half_slice]
    if len(sl) < min_points:
        return None, None
    uv = (sl - centre) @ plane_basis(d).T
    fit = fit_circle(uv, tolerance=tolerance, max_radius=max_radius, seed=int(round(height * 1000)),
                     max_points=max_points)
    if fit is None:
        return None, None
    # Refine on the circle's consensus with an ellipse: trunks are a few per cent elliptical, and a
    # circle fitted to an ellipse seen through a hole is pulled toward the side it sees.
    rr = np.hypot(*(uv - fit.centre).T)
    band = max(4 * tolerance, 0.1 * fit.radius)
    inl = np.abs(rr - fit.radius) < band
    ell = fit_ellipse(uv[inl])
    if ell is not None:
        c, a, b = ell
        ok = b / a >= 0.6 and np.linalg.norm(c - fit.centre) < 0.3 * fit.radius and abs(a + b - 2 * fit.radius) < 0.25 * fit.radius
        if ok:
            return float(a + b), fit.rms
    return 2.0 * fit.radius, fit.rms


def measure_trunk(topo: Topology, xyz: np.ndarray, node_of_point: np.ndarray, *, half_slice: float,
                  tolerance: float, max_radius: float, min_points: int, max_points: int) -> TrunkMeasures:
    """Trunk diameters at 0.5 m and 1.3 m above ground (levelled z), null where the trunk is absent."""
    trunk_idx = np.flatnonzero(topo.is_trunk)
    if len(trunk_idx) == 0:
        return TrunkMeasures()
    is_trunk_point = np.zeros(len(xyz), bool)
    ok = node_of_point >= 0
    is_trunk_point[ok] = topo.is_trunk[node_of_point[ok]]
    pts = np.flatnonzero(is_trunk_point)
    kw = dict(half_slice=half_slice, tolerance=tolerance, max_radius=max_radius, min_points=min_points,
              max_points=max_points)
    d05, rms05 = diameter_at(topo, xyz, pts, 0.5, **kw)
    d13, rms13 = diameter_at(topo, xyz, pts, 1.3, **kw)
    return TrunkMeasures(
        diameter_05=d05, diameter_13=d13, height=float(max(0.0, topo.pos[trunk_idx, 2].max())),
        fit_rms_05=rms05, fit_rms_13=rms13,
    )
