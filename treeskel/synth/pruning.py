"""Pruning truth: planted defects and natural crossings as removal targets with exact geometry.

See :mod:`treeskel.synth.truth` (``Pruning truth``) for the fields of an entry.
"""

from __future__ import annotations

import numpy as np

COLLAR_OFFSET = 0.03


def _apply(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ M[:3, :3].T + M[:3, 3]


def _at_arclength(ax, s_target: float):
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ax.pts, axis=0), axis=1))])
    j = int(np.clip(np.searchsorted(s, s_target) - 1, 0, len(s) - 2))
    f = np.clip((s_target - s[j]) / max(s[j + 1] - s[j], 1e-9), 0, 1)
    p = ax.pts[j] + f * (ax.pts[j + 1] - ax.pts[j])
    r = ax.r_out[j] + f * (ax.r_in[j + 1] - ax.r_out[j])
    return p, float(r), j


def _volume(ax, from_s: float = 0.0) -> float:
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ax.pts, axis=0), axis=1))])
    L = np.diff(s)
    r0, r1 = ax.r_out[:-1], ax.r_in[1:]
    keep = s[1:] > from_s
    frac = np.clip((s[1:] - from_s) / np.maximum(L, 1e-12), 0, 1)
    return float(np.sum((np.pi * L * (r0**2 + r0 * r1 + r1**2) / 3 * frac)[keep]))


def _inward_angle(ax) -> float:
    """Angle (deg) between the branch's horizontal heading and the direction to the trunk axis."""
    chord = ax.pts[-1] - ax.pts[1]
    h = np.array([chord[0], chord[1]])
    to_axis = -ax.pts[1][:2]
    if np.linalg.norm(h) < 1e-9 or np.linalg.norm(to_axis) < 1e-9:
        return 180.0
    c = h @ to_axis / np.linalg.norm(h) / np.linalg.norm(to_axis)
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def _entry(arch, sk, M: np.ndarray, ax, kind: str, planted: bool, measures: dict) -> dict:
    par = arch.axes[ax.parent]
    s_exit = float(np.linalg.norm(ax.pts[1] - ax.pts[0]))
    cut, r_cut, _ = _at_arclength(ax, s_exit + COLLAR_OFFSET)
    sub = _subtree(arch, ax.id)
    node_ids = sorted(
        {sk.ids[(a, j)] for a in sub if arch.axes[a].major for j in range(len(arch.axes[a].pts))} - {sk.ids[(ax.id, 0)]}
    )
    vol = _volume(ax, s_exit + COLLAR_OFFSET) + sum(_volume(arch.axes[a]) for a in sub if a != ax.id)
    chord = ax.pts[-1] - ax.pts[1]
    r_par = float(par.r_in[ax.parent_node])
    return {
        "kind": kind,
        "planted": planted,
        "leading_branch": ax.leading,
        "node_ids": node_ids,
        "parent_node": sk.ids[(ax.id, 0)],
        "cut_xyz": [float(x) for x in _apply(M, cut[None])[0]],
        "cut_diameter": 2 * r_cut,
        "base_diameter": float(2 * ax.r_in[0]),
        "parent_diameter": 2 * r_par,
        "diameter_ratio": float(ax.r_in[0] / r_par),
        "elevation_deg": float(np.degrees(np.arcsin(chord[2] / np.linalg.norm(chord)))),
        "inward_angle_deg": _inward_angle(ax),
        "length": ax.length,
        "removed_volume": vol,
        "measures": measures,
    }


def _dense(ax, step: float = 0.01):
    """Points every ``step`` along an axis with their radius and arc length."""
    seg = np.diff(ax.pts, axis=0)
    L = np.linalg.norm(seg, axis=1)
    s0 = np.concatenate([[0], np.cumsum(L)])
    out_p, out_r, out_s = [], [], []
    for j in range(len(L)):
        k = max(1, int(np.ceil(L[j] / step)))
        f = np.arange(k) / k
        out_p.append(ax.pts[j] + f[:, None] * seg[j])
        out_r.append(ax.r_out[j] + f * (ax.r_in[j + 1] - ax.r_out[j]))
        out_s.append(s0[j] + f * L[j])
    return np.vstack(out_p), np.concatenate(out_r), np.concatenate(out_s)


def crossings(arch, gap: float = 0.02) -> dict[tuple[int, int], float]:
    """Pairs of major axes whose bark comes closer than ``gap`` (negative: they intersect), away
    from their own forks, with the smallest clearance. Keys are (thinner axis, other axis)."""
    from scipy.spatial import cKDTree

    majors = [ax for ax in arch.axes if ax.major and ax.kind != "trunk" and len(ax.pts) >= 2]
    if len(majors) < 2:
        return {}
    P, R, S, A = [], [], [], []
    for ax in majors:
        p, r, s = _dense(ax)
        P.append(p), R.append(r), S.append(s), A.append(np.full(len(p), ax.id))
    P, R, S, A = np.vstack(P), np.concatenate(R), np.concatenate(S), np.concatenate(A)
    pairs = cKDTree(P).query_pairs(2 * R.max() + gap, output_type="ndarray")
    if len(pairs) == 0:
        return {}
    i, j = pairs[:, 0], pairs[:, 1]
    ok = A[i] != A[j]
    i, j = i[ok], j[ok]
    clear = np.linalg.norm(P[i] - P[j], axis=1) - R[i] - R[j]
    ok = clear < gap
    i, j, clear = i[ok], j[ok], clear[ok]
    out: dict[tuple[int, int], float] = {}
    for a, b, sa, sb, c in zip(A[i], A[j], S[i], S[j], clear, strict=True):
        ax_a, ax_b = arch.axes[a], arch.axes[b]
        related = ax_a.parent == b or ax_b.parent == a or ax_a.parent == ax_b.parent
        if related:
            # near a shared fork, touching is what a fork is
            near = 0.3 + 2 * max(ax_a.r_in[0], ax_b.r_in[0])
            if min(sa, sb) < near:
                continue
        key = (a, b) if ax_a.r_in[0] <= ax_b.r_in[0] else (b, a)
        out[key] = min(out.get(key, np.inf), float(c))
    return out


def pruning_truth(arch, sk, M: np.ndarray) -> list[dict]:
    """Planted defects (major ones) and natural crossings of major branches, see module docs."""
    out = []
    cross = crossings(arch)
    planted = set()
    for ax in arch.axes:
        if not ax.defect or not ax.major or len(ax.pts) < 3:
            continue
        planted.add(ax.id)
        measures = dict(ax.info)
        if ax.defect == "crossing":
            c = [v for (a, b), v in cross.items() if ax.id in (a, b)]
            measures["clearance"] = min(c) if c else None
        out.append(_entry(arch, sk, M, ax, ax.defect, True, measures))
    done = set()
    for (a, b), c in sorted(cross.items(), key=lambda kv: kv[1]):
        if a in planted or b in planted or a in done:
            continue
        ax = arch.axes[a]
        if ax.parent < 0 or len(ax.pts) < 3:
            continue
        done.add(a)
        out.append(
            _entry(arch, sk, M, ax, "crossing", False, {"clearance": c, "crosses_leading": arch.axes[b].leading})
        )
    for k, e in enumerate(out):
        e["id"] = k
    return out


def _subtree(arch, aid: int) -> list[int]:
    out, stack = [], [aid]
    while stack:
        a = stack.pop()
        out.append(a)
        stack.extend(arch.axes[a].children)
    return out
