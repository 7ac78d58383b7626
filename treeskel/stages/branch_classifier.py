"""Stage 6b: the major/minor branch random forest on the Table 1 features.

The paper's forest has 200 trees of depth 30 and a minimum split of 10 (``BranchClassifierParams``).
Class 1 is major (trunk and leading-branch wood, kept for the skeleton), class 0 minor (shoots and
twigs). ``classify`` predicts in chunks so the probability arrays of millions of points never exist
at once.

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
from sklearn.ensemble import RandomForestClassifier

from treeskel.params import BranchClassifierParams

CHUNK = 500_000


def make_forest(params: BranchClassifierParams | None = None, seed: int = 0, n_jobs: int = -1) -> RandomForestClassifier:
    """An unfitted forest with the paper's settings (or ``params``)."""
    params = params or BranchClassifierParams()
    return RandomForestClassifier(
        n_estimators=params.n_estimators,
        max_depth=params.max_depth,
        min_samples_split=params.min_samples_split,
        random_state=seed,
        n_jobs=n_jobs,
    )


def classify(model, X: np.ndarray) -> np.ndarray:
    """Boolean mask, True for major-branch points."""
    out = np.zeros(len(X), dtype=bool)
    for start in range(0, len(X), CHUNK):
        out[start : start + CHUNK] = model.predict(X[start : start + CHUNK]) == 1
    return out
