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
# joint tables up to this many cells are indexed by code directly (any realistic tree)
_DIRECT_TABLE_MAX = 1 << 20


def check_labels(codes: np.ndarray, what: str = "labels") -> np.ndarray:
    """Validate a label array: 1-D, integer-valued, known codes. Returns it as an integer array.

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
    if a.size == 0:
        return a.astype(np.int64)
    lo, hi = a.min(), a.max()
    if lo < 0 or hi > L.LEADING_BASE + MAX_LEADING_ID:
        raise ReferenceFormatError(f"{what} has label code {int(lo if lo < 0 else hi)}, outside 0..{L.LEADING_BASE + MAX_LEADING_ID}")
    # small integer types are kept (no 10M-element copy); the rest become int64 for bincount
    if a.dtype not in (np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32):
        a = a.astype(np.int64)
    counts = np.bincount(a, minlength=L.LEADING_BASE + 1)
    bad = [int(c) for c in np.flatnonzero(counts[: L.LEADING_BASE + 1]) if c > L.UNASSIGNED]
    if bad:
        raise ReferenceFormatError(
            f"{what} has unknown label code {bad[0]} (codes: 0-4 and 10+k with k >= 1, see treeskel.labels)"
        )
    return a


def _pair(labels: np.ndarray, truth_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = check_labels(labels, "predicted labels")
    t = check_labels(truth_labels, "truth labels")
    if p.shape != t.shape:
        raise ReferenceFormatError(f"predicted labels have {p.size} points but truth labels have {t.size}")
    return p, t


def joint_counts(labels: np.ndarray, truth_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points per (truth code, predicted code) pair: every score here derives from this small table.

    Returns
    -------
    truth_codes, predicted_codes : ndarray
        The distinct codes present, ascending.
    counts : ndarray of shape (len(truth_codes), len(predicted_codes))

    Examples
    --------
    >>> joint_counts(np.array([2, 2, 11]), np.array([2, 11, 11]))[2].tolist()
    [[1, 0], [1, 1]]
    """
    p, t = _pair(labels, truth_labels)
    nt, npc = int(t.max(initial=0)) + 1, int(p.max(initial=0)) + 1
    if nt * npc <= _DIRECT_TABLE_MAX:
        # codes are small: index the table by the codes themselves, one fused pass
        flat = t.astype(np.int64) * npc
        flat += p
        full = np.bincount(flat, minlength=nt * npc).reshape(nt, npc)
        tc, pc = np.flatnonzero(full.sum(axis=1)), np.flatnonzero(full.sum(axis=0))
        return tc, pc, full[np.ix_(tc, pc)]
    tc = np.flatnonzero(np.bincount(t, minlength=1)) if t.size else np.zeros(0, np.int64)
    pc = np.flatnonzero(np.bincount(p, minlength=1)) if p.size else np.zeros(0, np.int64)
    t_lut = np.zeros(int(tc.max(initial=0)) + 1, np.int64)
    t_lut[tc] = np.arange(tc.size)
    p_lut = np.zeros(int(pc.max(initial=0)) + 1, np.int64)
    p_lut[pc] = np.arange(pc.size)
    flat = t_lut[t] * pc.size + p_lut[p]
    counts = np.bincount(flat, minlength=tc.size * pc.size).reshape(tc.size, pc.size)
    return tc, pc, counts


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
    return assign_from_joint(*joint_counts(labels, truth_labels), population=population)


def assign_from_joint(tc: np.ndarray, pc: np.ndarray, counts: np.ndarray, *, population: str = "union") -> PointScores:
    """:func:`assign_points` from a :func:`joint_counts` table (no pass over the points)."""
    populations = ("union", "truth", "predicted", "both")
    if population not in populations:
        raise ValueError(f"population must be one of {list(populations)}, got {population!r}")
    tm, pm = L.is_major(tc)[:, None], L.is_major(pc)[None, :]
    keep = {"union": tm | pm, "truth": tm, "predicted": pm, "both": tm & pm}[population]
    counts = np.where(np.broadcast_to(keep, counts.shape), counts, 0)
    n = int(counts.sum())

    # overlap of truth and predicted leading branches, then one-to-one matching on it
    t_lb, p_lb = tc >= L.LEADING_BASE, pc >= L.LEADING_BASE
    t_ids, p_ids = tc[t_lb] - L.LEADING_BASE, pc[p_lb] - L.LEADING_BASE
    t_ids, p_ids = t_ids[counts[t_lb].sum(axis=1) > 0], p_ids[counts[:, p_lb].sum(axis=0) > 0]
    overlap = counts[np.ix_(np.isin(tc, t_ids + L.LEADING_BASE), np.isin(pc, p_ids + L.LEADING_BASE))]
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
    pred_cls = {j: ref_cls[k] for j, k in lb_map.items()} | {j: 1 + t_ids.size + i for i, j in enumerate(unmatched)}

    def cls_of(code: int, table: dict[int, int]) -> int:
        if code == L.TRUNK:
            return 0
        return table.get(code - L.LEADING_BASE, rest) if code >= L.LEADING_BASE else rest

    rows_of = np.array([cls_of(int(c), ref_cls) for c in tc], dtype=np.int64)
    cols_of = np.array([cls_of(int(c), pred_cls) for c in pc], dtype=np.int64)
    conf = np.zeros((n_cls, n_cls), dtype=np.int64)
    np.add.at(conf, (rows_of[:, None], cols_of[None, :]), counts)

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


def _binary(name: str, positive: str, joint, scored, truth_pos, pred_pos) -> StageScore:
    """A 2x2 confusion from the joint table; ``scored``/``truth_pos``/``pred_pos`` map codes to bools."""
    tc, pc, counts = joint
    counts = counts[scored(tc)]
    tp_row = truth_pos(tc[scored(tc)])
    pp_col = pred_pos(pc)
    tp = int(counts[np.ix_(tp_row, pp_col)].sum())
    fn = int(counts[np.ix_(tp_row, ~pp_col)].sum())
    fp = int(counts[np.ix_(~tp_row, pp_col)].sum())
    tn = int(counts[np.ix_(~tp_row, ~pp_col)].sum())
    n = tn + fp + fn + tp
    return StageScore(
        name=name, positive=positive, n_points=n, overall_accuracy=pct(tn + tp, n),
        precision=pct(tp, tp + fp), recall=pct(tp, tp + fn), confusion=[[tn, fp], [fn, tp]],
    )


def stages_from_joint(joint: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[StageScore]:
    """Ground/tree, major/minor and noise-filter scores from a :func:`joint_counts` table."""
    not_ground = lambda c: c != L.GROUND  # noqa: E731
    noise = lambda c: c == L.NOISE  # noqa: E731
    all_codes = lambda c: np.ones(c.shape, dtype=bool)  # noqa: E731
    return [
        _binary("ground_tree", "tree", joint, all_codes, not_ground, not_ground),
        _binary("major_minor", "major", joint, L.is_tree, L.is_major, L.is_major),
        _binary("noise_filter", "noise", joint, not_ground, noise, noise),
    ]


def stage_scores(labels: np.ndarray, truth_labels: np.ndarray) -> list[StageScore]:
    """Ground/tree, major/minor and noise-filter scores with one pass over the points."""
    return stages_from_joint(joint_counts(labels, truth_labels))


def ground_tree_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Ground/tree segmentation over all points: ground (code 0) versus everything else.

    Examples
    --------
    >>> ground_tree_score(np.array([0, 0, 2, 3]), np.array([0, 2, 2, 3])).overall_accuracy
    75.0
    """
    return stage_scores(labels, truth_labels)[0]


def major_minor_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Major/minor branches over the true tree points (not ground, not noise).

    Major is trunk, leading branch or unassigned; a true tree point predicted anything else
    (minor, or lost as ground or noise) counts as predicted minor.

    Examples
    --------
    >>> round(major_minor_score(np.array([2, 3, 3, 0]), np.array([2, 3, 11, 0])).overall_accuracy, 2)
    66.67
    """
    return stage_scores(labels, truth_labels)[1]


def noise_filter_score(labels: np.ndarray, truth_labels: np.ndarray) -> StageScore:
    """Noise filter over the points that are not truly ground (the tree class the filter sees).

    Examples
    --------
    >>> s = noise_filter_score(np.array([1, 1, 2, 2]), np.array([1, 2, 2, 1]))
    >>> s.precision, s.recall
    (50.0, 50.0)
    """
    return stage_scores(labels, truth_labels)[2]
