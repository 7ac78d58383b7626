"""Stage 8a: the sparse halo around thin wood, kept out of the skeleton.

Photogrammetry leaves a fringe of points a few millimetres to a few centimetres off thin branches
(sky seen through the edge of the twig). With colour the colour-noise forest takes most of it;
without colour it reaches the branch forest, and where that forest calls a fringed twig major wood,
the fringe grows false nodes and side branches. Fringe points are sparser than the bark they float
over, and the bark next to them is dense: each wood point's mean distance to its ``k`` nearest wood
neighbours, divided by the median of the same distance over those neighbours (a local outlier
factor), is about 1 on bark and mostly above 1.3 in the fringe. Bark at the edge of a hole is sparse
too, but it lies in the surface of its neighbours while fringe floats above it, so a major point is
halo when its factor is over ``ratio`` and it lies off its neighbours' plane by more than ``offset``
times its neighbour distance. Halo points build no node; afterwards they take the label of the
nearest point of the skeleton within the gap limit, and the rest is noise.

On synthetic trees without ground truth used in training (3 sets of 8, the same classifiers) this
gained 0.6-1.1 points of node and 1.0-1.8 points of edge matching; with perfect labels (no fringe
taken for wood) it changes almost nothing (without the plane test it cost 5 points of node matching
there: hole edges). ``ratio = 0`` keeps every major point (paper).

The same factor finds the fringe the branch forest called minor, around twigs: on clouds without
colour the pipeline makes minor points over ``nodes.minor_halo_ratio`` noise, without the plane test
(a twig's points lie along a line, not in a surface), sharing the neighbour search
(:func:`halo_density`).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> g = np.stack(np.meshgrid(np.arange(40), np.arange(40), indexing="ij"), -1).reshape(-1, 2) * 0.005
>>> g = g[(np.abs(g - 0.1) > 0.03).any(axis=1)]  # bark at 5 mm spacing with a 6 cm hole
>>> bark = np.c_[g, np.zeros(len(g))]
>>> fringe = np.c_[rng.uniform(0.02, 0.18, (12, 2)), rng.uniform(0.01, 0.02, 12)]  # 1-2 cm over it
>>> halo = sparse_halo(np.r_[bark, fringe], np.ones(len(bark) + 12, bool), ratio=1.5)
>>> int(halo[:len(bark)].sum()), int(halo[len(bark):].sum())
(0, 11)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def halo_density(
    xyz: np.ndarray, neighbours: int = 8, *, tree: cKDTree | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point's mean distance to its ``neighbours`` nearest others, the median of the same over
    those neighbours, and their indices: what :func:`sparse_halo` reads, to share between its calls
    (``tree``: a KD-tree of ``xyz`` the caller already has)."""
    dist, idx = (cKDTree(xyz) if tree is None else tree).query(xyz, neighbours + 1, workers=-1)
    mean = dist[:, 1:].mean(axis=1)
    return mean, np.median(mean[idx[:, 1:]], axis=1), idx


def sparse_halo(
    xyz: np.ndarray, candidates: np.ndarray, ratio: float, neighbours: int = 8, offset: float = 0.5,
    *, density: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Boolean mask of the ``candidates`` that float sparsely over denser wood.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Every wood point (major and minor): the density reference.
    candidates : ndarray of shape (n,), bool
        The points that may be flagged (the major ones).
    ratio : float
        Flag a candidate whose mean distance to its ``neighbours`` nearest points is more than this
        times the median of its neighbours' own; 0 flags nothing.
    neighbours : int
    offset : float
        ... and that lies off the plane through those neighbours by more than this times its mean
        distance to them. Bark at the edge of a hole is sparse as well, but it lies in its
        neighbours' surface; fringe floats above it.
    density : tuple, optional
        :func:`halo_density` of ``xyz`` with the same ``neighbours``, when the caller has it.
    """
    flagged = np.zeros(len(xyz), dtype=bool)
    if ratio <= 0 or len(xyz) <= neighbours or not candidates.any():
        return flagged
    mean, local, idx = halo_density(xyz, neighbours) if density is None else density
    flagged[candidates] = mean[candidates] > ratio * np.maximum(local[candidates], 1e-9)
    sparse = np.flatnonzero(flagged)
    if len(sparse) == 0 or offset <= 0:
        return flagged
    around = xyz[idx[sparse, 1:]]
    centre = around.mean(axis=1)
    spread = around - centre[:, None, :]
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", spread, spread))
    height = np.abs(np.einsum("ni,ni->n", xyz[sparse] - centre, vectors[:, :, 0]))
    flagged[sparse[height <= offset * mean[sparse]]] = False
    return flagged


def label_from_skeleton(
    xyz: np.ndarray, halo: np.ndarray, labels: np.ndarray, skeleton: np.ndarray, max_distance: float, far: int
) -> np.ndarray:
    """Labels of the ``halo`` points: their nearest ``skeleton`` point's within ``max_distance``, else ``far``.

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.array([[0.0, 0, 0], [0.01, 0, 0], [1.0, 0, 0]])
    >>> label_from_skeleton(xyz, np.array([False, True, True]), np.array([11, 4, 4]), np.array([True, False, False]), 0.03, 1).tolist()
    [11, 11, 1]
    """
    out = labels.copy()
    where = np.flatnonzero(halo)
    base = np.flatnonzero(skeleton)
    if len(where) == 0:
        return out
    if len(base) == 0:
        out[where] = far
        return out
    dist, j = cKDTree(xyz[base]).query(xyz[where], distance_upper_bound=max_distance, workers=-1)
    near = np.isfinite(dist)
    out[where[near]] = labels[base[j[near]]]
    out[where[~near]] = far
    return out


def nearest_node(xyz: np.ndarray, halo: np.ndarray, node_of_point: np.ndarray, max_distance: float) -> np.ndarray:
    """For every ``halo`` point, the node of its nearest node-building point within ``max_distance``; -1 elsewhere.

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.array([[0.0, 0, 0], [0.01, 0, 0], [1.0, 0, 0]])
    >>> nearest_node(xyz, np.array([False, True, True]), np.array([7, -1, -1]), 0.03).tolist()
    [-1, 7, -1]
    """
    # the halo's labels by the same rule, with each point's node as its label and -1 beyond the reach
    node = label_from_skeleton(xyz, halo, node_of_point, node_of_point >= 0, max_distance, -1)
    return np.where(halo, node, -1)
