"""Stage 6a': the branch's cross-section around every voxel, from a circle fitted across its local axis.

The Table 1 features are ratios of covariance eigenvalues and relative neighbour counts: they say
how line-like or plane-like the wood is, not how thick. A branch is major by its radius (on the
synthetic trees: at least 10 mm, shoots at most 7 mm), and between 7 and 12 mm those features
barely change, while a scan's density and holes change them a lot. So around every query the
points within ``radius`` are projected onto the plane across their principal axis and a circle is
fitted there (Kasa's algebraic fit, reweighted twice against points off the circle: fringe and the
bark of a neighbouring twig). Three numbers per radius go to the branch forest:

``circle_radius_<r>``
    the fitted radius, m (capped at 0.2 m);
``circle_residual_<r>``
    mean distance of the points to the circle over the radius (0 on clean bark, large in a tangle of
    twigs or a sheet of fringe);
``circle_cover_<r>``
    the share of 12 sectors of the circle holding a point within 3 mm of it (a scan sees one side of a
    branch: the fit's radius from a quarter arc is less sure than from the whole round).

On held-out synthetic trees the first forest's voxel accuracy went from 97.06 to 98.06 % with these
at 3 and 4.5 cm (16 training trees, 100-tree forests; on the held-out tree with half its bark in holes
and 1M points from 90.8 to 95.9 %). Where fewer than 8 points lie within the radius (clouds sparser
than about 1.5 cm) no circle is fitted and the columns are 0, which the forest learnt from sparse
twig ends and fringe: on such clouds it calls more of the wood minor (README).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> a, z = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(0, 0.3, 4000)
>>> bark = np.c_[0.012 * np.cos(a), 0.012 * np.sin(a), z]
>>> f = circle_features(bark[:3], bark, np.ones(len(bark)), 0.03)
>>> round(float(f[0, 0]), 3), bool(f[0, 1] < 0.1), float(f[0, 2])
(0.012, True, 1.0)
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from treeskel.stages.grid import VoxelHash, _eig3, _lookup, eigenvector3

#: Columns per radius, in order.
KINDS = ("circle_radius", "circle_residual", "circle_cover")
#: Edge of the voxels at whose centroids the circles are fitted, m (each point takes its voxel's
#: values): the branch forests' own voxel by default, and fixed, so the columns mean the same
#: whatever ``predict_voxel`` a job uses.
GRID = 0.02
_SECTORS = 12
_INLIER = 0.003
_MIN_SCALE = 0.002
_MAX_RADIUS = 0.2


def feature_names(radii) -> tuple[str, ...]:
    """Column names of :func:`compute` for ``radii`` (m), e.g. ``circle_radius_3``."""
    return tuple(f"{k}_{100 * r:g}" for r in radii for k in KINDS)


@nb.njit(cache=True)
def _neighbours(qx, qy, qz, pts, cstart, cend, tkeys, tvals, bits, origin, cell, dims, r2):
    """Indices of the points within sqrt(r2) of the query (the 27 cubes around it)."""
    ci = int(math.floor((qx - origin[0]) / cell))
    cj = int(math.floor((qy - origin[1]) / cell))
    ck = int(math.floor((qz - origin[2]) / cell))
    cells = np.full(27, -1, np.int64)
    nc = 0
    total = 0
    for a in range(ci - 1, ci + 2):
        for b in range(cj - 1, cj + 2):
            for c in range(ck - 1, ck + 2):
                if 0 <= a < dims[0] and 0 <= b < dims[1] and 0 <= c < dims[2]:
                    cid = _lookup(tkeys, tvals, (a * dims[1] + b) * dims[2] + c, bits)
                    if cid >= 0:
                        cells[nc] = cid
                        nc += 1
                        total += cend[cid] - cstart[cid]
    out = np.empty(total, np.int64)
    m = 0
    for k in range(nc):
        for p in range(cstart[cells[k]], cend[cells[k]]):
            dx, dy, dz = pts[p, 0] - qx, pts[p, 1] - qy, pts[p, 2] - qz
            if dx * dx + dy * dy + dz * dz <= r2:
                out[m] = p
                m += 1
    return out[:m]


@nb.njit(cache=True)
def _kasa(u, v, w):
    """Weighted algebraic circle fit u^2 + v^2 + D u + E v + F = 0: centre and radius (radius 0: none)."""
    zz = u * u + v * v
    a00, a01, a02 = (w * u * u).sum(), (w * u * v).sum(), (w * u).sum()
    a11, a12, a22 = (w * v * v).sum(), (w * v).sum(), w.sum()
    b0, b1, b2 = -(w * u * zz).sum(), -(w * v * zz).sum(), -(w * zz).sum()
    # Cramer's rule on the 3x3 normal equations; a (nearly) singular system, points on one line, fits none
    d = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    if not abs(d) > 1e-12 * a00 * a11 * a22:
        return 0.0, 0.0, 0.0
    dd = (b0 * (a11 * a22 - a12 * a12) - a01 * (b1 * a22 - a12 * b2) + a02 * (b1 * a12 - a11 * b2)) / d
    ee = (a00 * (b1 * a22 - a12 * b2) - b0 * (a01 * a22 - a12 * a02) + a02 * (a01 * b2 - b1 * a02)) / d
    ff = (a00 * (a11 * b2 - b1 * a12) - a01 * (a01 * b2 - b1 * a02) + b0 * (a01 * a12 - a11 * a02)) / d
    cu, cv = -dd / 2.0, -ee / 2.0
    rr = cu * cu + cv * cv - ff
    return (cu, cv, math.sqrt(rr)) if rr > 0 else (0.0, 0.0, 0.0)


@nb.njit(parallel=True, cache=True)
def _circle_kernel(q, pts, w, cstart, cend, tkeys, tvals, bits, origin, cell, dims, r2):
    nq = q.shape[0]
    out = np.zeros((nq, 3))
    for i in nb.prange(nq):
        idx = _neighbours(q[i, 0], q[i, 1], q[i, 2], pts, cstart, cend, tkeys, tvals, bits, origin, cell, dims, r2)
        m = len(idx)
        d = np.empty((m, 3))
        wp = np.empty(m)
        for k in range(m):
            d[k, 0] = pts[idx[k], 0] - q[i, 0]
            d[k, 1] = pts[idx[k], 1] - q[i, 1]
            d[k, 2] = pts[idx[k], 2] - q[i, 2]
            wp[k] = w[idx[k]]
        sw = wp.sum()
        if sw < 8:
            continue
        # the neighbourhood's principal axis, and a plane across it
        mx, my, mz = (wp * d[:, 0]).sum() / sw, (wp * d[:, 1]).sum() / sw, (wp * d[:, 2]).sum() / sw
        c00 = (wp * d[:, 0] * d[:, 0]).sum() / sw - mx * mx
        c01 = (wp * d[:, 0] * d[:, 1]).sum() / sw - mx * my
        c02 = (wp * d[:, 0] * d[:, 2]).sum() / sw - mx * mz
        c11 = (wp * d[:, 1] * d[:, 1]).sum() / sw - my * my
        c12 = (wp * d[:, 1] * d[:, 2]).sum() / sw - my * mz
        c22 = (wp * d[:, 2] * d[:, 2]).sum() / sw - mz * mz
        l1 = _eig3(c00, c01, c02, c11, c12, c22)[0]
        ax, ay, az = eigenvector3(c00, c01, c02, c11, c12, c22, l1)
        # e: the coordinate axis least parallel to the principal one, made orthogonal to it
        if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
            ex, ey, ez = 1.0 - ax * ax, 0.0 - ax * ay, 0.0 - ax * az
        elif abs(ay) <= abs(az):
            ex, ey, ez = 0.0 - ay * ax, 1.0 - ay * ay, 0.0 - ay * az
        else:
            ex, ey, ez = 0.0 - az * ax, 0.0 - az * ay, 1.0 - az * az
        en = math.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex / en, ey / en, ez / en
        fx, fy, fz = ay * ez - az * ey, az * ex - ax * ez, ax * ey - ay * ex
        u = d[:, 0] * ex + d[:, 1] * ey + d[:, 2] * ez
        v = d[:, 0] * fx + d[:, 1] * fy + d[:, 2] * fz
        # three fits, the later two down-weighting points off the circle (fringe, a neighbouring twig's
        # bark) beyond 1.5 times the mean residual, or the bark's own roughness of 2 mm
        weight = wp
        rad = mean_res = cu = cv = 0.0
        res = np.zeros(m)
        for _ in range(3):
            fu, fv, fr = _kasa(u, v, weight)
            if fr <= 0:
                break  # a refit that fails keeps the fit before it
            cu, cv, rad = fu, fv, fr
            res = np.abs(np.sqrt((u - cu) ** 2 + (v - cv) ** 2) - rad)
            mean_res = (wp * res).sum() / sw
            weight = wp / np.maximum(1.0, res / max(1.5 * mean_res, _MIN_SCALE))
        if rad <= 0:
            continue
        sectors = np.zeros(_SECTORS, np.bool_)
        near = res < _INLIER
        angle = np.arctan2(v[near] - cv, u[near] - cu)
        for a in angle:
            sectors[int((a + math.pi) / (2 * math.pi) * _SECTORS) % _SECTORS] = True
        out[i, 0] = min(rad, _MAX_RADIUS)
        out[i, 1] = mean_res / max(rad, 1e-3)
        out[i, 2] = sectors.sum() / _SECTORS
    return out


def circle_features(query: np.ndarray, points: np.ndarray, weights: np.ndarray, radius: float) -> np.ndarray:
    """Fitted radius, relative residual and sector cover of the points within ``radius`` of each query.

    Parameters
    ----------
    query : ndarray of shape (q, 3)
    points : ndarray of shape (n, 3)
    weights : ndarray of shape (n,)
        Points each one stands for.
    radius : float
        Neighbourhood radius, m.

    Returns
    -------
    ndarray of shape (q, 3)
        Zeros where fewer than 8 points (by weight) lie within ``radius`` or no circle fits.
    """
    query = np.ascontiguousarray(query, dtype=np.float64)
    if len(query) == 0 or len(points) == 0:
        return np.zeros((len(query), 3))
    grid = VoxelHash(points, radius)
    w_sorted = np.ascontiguousarray(np.asarray(weights, dtype=np.float64)[grid.order])
    qorder = grid.query_order(query)
    out_sorted = _circle_kernel(
        np.ascontiguousarray(query[qorder]), grid.sorted_xyz, w_sorted, grid.cell_start, grid.cell_end,
        grid.tkeys, grid.tvals, grid.bits, grid.origin, grid.cell, grid.dims, radius * radius,
    )
    out = np.empty_like(out_sorted)
    out[qorder] = out_sorted
    return out
