"""Stage 6b: the major/minor branch random forest on the Table 1 features (and, by default, the
cross-section columns of :mod:`treeskel.stages.cross_section` after them).

The paper's forest has 200 trees of depth 30 and a minimum split of 10 (``BranchClassifierParams``).
Class 1 is major (trunk and leading-branch wood, kept for the skeleton), class 0 minor (shoots and
twigs).

Classifying every 5 mm point with 200 deep trees costs about 26 s per million points on two cores.
By default the forest classifies voxels of ``predict_voxel`` (2 cm) instead: each voxel's row is
the mean of its points' features and every point takes its voxel's class. On held-out synthetic
trees this is both about 15 times faster and slightly more accurate than per-point classification
(averaging smooths the features; see ``bench/bench_classifiers.py``); ``predict_voxel = 0``
classifies every point as in the paper. Training uses the same rows (voxel means; target: most of the
voxel's points are major wood, fringe included) as classification.

Examples
--------
>>> import numpy as np
>>> from sklearn.ensemble import RandomForestClassifier
>>> X = np.random.default_rng(0).random((200, 20)).astype(np.float32)
>>> m = RandomForestClassifier(5, random_state=0).fit(X, (X[:, 0] > 0.5).astype(int))
>>> classify(m, X).dtype
dtype('bool')
"""

from __future__ import annotations

import numpy as np

from treeskel.params import BranchClassifierParams
from treeskel.stages import forest
from treeskel.stages.grid import voxel_centroids

CHUNK = 500_000


def make_forest(params: BranchClassifierParams | None = None, seed: int = 0, n_jobs: int = -1):
    """An unfitted forest with the paper's settings (or ``params``)."""
    from sklearn.ensemble import RandomForestClassifier

    params = params or BranchClassifierParams()
    return RandomForestClassifier(
        n_estimators=params.n_estimators,
        max_depth=params.max_depth,
        min_samples_split=params.min_samples_split,
        max_samples=params.max_samples,
        random_state=seed,
        n_jobs=n_jobs,
    )


def voxel_rows(xyz: np.ndarray, X: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean feature row of every occupied voxel of edge ``size`` and each point's voxel.

    ``size = 0`` returns the points' own rows and the identity.

    Examples
    --------
    >>> import numpy as np
    >>> rows, inv = voxel_rows(np.array([[0.0, 0, 0], [0.001, 0, 0], [1.0, 0, 0]]), np.array([[1.0], [3.0], [5.0]]), 0.02)
    >>> rows.ravel().tolist(), inv.tolist()
    ([2.0, 5.0], [0, 0, 1])
    """
    rows, inverse, _, _ = voxel_table(xyz, X, size)
    return rows, inverse


def voxel_table(xyz: np.ndarray, X: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`voxel_rows` with every voxel's centroid and point count (the points themselves and ones
    for ``size = 0``), from one voxelisation."""
    if size <= 0 or len(X) == 0:
        return np.asarray(X, dtype=np.float32), np.arange(len(X)), xyz, np.ones(len(X))
    centroids, counts, inverse = voxel_centroids(xyz, size)
    rows = np.empty((len(counts), X.shape[1]), dtype=np.float32)
    for j in range(X.shape[1]):
        rows[:, j] = np.bincount(inverse, weights=X[:, j]) / counts
    return rows, inverse, centroids, counts


def voxel_targets(inverse: np.ndarray, major: np.ndarray) -> np.ndarray:
    """Majority class (1 major) of every voxel, for training rows made by :func:`voxel_rows`."""
    counts = np.bincount(inverse)
    return (np.bincount(inverse, weights=major.astype(np.float64)) >= 0.5 * counts).astype(np.int8)


def classify(model, X: np.ndarray, xyz: np.ndarray | None = None, voxel: float = 0.0) -> np.ndarray:
    """Boolean mask, True for major-branch points.

    Parameters
    ----------
    model : fitted classifier, class 1 major
    X : ndarray of shape (n, f)
        Features of the points (:func:`treeskel.stages.features.compute`).
    xyz : ndarray of shape (n, 3), optional
        Needed when ``voxel > 0``.
    voxel : float
        Classify voxels of this edge (mean features) instead of points; 0 classifies every point.
    """
    return classify_with_probability(model, X, xyz, voxel)[0]


def classify_with_probability(
    model, X: np.ndarray, xyz: np.ndarray | None = None, voxel: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`classify`'s mask and every point's probability of major wood (the mean of its trees' class probabilities).

    The mask is exactly the forest's ``predict`` (the class with the larger probability, minor on a tie).
    """
    if voxel > 0 and xyz is not None:
        rows, inverse = voxel_rows(xyz, X, voxel)
    else:
        rows, inverse = np.asarray(X), np.arange(len(X))
    major, probability = predict_rows(model, rows)
    return major[inverse], probability[inverse]


def predict_rows(model, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The forest's call (``predict``) and probability of major wood for every row, in chunks."""
    major = np.zeros(len(rows), dtype=bool)
    probability = np.zeros(len(rows))
    classes = list(model.classes_)
    for start in range(0, len(rows), CHUNK):
        proba = forest.predict_proba(model, rows[start : start + CHUNK])
        p_major = proba[:, classes.index(1)] if 1 in classes else np.zeros(len(proba))
        p_minor = proba[:, classes.index(0)] if 0 in classes else np.zeros(len(proba))
        major[start : start + CHUNK] = p_major > p_minor
        probability[start : start + CHUNK] = p_major
    return major, probability
