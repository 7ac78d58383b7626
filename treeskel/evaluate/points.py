"""Point assignment (the paper's Figure 4) and the binary classification stages, from label arrays.

Label codes are those of :mod:`treeskel.labels`. Everything is vectorised (lookup tables and one
``bincount`` per confusion matrix), so 10M-point arrays take well under a second.

Point assignment
    Each scored point gets a truth class and a predicted class: ``trunk`` (code 2), a leading
    branch (10+k) or ``rest`` (anything else: unassigned, minor, ground, noise). Predicted
    leading-branch ids are matched one-to-one to reference ids by maximum point overlap (Hungarian
    assignment), so numbering does not matter; a predicted branch with no partner gets its own
    column. Which points are scored is ``population``: those that are major (trunk, leading
    branch or unassigned) in the truth or in the prediction (``union``, default), in the truth
    only, in the prediction only (the paper's case: it scored the points of its segmented tree),
    or in both. OA is the diagonal share, producer's accuracy the per-row and user's accuracy the
    per-column share, and ``rest_pct`` the share of scored points predicted ``rest``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from treeskel import labels as L
from treeskel.errors import ReferenceFormatError
from treeskel.evaluate.report import ClassAccuracy, PointScores, StageScore, pct

#: Largest leading-branch id accepted in a label array (keeps the lookup tables small).
MAX_LEADING_ID = 100_000


def check_labels(codes: np.ndarray, what: str = "labels") -> np.ndarray:
    """Validate a label array: 1-D, integer-valued, known codes. Returns it as int64.

    Raises
    ------
    ReferenceFormatError
        With a one-line message naming the problem.

    Examples
    --------
    >>> check_labels(np.array([0, 2, 11])).tolist()
    [0, 2, 11]
    """
    a = np.asarray(codes)
    if a.ndim != 1:
        raise ReferenceFormatError(f"{what} must be a 1-D array of label codes, got shape {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise ReferenceFormatError(f"{what} must hold integer label codes, found non-integer values")
    elif a.dtype.kind not in "iub":
        raise ReferenceFormatError(f"{what} must hold integer label codes, got dtype {a.dtype}")
    a = a.astype(np.int64, copy=False)
    if a.size:
        lo, hi = int(a.min()), int(a.max())
        if lo < 0 or hi >= L.LEADING_BASE + MAX_LEADING_ID + 1:
            raise ReferenceFormatError(f"{what} has label code {lo if lo < 0 else hi}, outside 0..{L.LEADING_BASE + MAX_LEADING_ID}")
        present = np.flatnonzero(np.bincount(a[a < L.LEADING_BASE], minlength=L.LEADING_BASE))
        bad = [int(c) for c in present if c > L.UNASSIGNED]
        if bad:
            raise ReferenceFormatError(f"{what} has unknown label code {bad[0]} (codes: 0-4 and 10+k, see treeskel.labels)")
    return a


def _pair(labels: np.ndarray, truth_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = check_labels(labels, "predicted labels")
    t = check_labels(truth_labels, "truth labels")
    if p.shape != t.shape:
        raise ReferenceFormatError(f"predicted labels have {p.size} points but truth labels have {t.size}")
    return p, t


def assign_points(labels: np.ndarray, truth_labels: np.ndarray, *, population: str = "union") -> PointScores:
    """Score the assignment of points to trunk, leading branches and rest (see module docstring).

    Parameters
    ----------
    labels, truth_labels : array of shape (n,)
        Predicted and true label codes of the same points, in the same order.
    population : {'union', 'truth', 'predicted', 'both'}

    Examples
    --------
    >>> truth = np.array([2, 2, 11, 11, 12, 12, 3])
    >>> pred = np.array([2, 2, 15, 15, 14, 4, 3])   # branch ids swapped, one point unassigned
    >>> s = assign_points(pred, truth)
    >>> round(s.overall_accuracy, 2), s.leading_branch_map, round(s.rest_pct, 2)
    (83.33, {4: 2, 5: 1}, 16.67)
    """
    p, t = _pair(labels, truth_labels)
    tm, pm = L.is_major(t), L.is_major(p)
    masks = {"union": tm | pm, "truth": tm, "predicted": pm, "both": tm & pm}
    if population not in masks:
        raise ValueError(f"population must be one of {sorted(masks)}, got {population!r}")
    sel = masks[population]
    t, p = t[sel], p[sel]
    n = int(t.size)

    t_lb = np.where(t >= L.LEADING_BASE, t - L.LEADING_BASE, 0)
    p_lb = np.where(p >= L.LEADING_BASE, p - L.LEADING_BASE, 0)
    t_ids = np.flatnonzero(np.bincount(t_lb, minlength=1))
    t_ids = t_ids[t_ids > 0]
    p_ids = np.flatnonzero(np.bincount(p_lb, minlength=1))
    p_ids = p_ids[p_ids > 0]
    # overlap[i, j]: points of truth branch t_ids[i] predicted as branch p_ids[j]
    t_pos = np.full(int(t_lb.max(initial=0)) + 1, -1, dtype=np.int64)
    t_pos[t_ids] = np.arange(t_ids.size)
    p_pos = np.full(int(p_lb.max(initial=0)) + 1, -1, dtype=np.int64)
    p_pos[p_ids] = np.arange(p_ids.size)
    both = (t_lb > 0) & (p_lb > 0)
    flat = t_pos[t_lb[both]] * max(p_ids.size, 1) + p_pos[p_lb[both]]
    overlap = np.bincount(flat, minlength=t_ids.size * p_ids.size).reshape(t_ids.size, p_ids.size)
    lb_map: dict[int, int] = {}
    if overlap.size:
        for i, j in zip(*linear_sum_assignment(-overlap), strict=True):
            if overlap[i, j] > 0:
                lb_map[int(p_ids[j])] = int(t_ids[i])
    unmatched = [int(j) for j in p_ids if int(j) not in lb_map]

    # classes: trunk, reference branches, unmatched predicted branches, rest
    n_cls = 1 + t_ids.size + len(unmatched) + 1
    rest = n_cls - 1
    ref_cls = {int(k): 1 + i for i, k in enumerate(t_ids)}
    t_lut = np.full(L.LEADING_BASE + t_pos.size, rest, dtype=np.int64)
    t_lut[L.TRUNK] = 0
    for k, c in ref_cls.items():
        t_lut[L.LEADING_BASE + k] = c
    p_lut = np.full(L.LEADING_BASE + p_pos.size, rest, dtype=np.int64)
    p_lut[L.TRUNK] = 0
    for j, k in lb_map.items():
        p_lut[L.LEADING_BASE + j] = ref_cls[k]
    for i, j in enumerate(unmatched):
        p_lut[L.LEADING_BASE + j] = 1 + t_ids.size + i
    conf = np.bincount(t_lut[t] * n_cls + p_lut[p], minlength=n_cls * n_cls).reshape(n_cls, n_cls)

    inverse = {k: j for j, k in lb_map.items()}
    names = ["trunk"] + [f"LB {k}" for k in t_ids] + [f"pred LB {j}" for j in unmatched] + ["rest"]
    pred_ids: list[int | None] = [None] + [inverse.get(int(k)) for k in t_ids] + list(unmatched) + [None]
    rows, cols, diag = conf.sum(axis=1), conf.sum(axis=0), np.diag(conf)
    classes = [
        ClassAccuracy(
            name=names[c], predicted_id=pred_ids[c], n_true=int(rows[c]), n_predicted=int(cols[c]),
            producers_accuracy=pct(diag[c], rows[c]), users_accuracy=pct(diag[c], cols[c]),
        )
        for c in range(n_cls)
    ]
    return PointScores(
        population=population, n_points=n, overall_accuracy=pct(diag.sum(), n), rest_pct=pct(cols[rest], n),
        classes=classes, confusion=conf.tolist(), leading_branch_map=dict(sorted(lb_map.items())),
        unmatched_predicted=unmatched,
    )


def _binary(name: str, positive: str, truth_pos: np.ndarray, pred_pos: np.ndarray) -> StageScore:
    conf = np.bincount(2 * truth_pos.astype(np.int64) + pred_pos, minlength=4).reshape(2, 2)
    tn, fp, fn, tp = (int(v) for v in conf.ravel())
    n = tn + fp + fn + tp
    return StageScore(
        name=name, positive=positive, n_points=n, overall_accuracy=pct(tn + tp, n),
        precision=pct(tp, tp + fp), recall=pct(tp, tp + fn), confusion=conf.tolist(),
    )


def ground_tree_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Ground/tree segmentation over all points: ground (code 0) versus everything else.

    Examples
    --------
    >>> ground_tree_score(np.array([0, 0, 2, 3]), np.array([0, 2, 2, 3])).overall_accuracy
    75.0
    """
    p, t = _pair(labels, truth_labels)
    return _binary("ground_tree", "tree", t != L.GROUND, p != L.GROUND)


def major_minor_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Major/minor branches over the true tree points (not ground, not noise).

    Major is trunk, leading branch or unassigned; a true tree point predicted anything else
    (minor, or lost as ground or noise) counts as predicted minor.

    Examples
    --------
    >>> major_minor_score(np.array([2, 3, 3, 0]), np.array([2, 3, 11, 0])).overall_accuracy
    66.66666666666667
    """
    p, t = _pair(labels, truth_labels)
    tree = L.is_tree(t)
    return _binary("major_minor", "major", L.is_major(t[tree]), L.is_major(p[tree]))


def noise_filter_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Noise filter over the points that are not truly ground (the tree class the filter sees).

    Examples
    --------
    >>> s = noise_filter_score(np.array([1, 1, 2, 2]), np.array([1, 2, 2, 1]))
    >>> s.precision, s.recall
    (50.0, 50.0)
    """
    p, t = _pair(labels, truth_labels)
    keep = t != L.GROUND
    return _binary("noise_filter", "noise", t[keep] == L.NOISE, p[keep] == L.NOISE)
