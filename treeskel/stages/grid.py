"""Voxel hashing and compiled fixed-radius neighbourhood sums shared by the pre-processing stages.

A :class:`VoxelHash` sorts points by the cube (edge ``cell``) they fall in and keeps an
open-addressing hash table from cube key to the run of sorted points in it, so a radius query only
visits the 27 cubes around the query point. :func:`radius_moments` accumulates, for every query
point, the weighted count, mean and covariance of the points within a radius, in parallel compiled
loops; large radii are evaluated on voxel centroids (see :func:`voxel_centroids`) with the number of
represented points as weight, which keeps the cost per query bounded at any radius.

Examples
--------
>>> import numpy as np
>>> xyz = np.random.default_rng(0).random((1000, 3))
>>> w, l1, l2, l3, nz = radius_moments(xyz, xyz, np.ones(1000), 0.2)
>>> bool((w >= 1).all())
True
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def _slot(key, bits):
    return np.int64((np.uint64(key) * np.uint64(11400714819323198485)) >> np.uint64(64 - bits))


@nb.njit(cache=True)
def _build_table(keys, bits):
    size = 1 << bits
    tkeys = np.full(size, -1, dtype=np.int64)
    tvals = np.full(size, -1, dtype=np.int64)
    mask = size - 1
    for i in range(keys.shape[0]):
        s = _slot(keys[i], bits)
        while tkeys[s] != -1:
            s = (s + 1) & mask
        tkeys[s] = keys[i]
        tvals[s] = i
    return tkeys, tvals


@nb.njit(cache=True, inline="always")
def _lookup(tkeys, tvals, key, bits):
    mask = tkeys.shape[0] - 1
    s = _slot(key, bits)
    while True:
        k = tkeys[s]
        if k == key:
            return tvals[s]
        if k == -1:
            return -1
        s = (s + 1) & mask


def table_bits(n: int) -> int:
    """Bits of a hash table with at least twice ``n`` slots (load factor <= 0.5)."""
    return max(4, int(math.ceil(math.log2(max(2 * n, 2)))))


class VoxelHash:
    """Points bucketed by cube of edge ``cell``; cube runs found through a hash table.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
    cell : float
        Cube edge; a radius query with radius <= ``cell`` visits the 27 cubes around the point.
    origin : ndarray of shape (3,), optional
        Grid origin (defaults to the minimum corner minus one cell).
    """

    def __init__(self, xyz: np.ndarray, cell: float, origin: np.ndarray | None = None) -> None:
        xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        self.cell = float(cell)
        self.origin = xyz.min(axis=0) - cell if origin is None else np.asarray(origin, dtype=np.float64)
        ijk = np.floor((xyz - self.origin) / cell).astype(np.int64)
        # Room for queries a few cells outside the points' box.
        self.dims = ijk.max(axis=0) + 8 if len(ijk) else np.ones(3, dtype=np.int64)
        keys = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        self.order = np.argsort(keys, kind="stable")
        skeys = keys[self.order]
        starts = np.flatnonzero(np.r_[True, skeys[1:] != skeys[:-1]]) if len(skeys) else np.zeros(0, np.int64)
        self.cell_keys = skeys[starts]
        self.cell_start = starts.astype(np.int64)
        self.cell_end = np.r_[starts[1:], len(skeys)].astype(np.int64)
        self.bits = table_bits(len(self.cell_keys))
        self.tkeys, self.tvals = _build_table(self.cell_keys, self.bits)
        self.sorted_xyz = xyz[self.order]

    def query_order(self, query: np.ndarray) -> np.ndarray:
        """An order of ``query`` by the cube each lies in: queries visited so keep the neighbour runs in cache."""
        qijk = np.floor((query - self.origin) / self.cell).astype(np.int64)
        return np.argsort((qijk[:, 0] * self.dims[1] + qijk[:, 1]) * self.dims[2] + qijk[:, 2], kind="stable")


@nb.njit(cache=True, inline="always")
def _eig3(c00, c01, c02, c11, c12, c22):
    """Eigenvalues (descending) and |z| of the smallest one's eigenvector of a symmetric 3x3 matrix."""
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    q = (c00 + c11 + c22) / 3.0
    p2 = (c00 - q) ** 2 + (c11 - q) ** 2 + (c22 - q) ** 2 + 2.0 * p1
    if p2 <= 1e-30 * (q * q + 1e-300):
        return q, q, q, 1.0
    p = math.sqrt(p2 / 6.0)
    b00 = (c00 - q) / p
    b11 = (c11 - q) / p
    b22 = (c22 - q) / p
    b01 = c01 / p
    b02 = c02 / p
    b12 = c12 / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    r = min(1.0, max(-1.0, r))
    phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    e2 = 3.0 * q - e1 - e3
    return e1, max(e2, 0.0), max(e3, 0.0), abs(eigenvector3(c00, c01, c02, c11, c12, c22, e3)[2])


@nb.njit(cache=True, inline="always")
def eigenvector3(c00, c01, c02, c11, c12, c22, lam):
    """Unit eigenvector of a symmetric 3x3 matrix for its eigenvalue ``lam``: the best conditioned cross
    product of two rows of (C - lam I); (0, 0, 1) when all of them vanish."""
    a00 = c00 - lam
    a11 = c11 - lam
    a22 = c22 - lam
    x0 = c01 * c12 - c02 * a11
    y0 = c02 * c01 - a00 * c12
    z0 = a00 * a11 - c01 * c01
    x1 = c01 * a22 - c02 * c12
    y1 = c02 * c02 - a00 * a22
    z1 = a00 * c12 - c01 * c02
    x2 = a11 * a22 - c12 * c12
    y2 = c12 * c02 - c01 * a22
    z2 = c01 * c12 - a11 * c02
    n0 = x0 * x0 + y0 * y0 + z0 * z0
    n1 = x1 * x1 + y1 * y1 + z1 * z1
    n2 = x2 * x2 + y2 * y2 + z2 * z2
    if n0 >= n1 and n0 >= n2:
        if n0 <= 0:
            return 0.0, 0.0, 1.0
        n = math.sqrt(n0)
        return x0 / n, y0 / n, z0 / n
    if n1 >= n2:
        n = math.sqrt(n1)
        return x1 / n, y1 / n, z1 / n
    n = math.sqrt(n2)
    return x2 / n, y2 / n, z2 / n


@nb.njit(parallel=True, cache=True)
def _moments_kernel(q, pts, w, cstart, cend, tkeys, tvals, bits, origin, cell, dims, r2):
    nq = q.shape[0]
    out = np.zeros((nq, 5))
    for i in nb.prange(nq):
        qx = q[i, 0]
        qy = q[i, 1]
        qz = q[i, 2]
        ci = int(math.floor((qx - origin[0]) / cell))
        cj = int(math.floor((qy - origin[1]) / cell))
        ck = int(math.floor((qz - origin[2]) / cell))
        sw = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sxx = 0.0
        sxy = 0.0
        sxz = 0.0
        syy = 0.0
        syz = 0.0
        szz = 0.0
        for a in range(ci - 1, ci + 2):
            if a < 0 or a >= dims[0]:
                continue
            for b in range(cj - 1, cj + 2):
                if b < 0 or b >= dims[1]:
                    continue
                for c in range(ck - 1, ck + 2):
                    if c < 0 or c >= dims[2]:
                        continue
                    cid = _lookup(tkeys, tvals, (a * dims[1] + b) * dims[2] + c, bits)
                    if cid < 0:
                        continue
                    for p in range(cstart[cid], cend[cid]):
                        dx = pts[p, 0] - qx
                        dy = pts[p, 1] - qy
                        dz = pts[p, 2] - qz
                        if dx * dx + dy * dy + dz * dz <= r2:
                            wp = w[p]
                            sw += wp
                            sx += wp * dx
                            sy += wp * dy
                            sz += wp * dz
                            sxx += wp * dx * dx
                            sxy += wp * dx * dy
                            sxz += wp * dx * dz
                            syy += wp * dy * dy
                            syz += wp * dy * dz
                            szz += wp * dz * dz
        out[i, 0] = sw
        if sw > 0:
            mx = sx / sw
            my = sy / sw
            mz = sz / sw
            l1, l2, l3, nz = _eig3(
                sxx / sw - mx * mx, sxy / sw - mx * my, sxz / sw - mx * mz,
                syy / sw - my * my, syz / sw - my * mz, szz / sw - mz * mz,
            )
            out[i, 1] = l1
            out[i, 2] = l2
            out[i, 3] = l3
            out[i, 4] = nz
        else:
            out[i, 4] = 1.0
    return out


def radius_moments(
    query: np.ndarray, points: np.ndarray, weights: np.ndarray, radius: float, grid: VoxelHash | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted count and covariance eigen-structure of the points within ``radius`` of each query.

    Parameters
    ----------
    query : ndarray of shape (q, 3)
    points : ndarray of shape (n, 3)
    weights : ndarray of shape (n,)
        Weight of each point (1, or the number of points a voxel centroid stands for).
    radius : float
    grid : VoxelHash, optional
        A hash of ``points`` with ``cell >= radius`` (built when not given).

    Returns
    -------
    count, l1, l2, l3, normal_z : ndarrays of shape (q,)
        Weighted neighbour count (the query itself included when it is one of the points), the
        covariance eigenvalues l1 >= l2 >= l3 (m^2), and |z| of the smallest eigenvalue's vector.

    Examples
    --------
    >>> import numpy as np
    >>> line = np.c_[np.linspace(0, 1, 101), np.zeros(101), np.zeros(101)]
    >>> w, l1, l2, l3, nz = radius_moments(line[50:51], line, np.ones(101), 0.1)
    >>> int(w[0]), bool(l2[0] < 1e-12)
    (21, True)
    """
    if grid is None or grid.cell < radius:
        grid = VoxelHash(points, radius)
    w_sorted = np.ascontiguousarray(np.asarray(weights, dtype=np.float64)[grid.order])
    qorder = grid.order if query is points else grid.query_order(query)
    out_sorted = _moments_kernel(
        np.ascontiguousarray(query[qorder], dtype=np.float64), grid.sorted_xyz, w_sorted, grid.cell_start,
        grid.cell_end, grid.tkeys, grid.tvals, grid.bits, grid.origin, grid.cell, grid.dims, radius * radius,
    )
    out = np.empty_like(out_sorted)
    out[qorder] = out_sorted
    return out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4]


def voxel_centroids(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid and point count of every occupied cube of edge ``size``, and each point's cube.

    Returns
    -------
    centroids : ndarray of shape (v, 3)
    counts : ndarray of shape (v,), float64
    inverse : ndarray of shape (n,), int64
        Index of the cube of each input point.

    Examples
    --------
    >>> import numpy as np
    >>> c, w, inv = voxel_centroids(np.array([[0.01, 0, 0], [0.02, 0, 0], [0.5, 0, 0]]), 0.1)
    >>> w.tolist(), inv.tolist()
    ([2.0, 1.0], [0, 0, 1])
    """
    ijk = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.astype(np.int64).ravel()
    counts = np.bincount(inverse).astype(np.float64)
    centroids = np.empty((len(counts), 3))
    for d in range(3):
        centroids[:, d] = np.bincount(inverse, weights=xyz[:, d]) / counts
    return centroids, counts, inverse


@nb.njit(parallel=True, cache=True)
def _knn_mean_kernel(pts, cstart, cend, tkeys, tvals, bits, origin, cell, dims, k):
    n = pts.shape[0]
    out = np.empty(n)
    exact = np.zeros(n, dtype=np.bool_)
    for i in nb.prange(n):
        best = np.full(k, np.inf)
        qx = pts[i, 0]
        qy = pts[i, 1]
        qz = pts[i, 2]
        ci = int(math.floor((qx - origin[0]) / cell))
        cj = int(math.floor((qy - origin[1]) / cell))
        ck = int(math.floor((qz - origin[2]) / cell))
        for a in range(ci - 1, ci + 2):
            for b in range(cj - 1, cj + 2):
                for c in range(ck - 1, ck + 2):
                    if a < 0 or b < 0 or c < 0 or a >= dims[0] or b >= dims[1] or c >= dims[2]:
                        continue
                    cid = _lookup(tkeys, tvals, (a * dims[1] + b) * dims[2] + c, bits)
                    if cid < 0:
                        continue
                    for p in range(cstart[cid], cend[cid]):
                        if p == i:
                            continue
                        dx = pts[p, 0] - qx
                        dy = pts[p, 1] - qy
                        dz = pts[p, 2] - qz
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best[k - 1]:
                            j = k - 1
                            while j > 0 and best[j - 1] > d2:
                                best[j] = best[j - 1]
                                j -= 1
                            best[j] = d2
        # Anything outside the 27 cubes is at least one cube edge away.
        exact[i] = best[k - 1] <= cell * cell
        s = 0.0
        for j in range(k):
            s += math.sqrt(best[j])
        out[i] = s / k
    return out, exact


def knn_mean_distance(xyz: np.ndarray, k: int, cell: float = 0.02) -> np.ndarray:
    """Mean distance of every point to its ``k`` nearest other points (exact).

    Compiled search over the 27 cubes of edge ``cell`` around each point; the few points whose k-th
    neighbour may lie farther (sparse or isolated points) are answered by a k-d tree.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import cKDTree
    >>> pts = np.random.default_rng(0).random((3000, 3)) * 0.3
    >>> d, _ = cKDTree(pts).query(pts, 9)
    >>> bool(np.allclose(knn_mean_distance(pts, 8), d[:, 1:].mean(axis=1)))
    True
    """
    from scipy.spatial import cKDTree

    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    if len(xyz) <= k:
        return np.full(len(xyz), np.inf)
    grid = VoxelHash(xyz, cell)
    mean_sorted, exact_sorted = _knn_mean_kernel(
        grid.sorted_xyz, grid.cell_start, grid.cell_end, grid.tkeys, grid.tvals, grid.bits, grid.origin,
        grid.cell, grid.dims, k,
    )
    mean = np.empty(len(xyz))
    mean[grid.order] = mean_sorted
    exact = np.empty(len(xyz), dtype=bool)
    exact[grid.order] = exact_sorted
    rest = np.flatnonzero(~exact)
    if len(rest):
        d, _ = cKDTree(xyz).query(xyz[rest], k + 1, workers=-1)
        mean[rest] = d[:, 1:].mean(axis=1)
    return mean
