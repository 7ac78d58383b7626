"""Stage 5: statistical outlier removal and removal of components disconnected from the tree.

SOR (as in PCL/CloudCompare): the mean distance of each point to its ``sor_neighbours`` nearest
neighbours; points beyond the global mean + ``sor_std_ratio`` standard deviations go.

Components: occupied cubes of edge ``component_gap / 2`` are linked to every occupied cube up to two
steps away (so points closer than the gap are always linked; points up to ~1.7 gaps apart may be),
by a compiled union-find over a cube hash table. The component holding the most trunk points (points
near the trunk cylinder, else the largest component) is the tree; other components stay when they
have at least ``min_component_points`` points (a branch cut off by a hole is still tree), or when
they come within ``fragment_distance`` of the kept ones (a twig piece beyond a hole; 0 gives the
paper's plain removal). The rest, specks floating away from the tree, go.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> tree = np.c_[np.zeros(3000), np.zeros(3000), np.linspace(0, 3, 3000)]
>>> speck = np.array([[2.0, 2.0, 2.0], [2.001, 2.0, 2.0]])
>>> keep = connected_to_tree(np.r_[tree, speck], gap=0.03, min_points=200)
>>> int(keep.sum())
3000
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from treeskel.params import OutlierParams
from treeskel.stages.grid import VoxelHash, _lookup, knn_mean_distance


def statistical_outliers(
    xyz: np.ndarray, neighbours: int = 16, std_ratio: float = 3.0, mean_distance: np.ndarray | None = None
) -> np.ndarray:
    """Boolean mask, True for statistical outliers.

    ``mean_distance`` (each point's mean distance to its ``neighbours`` nearest) is computed when
    not given.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.r_[np.random.default_rng(0).random((2000, 3)) * 0.1, [[5.0, 5.0, 5.0]]]
    >>> np.flatnonzero(statistical_outliers(pts)).tolist()
    [2000]
    """
    n = len(xyz)
    if n <= neighbours:
        return np.zeros(n, dtype=bool)
    mean = knn_mean_distance(xyz, neighbours) if mean_distance is None else mean_distance
    return mean > mean.mean() + std_ratio * mean.std()


@nb.njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@nb.njit(cache=True)
def _union_cubes(cell_keys, tkeys, tvals, bits, dims):
    v = cell_keys.shape[0]
    parent = np.arange(v)
    for i in range(v):
        key = cell_keys[i]
        c = key % dims[2]
        b = (key // dims[2]) % dims[1]
        a = key // (dims[1] * dims[2])
        for da in range(-2, 3):
            for db in range(-2, 3):
                for dc in range(-2, 3):
                    # Visit each unordered pair once: only "forward" offsets.
                    if da < 0 or (da == 0 and (db < 0 or (db == 0 and dc <= 0))):
                        continue
                    aa, bb, cc = a + da, b + db, c + dc
                    if aa < 0 or bb < 0 or cc < 0 or aa >= dims[0] or bb >= dims[1] or cc >= dims[2]:
                        continue
                    j = _lookup(tkeys, tvals, (aa * dims[1] + bb) * dims[2] + cc, bits)
                    if j >= 0:
                        ri = _find(parent, i)
                        rj = _find(parent, j)
                        if ri != rj:
                            parent[max(ri, rj)] = min(ri, rj)
    for i in range(v):
        parent[i] = _find(parent, i)
    return parent


def components(xyz: np.ndarray, gap: float) -> np.ndarray:
    """Component id (0..k-1, by first appearance of the cube order) of every point at a linking gap."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    grid = VoxelHash(xyz, gap / 2)
    root = _union_cubes(grid.cell_keys, grid.tkeys, grid.tvals, grid.bits, grid.dims)
    _, comp_of_cube = np.unique(root, return_inverse=True)
    comp_sorted = np.repeat(comp_of_cube.ravel(), grid.cell_end - grid.cell_start)
    comp = np.empty(len(xyz), dtype=np.int64)
    comp[grid.order] = comp_sorted
    return comp


def connected_to_tree(
    xyz: np.ndarray,
    gap: float = 0.03,
    min_points: int = 200,
    trunk_mask: np.ndarray | None = None,
    fragment_distance: float = 0.0,
) -> np.ndarray:
    """Boolean mask, True for points kept: the tree's component, every component of ``min_points``+,
    and smaller ones within ``fragment_distance`` of those (twig pieces cut off by holes).

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
    gap : float
    min_points : int
    trunk_mask : ndarray of shape (n,), bool, optional
        Points known to be trunk; the component with most of them is the tree.
    fragment_distance : float
        0 drops every small component (the paper's behaviour).
    """
    comp = components(xyz, gap)
    if len(comp) == 0:
        return np.zeros(0, dtype=bool)
    sizes = np.bincount(comp)
    main = int(np.argmax(sizes))
    if trunk_mask is not None and trunk_mask.any():
        main = int(np.argmax(np.bincount(comp[trunk_mask], minlength=len(sizes))))
    keep_comp = sizes >= min_points
    keep_comp[main] = True
    keep = keep_comp[comp]
    small = np.flatnonzero(~keep)
    if fragment_distance > 0 and len(small):
        dist, _ = cKDTree(xyz[keep]).query(xyz[small], distance_upper_bound=fragment_distance, workers=-1)
        near = np.zeros(len(sizes), dtype=bool)
        near[np.unique(comp[small[np.isfinite(dist)]])] = True
        keep |= near[comp]
    return keep


@dataclass(frozen=True)
class OutlierResult:
    """Result of :func:`remove_outliers`.

    Attributes
    ----------
    keep : ndarray of shape (n,), bool
    n_statistical, n_disconnected : int
        Points removed by SOR and as disconnected components.
    gap : float
        The linking gap used (larger than ``component_gap`` on sparse clouds).
    """

    keep: np.ndarray
    n_statistical: int
    n_disconnected: int
    gap: float


def remove_outliers(
    xyz: np.ndarray, params: OutlierParams | None = None, trunk_mask: np.ndarray | None = None
) -> OutlierResult:
    """SOR, then disconnected components.

    On clouds sparser than the 5 mm subsample (TLS or mobile lidar at centimetre spacing) a 3 cm gap
    would cut the tree into dust: the gap is raised to ``adaptive_gap_factor`` times the median
    neighbour distance of the SOR step, and the fragment distance with it.
    """
    params = params or OutlierParams()
    if len(xyz) <= params.sor_neighbours:
        return OutlierResult(np.ones(len(xyz), dtype=bool), 0, 0, params.component_gap)
    mean = knn_mean_distance(xyz, params.sor_neighbours)
    sor = statistical_outliers(xyz, params.sor_neighbours, params.sor_std_ratio, mean)
    keep = ~sor
    gap = max(params.component_gap, params.adaptive_gap_factor * float(np.median(mean)))
    idx = np.flatnonzero(keep)
    tm = None if trunk_mask is None else trunk_mask[idx]
    fragment = params.fragment_distance * gap / params.component_gap
    conn = connected_to_tree(xyz[idx], gap, params.min_component_points, tm, fragment)
    keep[idx[~conn]] = False
    return OutlierResult(keep, int(sor.sum()), int((~conn).sum()), gap)
