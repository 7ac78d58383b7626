"""Forest predictions that do not depend on how threads are scheduled.

scikit-learn's forests predict with ``n_jobs`` threads that each add their trees' class probabilities
into one shared array, in whatever order they finish. The sums then differ in the last bit from run
to run, and a row whose classes tie (as many trees each way, common with pure leaves) changes its
call: the same cloud gave graphs differing in 66 of 1262 node positions between two runs. Here the
rows are split among the threads instead, and each thread sums all of a row's trees in their order,
so every row's result is the same whatever the threads and their number.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: Rows below this are predicted in one thread (splitting costs more than it saves).
MIN_SPLIT_ROWS = 20_000


def _threads(model) -> int:
    n_jobs = getattr(model, "n_jobs", None) or 1
    return max(1, os.cpu_count() or 1) if n_jobs < 0 else int(n_jobs)


def predict_proba(model, X: np.ndarray) -> np.ndarray:
    """``model.predict_proba(X)``, the same to the last bit on every run.

    Examples
    --------
    >>> from sklearn.ensemble import RandomForestClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(300, 3))
    >>> forest = RandomForestClassifier(n_estimators=20, random_state=0, n_jobs=2).fit(X, X[:, 0] > 0)
    >>> bool(np.array_equal(predict_proba(forest, X), forest.predict_proba(X)))
    True
    """
    X = np.asarray(X)
    threads = _threads(model)
    if not hasattr(model, "estimators_") or threads == 1:
        return model.predict_proba(X)
    one = copy.copy(model)  # shares the fitted trees; only the copy's thread count changes
    one.n_jobs = 1
    if len(X) < MIN_SPLIT_ROWS:
        return one.predict_proba(X)
    blocks = np.array_split(X, threads)
    with ThreadPoolExecutor(threads) as pool:  # tree traversal releases the GIL
        return np.vstack(list(pool.map(one.predict_proba, blocks)))


def predict(model, X: np.ndarray) -> np.ndarray:
    """``model.predict(X)`` (the class of largest probability, the first on a tie), run to run the same."""
    return np.asarray(model.classes_)[np.argmax(predict_proba(model, X), axis=1)]
