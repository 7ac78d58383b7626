"""Stage 8: branch nodes, by k-means over the major-branch points that are not trunk.

The paper runs k-means (Elkan) on the XYZ coordinates with 2 clusters per 100 occupied 1 cm
voxels; the cluster centres are the branch nodes. Two optional changes:

- ``chunk_points``: k-means costs about n * k per iteration and k grows with n, so one k-means
  over a big tree is quadratic. Cutting the points into spatial blocks (recursive halving along
  the longest side) and running k-means per block, with the same clusters per voxel, is linear.
- ``split_disconnected``: k-means ignores gaps, so one cluster may hold points of two branches
  that pass close to each other; such a cluster is split into its voxel-connected pieces.
- ``contract_radius``: on a thick branch, k-means on surface points makes patches around the bark
  whose centres lie on the surface, several side by side, so the graph runs in parallel strands
  with false forks. Clustering points that were first pulled towards the branch axis (each moved
  by the shift of the mean of its neighbourhood, a few times) makes clusters that are slices
  across the branch with centres near the axis. Clusters' points and the graph's gaps stay the
  original points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import diags
from scipy.spatial import cKDTree
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

from treeskel.params import NodeParams
from treeskel.stages.level_sets import level_set_clusters
from treeskel.stages.trunk import voxel_components


@dataclass(frozen=True)
class BranchClusters:
    """Clusters of the branch points.

    Attributes
    ----------
    cluster_of_point : ndarray of shape (n,), int64
        Cluster of each input point (0..k-1).
    centres : ndarray of shape (k, 3)
        Mean of each cluster's (contracted) points: the branch node positions.
    moved : ndarray of shape (n, 3)
        The points after contraction (the input points when contraction is off).
    """

    cluster_of_point: np.ndarray
    centres: np.ndarray
    moved: np.ndarray

    @property
    def n_clusters(self) -> int:
        return len(self.centres)


def occupied_voxels(xyz: np.ndarray, size: float) -> int:
    """Number of distinct voxels of edge ``size`` holding at least one point."""
    if len(xyz) == 0:
        return 0
    ijk = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    return len(np.unique(ijk, axis=0))


def point_spacing(xyz: np.ndarray, sample: int = 20_000, *, tree: cKDTree | None = None) -> float:
    """Median distance from a point to its nearest neighbour (on a fixed subset of at most ``sample`` points);
    ``tree``: a KD-tree of ``xyz`` the caller already has."""
    if len(xyz) < 2:
        return 0.0
    step = max(len(xyz) // sample, 1)
    d, _ = (cKDTree(xyz) if tree is None else tree).query(xyz[::step], k=2)
    return float(np.median(d[:, 1]))


def _n_clusters(xyz: np.ndarray, params: NodeParams) -> int:
    k = int(round(params.clusters_per_100_voxels * occupied_voxels(xyz, params.voxel_size) / 100.0))
    return int(min(max(k, 1), len(xyz)))


def _kmeans(xyz: np.ndarray, k: int, params: NodeParams, seed: int) -> np.ndarray:
    if k <= 1:
        return np.zeros(len(xyz), np.int64)
    km = KMeans(
        n_clusters=k,
        algorithm=params.algorithm,
        n_init=params.n_init,
        max_iter=params.max_iter,
        random_state=seed,
    )
    # Centred coordinates: k-means in float64 at UTM offsets would lose precision in the distances.
    # One thread: the blocks are small, and OpenMP threads that spin-wait on a busy 2-core machine made
    # each call 10-20x slower than running it alone.
    with threadpool_limits(limits=1):
        return km.fit_predict(xyz - xyz.mean(axis=0)).astype(np.int64)


def _blocks(index: np.ndarray, xyz: np.ndarray, limit: int) -> list[np.ndarray]:
    """Recursive halving along the longest side at the median until each block has <= limit points."""
    out, todo = [], [index]
    while todo:
        ind = todo.pop()
        if len(ind) <= limit:
            out.append(ind)
            continue
        pts = xyz[ind]
        dim = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        order = np.argsort(pts[:, dim], kind="stable")
        half = len(ind) // 2
        todo.append(ind[order[half:]])
        todo.append(ind[order[:half]])
    return out


def contract(xyz: np.ndarray, radius: float, iterations: int) -> np.ndarray:
    """Points pulled towards the branch axis: towards their neighbourhood mean, across the local direction.

    Each step moves a point to its neighbourhood's mean minus the part of that move along the
    neighbourhood's principal direction, so branches thin towards their axes while tips and forks
    stay where they are. Works on voxel means (voxel edge ``radius / 4``) weighted by their point counts, so the cost is
    linear in the points and bounded per voxel; every point moves by the shift of its voxel.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a, z = rng.uniform(0, 2 * np.pi, 8000), rng.uniform(0, 1, 8000)
    >>> bark = np.column_stack([0.05 * np.cos(a), 0.05 * np.sin(a), z])   # a branch of 5 cm radius
    >>> moved = contract(bark, 0.1, 3)
    >>> bool(np.median(np.hypot(moved[:, 0], moved[:, 1])) < 0.02), bool(moved[:, 2].max() > 0.97)
    (True, True)
    """
    if radius <= 0 or iterations <= 0 or len(xyz) == 0:
        return xyz
    origin = xyz.min(axis=0)
    ijk = np.floor((xyz - origin) / (radius / 4)).astype(np.int64)
    _, vox, cnt = np.unique(ijk, axis=0, return_inverse=True, return_counts=True)
    vox = vox.ravel()
    k = len(cnt)
    rep = np.column_stack([np.bincount(vox, xyz[:, d] - origin[d], k) for d in range(3)]) / cnt[:, None]
    pos = rep.copy()
    w = cnt.astype(float)
    for _ in range(iterations):
        tree = cKDTree(pos)
        near = tree.sparse_distance_matrix(tree, radius, output_type="coo_matrix").tocsr()
        near.data[:] = 1.0
        near = (near + diags(np.ones(k))) @ diags(w)  # self pairs at distance 0 are not stored
        weight = np.asarray(near.sum(axis=1)).ravel()
        mean = (near @ pos) / weight[:, None]
        rel = pos - mean
        second = np.stack([near @ (pos[:, a] * pos[:, b]) for a in range(3) for b in range(3)], axis=1)
        cov = second.reshape(k, 3, 3) / weight[:, None, None] - mean[:, :, None] * mean[:, None, :]
        axis = np.linalg.eigh(cov)[1][:, :, 2]
        # Move across the branch only: along it, a tip or a fork would be pulled back into the branch.
        step = -rel
        step -= (step * axis).sum(axis=1)[:, None] * axis
        pos = pos + step
    return xyz + (pos - rep)[vox]


def _split(xyz: np.ndarray, labels: np.ndarray, voxel: float) -> np.ndarray:
    """Split clusters into voxel-connected pieces; pieces too small to be a node join the nearest big piece."""
    pieces = voxel_components(xyz, voxel, group=labels)
    size = np.bincount(pieces)
    # A piece is a node of its own when it is a real part of a branch, not a few stray points.
    min_size = max(10, int(0.25 * np.median(np.bincount(labels))))
    big = size[pieces] >= min_size
    if big.all() or not big.any():
        return np.unique(pieces, return_inverse=True)[1].astype(np.int64)
    _, near = cKDTree(xyz[big]).query(xyz[~big])
    pieces = pieces.copy()
    pieces[~big] = pieces[big][near]
    return np.unique(pieces, return_inverse=True)[1].astype(np.int64)


def cluster_branches(
    xyz: np.ndarray, params: NodeParams | None = None, seed: int = 0, roots: np.ndarray | None = None
) -> BranchClusters:
    """Cluster branch points into branch nodes.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Major-branch points that are not trunk, levelled frame.
    params : NodeParams
    seed : int
        k-means seed; the same points and seed give the same clusters.
    roots : ndarray of shape (m, 3), optional
        Trunk points, where the geodesic distances of ``method="level_sets"`` start.

    Returns
    -------
    BranchClusters

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.column_stack([np.linspace(0, 1, 2000), np.zeros(2000), np.zeros(2000)])
    >>> cluster_branches(pts).n_clusters   # 100 voxels of 1 cm -> 2 clusters
    2
    """
    params = params or NodeParams()
    n = len(xyz)
    if n == 0:
        return BranchClusters(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    if params.method == "level_sets":
        labels, _ = level_set_clusters(xyz, np.zeros((0, 3)) if roots is None else roots, params, point_spacing(xyz))
        return _with_centres(labels, xyz)
    moved = contract(xyz, params.contract_radius, params.contract_iterations)
    if params.chunk_points and n > params.chunk_points:
        labels = np.empty(n, np.int64)
        offset = 0
        for b, ind in enumerate(_blocks(np.arange(n), moved, params.chunk_points)):
            # The cluster count comes from the original points' voxels, as in the paper.
            k = _n_clusters(xyz[ind], params)
            labels[ind] = _kmeans(moved[ind], k, params, seed + b) + offset
            offset += k
    else:
        labels = _kmeans(moved, _n_clusters(xyz, params), params, seed)
    if params.split_disconnected:
        # In a cloud sparser than the voxel, neighbouring points fall in non-touching voxels: split at
        # twice the point spacing instead, or every point would become a cluster of its own.
        labels = _split(xyz, labels, max(params.voxel_size, 2 * point_spacing(xyz)))
    else:
        _, labels = np.unique(labels, return_inverse=True)
    return _with_centres(labels, moved)


def _with_centres(labels: np.ndarray, moved: np.ndarray) -> BranchClusters:
    k = int(labels.max()) + 1
    counts = np.bincount(labels, minlength=k).astype(float)
    centres = np.column_stack([np.bincount(labels, weights=moved[:, d], minlength=k) for d in range(3)]) / counts[:, None]
    return BranchClusters(labels.astype(np.int64), centres, moved)
