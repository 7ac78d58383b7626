"""Stage 1: subsample to a true minimum spacing, remembering every input point's representative.

Method (exact spacing, one compiled pass): dart throwing restricted to the input points. Points are
visited in a fixed order; a point is kept unless an already kept point is closer than the minimum
spacing ``d``. Kept points are chained per cube of edge ``d`` (cube heads in a growing hash table),
so a test looks at the point's own cube first, where a conflict almost always is, and then at its
26 neighbours. Every pair of kept points is at least ``d`` apart, and every input point's
representative (itself when kept, else the first kept point found within ``d``) is closer than
``d``. The visiting order is fixed, so the result is deterministic; the pass is sequential because
splitting it between threads would make the result depend on scheduling. Points are visited in the
order of coarse cubes (ties in input order), which keeps the pass in cache.

Examples
--------
>>> import numpy as np
>>> xyz = np.random.default_rng(0).random((20000, 3)) * 0.2
>>> s = subsample(xyz)
>>> from scipy.spatial import cKDTree
>>> d, _ = cKDTree(xyz[s.index]).query(xyz[s.index], 2)
>>> bool(d[:, 1].min() >= 0.005), s.inverse.shape
(True, (20000,))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from treeskel.errors import ParameterError
from treeskel.params import SubsampleParams
from treeskel.stages.grid import _lookup, _slot


@dataclass(frozen=True)
class Subsample:
    """Result of :func:`subsample`.

    Attributes
    ----------
    index : ndarray of shape (m,), int64
        Indices of the kept points into the input, ascending.
    inverse : ndarray of shape (n,), int64
        For each input point, the position (0..m-1) of its representative in ``index``.
    """

    index: np.ndarray
    inverse: np.ndarray


@nb.njit(cache=True)
def _grow(tkeys, tvals, bits):
    """Rehash into a table twice as large (keeps the load factor under one half)."""
    nbits = bits + 1
    size = 1 << nbits
    mask = size - 1
    nkeys = np.full(size, -1, dtype=np.int64)
    nvals = np.full(size, -1, dtype=np.int64)
    for i in range(tkeys.shape[0]):
        if tkeys[i] != -1:
            s = _slot(tkeys[i], nbits)
            while nkeys[s] != -1:
                s = (s + 1) & mask
            nkeys[s] = tkeys[i]
            nvals[s] = tvals[i]
    return nkeys, nvals, nbits


@nb.njit(cache=True)
def _dart_throw(xyz, order, lo, d, dims):
    """Representative (an input index) of every input point; points visited in ``order``."""
    n = xyz.shape[0]
    bits = 16
    tkeys = np.full(1 << bits, -1, dtype=np.int64)
    tvals = np.full(1 << bits, -1, dtype=np.int64)
    used = 0
    nxt = np.full(n, -1, dtype=np.int64)
    rep = np.empty(n, dtype=np.int64)
    prev = -1
    d2 = d * d
    for t_i in range(n):
        i = order[t_i]
        x = xyz[i, 0]
        y = xyz[i, 1]
        z = xyz[i, 2]
        a = int(math.floor((x - lo[0]) / d)) + 1
        b = int(math.floor((y - lo[1]) / d)) + 1
        c = int(math.floor((z - lo[2]) / d)) + 1
        found = -1
        if prev >= 0:
            # The previous point's representative is the cheapest first guess.
            j = rep[prev]
            dx = xyz[j, 0] - x
            dy = xyz[j, 1] - y
            dz = xyz[j, 2] - z
            if dx * dx + dy * dy + dz * dz < d2:
                rep[i] = j
                prev = i
                continue
        for t in range(27):
            # t == 0 is the point's own cube; then the 26 others (u skips the centre, 13).
            u = 13 if t == 0 else (t - 1 if t <= 13 else t)
            key = ((a + u // 9 - 1) * dims[1] + (b + (u // 3) % 3 - 1)) * dims[2] + (c + u % 3 - 1)
            j = _lookup(tkeys, tvals, key, bits)
            while j >= 0:
                dx = xyz[j, 0] - x
                dy = xyz[j, 1] - y
                dz = xyz[j, 2] - z
                if dx * dx + dy * dy + dz * dz < d2:
                    found = j
                    break
                j = nxt[j]
            if found >= 0:
                break
        prev = i
        if found >= 0:
            rep[i] = found
            continue
        rep[i] = i
        key = (a * dims[1] + b) * dims[2] + c
        mask = tkeys.shape[0] - 1
        s = _slot(key, bits)
        while tkeys[s] != -1 and tkeys[s] != key:
            s = (s + 1) & mask
        if tkeys[s] == key:
            nxt[i] = tvals[s]
            tvals[s] = i
        else:
            tkeys[s] = key
            tvals[s] = i
            used += 1
            if 2 * used > tkeys.shape[0]:
                tkeys, tvals, bits = _grow(tkeys, tvals, bits)
    return rep


_COARSE = 8  # edge of the ordering cubes, in minimum spacings


@nb.njit(cache=True, parallel=True)
def _coarse_keys(xyz, lo, size):
    n = xyz.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in nb.prange(n):
        a = np.int64((xyz[i, 0] - lo[0]) / size)
        b = np.int64((xyz[i, 1] - lo[1]) / size)
        c = np.int64((xyz[i, 2] - lo[2]) / size)
        keys[i] = (a * 2097152 + b) * 2097152 + c
    return keys


def subsample(xyz: np.ndarray, params: SubsampleParams | None = None) -> Subsample:
    """Keep a subset of points at least ``params.min_spacing`` apart; map every point to a kept one.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
    params : SubsampleParams, optional

    Returns
    -------
    Subsample

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.c_[np.arange(0, 0.1, 0.001), np.zeros(100), np.zeros(100)]
    >>> s = subsample(xyz)
    >>> s.index[:3].tolist(), s.inverse[:7].tolist()
    ([0, 5, 10], [0, 0, 0, 0, 0, 1, 1])
    """
    params = params or SubsampleParams()
    d = params.min_spacing
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    n = len(xyz)
    if n == 0:
        return Subsample(np.zeros(0, np.int64), np.zeros(0, np.int64))
    if not np.isfinite(xyz).all():
        raise ParameterError("coordinates must be finite to subsample")
    lo = xyz.min(axis=0)
    dims = np.floor((xyz.max(axis=0) - lo) / d).astype(np.int64) + 3
    if float(dims[0]) * float(dims[1]) * float(dims[2]) > 2**62:
        raise ParameterError(f"cloud extent {np.ptp(xyz, axis=0).max():.0f} m is too large for a {d} m spacing")
    # Visiting the points in coarse-cube order keeps the hash table and coordinates the pass touches
    # in cache (about 4x faster on shuffled clouds); ties keep the input order, so it is deterministic.
    order = np.argsort(_coarse_keys(xyz, lo, d * _COARSE), kind="stable")
    rep_sorted = _dart_throw(np.ascontiguousarray(xyz[order]), np.arange(n), lo, d, dims)
    rep_of = np.empty(n, dtype=np.int64)
    rep_of[order] = order[rep_sorted]
    index = np.flatnonzero(rep_of == np.arange(n))
    position = np.full(n, -1, dtype=np.int64)
    position[index] = np.arange(len(index))
    return Subsample(index.astype(np.int64), position[rep_of])
