"""Stage 6c: the major/minor call read again in its neighbourhood (a second, context forest).

The first forest (:mod:`treeskel.stages.branch_classifier`) calls every voxel on its own features.
Its mistakes come in patches: a few voxels of a shoot look like a thick branch, a stretch of a
sparse branch end looks like a shoot. A second forest sees, beside the voxel's own features and
the first forest's probability, what the first forest said around it: at each radius of
``BranchClassifierParams.context_radii``, the point-weighted mean probability, the share of points
called major and the highest probability among the voxels within that radius. It learns which
patches to trust (stacking, "auto-context").

It is trained on out-of-fold probabilities (:func:`treeskel.train.train`): the first forest that
scores a training tree has not seen that tree, as at run time. On held-out synthetic trees the
voxel accuracy rises from 96.9 to 97.8 %, on every tree (README). ``context_radii = ()`` skips the
stage: the first forest's call stands, as in the paper.

What the context forest learnt holds only for first-forest outputs like those it learnt from. On
real bark the synthetic-trained first forest is far less sure of itself (the median probability of
its major calls is 0.5-0.95 on the real clouds of ``../shared/data``, 0.97-1.0 on synthetic trees),
and there the context forest, having only ever seen such middling neighbourhoods around shoots,
turned most of the wood minor. So it runs only when the cloud's :func:`typical_confidence` is
close enough to the lowest one among its training trees (recorded in the model's metadata): its
uncertainty at most ``BranchClassifierParams.context_gate_slack`` times theirs
(:func:`confidence_gate`); otherwise the first call stands and the result says why.

Examples
--------
>>> import numpy as np
>>> xyz = np.array([[0.0, 0, 0], [0.02, 0, 0], [1.0, 0, 0]])
>>> F = context_features(xyz, np.array([1, 3, 1]), np.array([0.2, 0.8, 0.6]), (0.05,))
>>> F.astype(float).round(2).tolist()
[[0.65, 0.75, 0.8], [0.65, 0.75, 0.8], [0.6, 1.0, 0.6]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from treeskel.stages.branch_classifier import predict_rows, voxel_table

#: Voxels whose neighbourhoods are gathered at once (bounds the memory of the neighbour pairs).
CHUNK = 20_000


def context_names(radii) -> tuple[str, ...]:
    """Names of the columns :func:`context_features` returns for ``radii``, after ``p_major``."""
    names = ["p_major"]
    for r in radii:
        cm = f"{100 * r:g}cm"
        names += [f"mean_p_{cm}", f"major_share_{cm}", f"max_p_{cm}"]
    return tuple(names)


def context_features(xyz: np.ndarray, counts: np.ndarray, probability: np.ndarray, radii) -> np.ndarray:
    """The first forest's calls around every voxel (or point).

    Parameters
    ----------
    xyz : ndarray of shape (m, 3)
        Voxel centroids (or points).
    counts : ndarray of shape (m,)
        Points per voxel (ones for points): the mean and the share are weighted by them.
    probability : ndarray of shape (m,)
        The first forest's probability of major wood.
    radii : sequence of float
        Neighbourhood radii, m; every voxel is its own neighbour.

    Returns
    -------
    ndarray of shape (m, 3 * len(radii)), float32
        Per radius: mean probability, share of points with probability over 0.5, maximum probability.
    """
    xyz = np.asarray(xyz, float)
    n = np.asarray(counts, float)
    p = np.asarray(probability, float)
    out = np.empty((len(xyz), 3 * len(radii)), dtype=np.float32)
    if len(xyz) == 0 or not len(radii):
        return out
    tree = cKDTree(xyz)
    weighted, called = n * p, n * (p > 0.5)
    for start in range(0, len(xyz), CHUNK):
        stop = min(start + CHUNK, len(xyz))
        # One neighbour search at the largest radius; the smaller ones are its pairs within them.
        pairs = cKDTree(xyz[start:stop]).sparse_distance_matrix(tree, max(radii), output_type="ndarray")
        own = np.arange(start, stop)
        others = pairs["i"] + start != pairs["j"]  # every voxel is put back once as its own neighbour
        row = np.concatenate([pairs["i"][others], own - start])
        col = np.concatenate([pairs["j"][others], own])
        dist = np.concatenate([pairs["v"][others], np.zeros(stop - start)])
        for k, r in enumerate(radii):
            near = dist <= r
            i, j = row[near], col[near]
            weight = np.bincount(i, n[j], stop - start)
            out[start:stop, 3 * k] = np.bincount(i, weighted[j], stop - start) / weight
            out[start:stop, 3 * k + 1] = np.bincount(i, called[j], stop - start) / weight
            top = np.zeros(stop - start)
            np.maximum.at(top, i, p[j])
            out[start:stop, 3 * k + 2] = top
    return out


def context_rows(X: np.ndarray, probability: np.ndarray, features: np.ndarray) -> np.ndarray:
    """The context forest's rows: own features, first probability, :func:`context_features`."""
    return np.column_stack([np.asarray(X, np.float32), np.asarray(probability, np.float32)[:, None], features])


def settled(probability: np.ndarray) -> np.ndarray:
    """Probabilities rounded to 12 decimals: a forest's threads add its trees' votes in any order, and
    the last bits must not decide the context columns (called major over 0.5) or the gate."""
    return np.round(probability, 12)


def typical_confidence(probability: np.ndarray, counts: np.ndarray) -> float:
    """Point-weighted median probability over the voxels the first forest calls major (0 when none).

    Examples
    --------
    >>> typical_confidence(np.array([0.2, 0.6, 0.9, 1.0]), np.array([5, 1, 1, 1]))
    0.9
    """
    major = probability > 0.5
    if not major.any():
        return 0.0
    p, n = probability[major], np.asarray(counts, float)[major]
    order = np.argsort(p, kind="stable")
    cum = np.cumsum(n[order])
    return float(p[order][np.searchsorted(cum, 0.5 * cum[-1])])


def confidence_gate(floor: float, slack: float) -> float:
    """The typical confidence a cloud needs for the context forest to run.

    ``floor`` is the lowest :func:`typical_confidence` among the context model's training trees;
    the cloud may leave ``slack`` times that tree's uncertainty (``1 - floor``). The training trees
    spread over 0.995-1.0 and real clouds sit at 0.5-0.95, so a slack of a few times keeps the real
    clouds out and lets in a synthetic tree that is merely the least sure one yet.

    Examples
    --------
    >>> round(confidence_gate(0.995, 2.0), 6), confidence_gate(0.995, 1.0), confidence_gate(0.0, 2.0)
    (0.99, 0.995, 0.0)
    """
    if floor <= 0:
        return 0.0
    return 1.0 - slack * (1.0 - floor)


@dataclass(frozen=True)
class BranchCall:
    """The final major/minor call of every point and what the context stage did."""

    major: np.ndarray
    probability: np.ndarray
    typical: float
    context_applied: bool


def classify(first, context, X, xyz, voxel: float, radii, min_typical: float = 0.0) -> BranchCall:
    """The first forest's call, read again by the context forest where the cloud is like its training trees.

    Parameters
    ----------
    first, context : fitted classifiers (class 1 major)
    X : ndarray of shape (n, f)
        Features of the points (:func:`treeskel.stages.features.compute`).
    xyz : ndarray of shape (n, 3)
    voxel : float
        Voxel edge the forests classify (0: every point).
    radii : sequence of float
        :func:`context_features` radii the context forest was trained for; empty skips it.
    min_typical : float
        The context forest runs only when the first forest's :func:`typical_confidence` reaches this.

    Returns
    -------
    BranchCall
        Per point: the call and probability of the forest that decided.
    """
    xyz = np.asarray(xyz, float)
    if len(X) == 0:
        return BranchCall(np.zeros(0, bool), np.zeros(0), 0.0, False)
    rows, inverse, centroids, counts = voxel_table(xyz, X, voxel)
    major, probability = predict_rows(first, rows)
    probability = settled(probability)
    typical = typical_confidence(probability, counts)
    applied = bool(len(radii)) and typical >= min_typical
    if applied:
        around = context_features(centroids, counts, probability, radii)
        major, probability = predict_rows(context, context_rows(rows, probability, around))
    return BranchCall(major[inverse], probability[inverse], typical, applied)
