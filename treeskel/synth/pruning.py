"""Pruning truth: planted defects, natural crossings and natural inward branches as removal targets
with exact geometry.

See :mod:`treeskel.synth.truth` (``Pruning truth``) for the fields of an entry.
"""

from __future__ import annotations

import numpy as np

from treeskel.synth.architecture import _elevation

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


#: A natural branch is an inward target when its first metre heads this far off the outward
#: direction from the trunk axis (the meadow profile's ``inward_min_radial_angle_deg``), deg.
INWARD_RADIAL_DEG = 135.0
#: ... and only where the pruning rule judges one: off a parent no steeper than this, rising no
#: steeper than the radial angle is defined for, based this far from the axis, at least this long
#: (the rules judge no side branch reaching under ``min_branch_length``, 15 cm).
INWARD_MAX_PARENT_ELEV = 75.0
INWARD_MAX_ELEV = 75.0
INWARD_MIN_OFFSET = 0.1
INWARD_MIN_LENGTH = 0.15


def _trunk_xy(arch, z: float) -> np.ndarray:
    t = arch.axes[0].pts
    order = np.argsort(t[:, 2])
    return np.array([np.interp(z, t[order, 2], t[order, k]) for k in (0, 1)])


def natural_inward(arch) -> dict[int, float]:
    """Natural (not planted) major laterals that grow into the crown, by the pruning rule's own
    definition on the generator's exact axes: axis id -> radial angle, deg. The generator places
    natural laterals near the crown's centre in any direction, so some of them are inward."""
    out = {}
    for ax in arch.axes:
        if ax.kind == "trunk" or not ax.major or ax.defect or ax.order < 2 or ax.parent < 0 or len(ax.pts) < 3:
            continue
        if ax.length < INWARD_MIN_LENGTH:
            continue
        par = arch.axes[ax.parent].pts
        k = ax.parent_node
        if _elevation(par[min(k + 1, len(par) - 1)] - par[max(k - 1, 0)]) > INWARD_MAX_PARENT_ELEV:
            continue
        chord = _at_arclength(ax, 1.0)[0] - ax.pts[0]
        out_dir = ax.pts[0][:2] - _trunk_xy(arch, float(ax.pts[0][2]))
        h = chord[:2]
        if np.linalg.norm(out_dir) < INWARD_MIN_OFFSET or np.linalg.norm(h) < 1e-9 or abs(_elevation(chord)) > INWARD_MAX_ELEV:
            continue
        c = float(h @ out_dir / np.linalg.norm(h) / np.linalg.norm(out_dir))
        radial = float(np.degrees(np.arccos(np.clip(c, -1, 1))))
        if radial >= INWARD_RADIAL_DEG:
            out[ax.id] = radial
    return out


def pruning_truth(arch, sk, M: np.ndarray) -> list[dict]:
    """Planted defects (major ones), natural crossings and natural inward branches, see module docs."""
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
    # A natural inward branch inside another target's cut, or carrying a planted one, is not a cut of its own.
    targets = {ax.id for ax in arch.axes if ax.id in planted or ax.id in done}
    inside = {a for t in targets for a in _subtree(arch, t) if a != t}
    for aid, radial in sorted(natural_inward(arch).items()):
        if aid in targets or aid in inside or targets & set(_subtree(arch, aid)):
            continue
        out.append(_entry(arch, sk, M, arch.axes[aid], "inward", False, {"radial_angle_deg": radial}) | {"optional": True})
    for k, e in enumerate(out):
        e["id"] = k
        e.setdefault("optional", False)
    return out


def _subtree(arch, aid: int) -> list[int]:
    out, stack = [], [aid]
    while stack:
        a = stack.pop()
        out.append(a)
        stack.extend(arch.axes[a].children)
    return out
