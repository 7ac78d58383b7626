"""Planted pruning defects: branches a grower would remove, grown on purpose with known geometry.

=============  ======================================================================
kind           what is planted (all major: radius 0.32-0.42 of the parent's, at least 14 mm)
=============  ======================================================================
water_sprout   a near-vertical (<= 10 deg from vertical) vigorous shoot on a scaffold, 0.8-1.4 m
competing      a lateral of 0.72-0.85 the parent's radius, 15-28 deg from the parent's axis,
               nearly as long as the rest of the parent
inward         a lateral heading horizontally (5-25 deg up) toward the trunk axis
crossing       a straight lateral aimed at a neighbouring scaffold so that its bark passes that
               scaffold's bark 3-15 mm away (aimed again once all radii are known)
hanger         a lateral hanging 30-55 deg below horizontal
=============  ======================================================================
"""

from __future__ import annotations

import numpy as np

from treeskel.synth.architecture import MAJOR_STEP, UP, Axis, _elevation, _unit, direction, grow

DEFECT_KINDS = ("water_sprout", "competing", "inward", "crossing", "hanger")


def _radial(p: np.ndarray) -> np.ndarray:
    h = np.array([p[0], p[1], 0.0])
    n = np.linalg.norm(h)
    return h / n if n > 1e-6 else np.array([1.0, 0, 0])


def plant(cd, kind: str, k: int, sc: list[dict]) -> dict | None:
    rng = cd.rng
    c = sc[k]
    pts, s = c["pts"], c["s"]
    L = s[-1]

    def node_at(lo, hi):
        return int(np.clip(np.searchsorted(s, rng.uniform(lo, hi) * L), 2, len(s) - 4))

    base = {"defect": kind, "order": 2}
    if kind == "water_sprout":
        j = node_at(0.25, 0.5)
        d0 = direction(UP, rng.uniform(0, 10), rng.uniform(0, 2 * np.pi))
        length = rng.uniform(0.8, 1.4)
        grow_fn = _grower(cd, pts[j], d0, length, 0.2, lambda f: 1.0, 60, 90)
        return _planted(base, kind, j, d0, length, grow_fn, rng.uniform(0.32, 0.42))
    if kind == "competing":
        j = node_at(0.22, 0.4)
        d = _unit(pts[j + 1] - pts[j])
        dd = None
        for _ in range(16):
            cand = direction(d, rng.uniform(15, 28), rng.uniform(0, 2 * np.pi))
            if _elevation(cand) >= _elevation(d) - 5:
                dd = cand
                break
        dd = dd if dd is not None else direction(d, 20, 0)
        length = (L - s[j]) * rng.uniform(0.7, 0.9)
        grow_fn = _grower(cd, pts[j], dd, length, 0.35, lambda f: 0.15, -5, 80)
        return _planted(base, kind, j, dd, length, grow_fn, rng.uniform(0.72, 0.85), min_radius=None)
    if kind == "inward":
        j = node_at(0.35, 0.6)
        rad = np.hypot(*pts[j][:2])
        if rad < 0.7:
            return None
        el = np.radians(rng.uniform(5, 25))
        dd = np.cos(el) * -_radial(pts[j]) + np.sin(el) * UP
        length = min(rng.uniform(0.6, 1.0), 0.55 * rad)
        grow_fn = _grower(cd, pts[j], dd, length, 0.12, lambda f: 0.0, -10, 40)
        return _planted(base, kind, j, dd, length, grow_fn, rng.uniform(0.32, 0.42))
    if kind == "hanger":
        j = node_at(0.3, 0.6)
        h = _radial(pts[j])
        ang = rng.choice([-1, 1]) * rng.uniform(0.3, 1.2)
        h = np.array([h[0] * np.cos(ang) - h[1] * np.sin(ang), h[0] * np.sin(ang) + h[1] * np.cos(ang), 0])
        el = np.radians(rng.uniform(-55, -30))
        dd = np.cos(el) * h + np.sin(el) * UP
        length = rng.uniform(0.5, 0.9)
        grow_fn = _grower(cd, pts[j], dd, length, 0.15, lambda f: -0.2, -75, -15)
        return _planted(base, kind, j, dd, length, grow_fn, rng.uniform(0.32, 0.42))
    if kind == "crossing":
        n = len(sc)
        order = sorted(range(n), key=lambda i: sc[i]["az"])
        pos = order.index(k)
        oi = order[(pos + rng.choice([-1, 1])) % n]
        other = sc[oi]
        j = node_at(0.3, 0.55)
        P = pts[j]
        # aim at the neighbour where it is about as far from the trunk as the fork, a little further out
        rho_b = np.hypot(other["pts"][:, 0], other["pts"][:, 1])
        want = np.hypot(P[0], P[1]) + rng.uniform(0.1, 0.35)
        qi = int(np.argmin(np.abs(rho_b - want) + 10 * (other["s"] < 0.4)))
        qi = min(qi, len(other["pts"]) - 2)
        Q = other["pts"][qi]
        if np.linalg.norm(Q - P) > 1.8 or np.linalg.norm(Q - P) < 0.3:
            return None
        dB = _unit(other["pts"][qi + 1] - Q)
        nrm = np.cross(Q - P, dB)
        if np.linalg.norm(nrm) < 1e-6:
            return None
        rad = 0.016
        Qp = Q + _unit(nrm) * rng.choice([-1, 1]) * (other["r"] + rad + rng.uniform(0.0, 0.01))
        dd = _unit(Qp - P)
        length = float(np.linalg.norm(Qp - P) + rng.uniform(0.2, 0.4))
        grow_fn = _grower(cd, P, dd, length, 0.0, lambda f: 0.0, -90, 90)
        # Arguments are evaluated left to right: the ratio is drawn before the gap, as the trees' seeds expect.
        return _planted(base, kind, j, dd, length, grow_fn, rng.uniform(0.32, 0.42),
                        crosses_leading=oi + 1, gap=float(rng.uniform(0.003, 0.015)))
    raise ValueError(kind)


def _planted(base: dict, kind: str, j: int, d: np.ndarray, length: float, grow_fn, ratio: float,
             min_radius: float | None = 0.014, **more) -> dict:
    """The spec of a planted branch; ``min_radius`` keeps thin defects major (None: the parent's taper decides)."""
    spec = base | {"node": j, "ratio": ratio, "dir": d, "length": length, "kind": kind, "grow": grow_fn, **more}
    if min_radius is not None:
        spec["min_radius"] = min_radius
    return spec


def _grower(cd, start, d0, length, curvature, tropism, lo, hi):
    def g(first):
        return grow(cd.rng, start, d0, length, MAJOR_STEP, first, curvature, tropism, lo, hi)

    return g


def _rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def aim_crossing(axes: list[Axis], ax: Axis) -> None:
    """Turn a planted crossing branch (straight) about its fork so that its bark passes the other
    scaffold's bark at exactly the planted gap, now that all radii are known. Its shoots turn with it."""
    other = [a for a in axes if a.kind == "scaffold" and a.leading == ax.info.get("crosses_leading")]
    if not other or len(ax.pts) < 3:
        return
    B = other[0]
    gap = ax.info.get("gap", 0.01)
    P = ax.pts[0]
    sub = [ax.id]
    k = 0
    while k < len(sub):
        sub.extend(axes[sub[k]].children)
        k += 1
    # the other scaffold every 5 mm
    seg = np.diff(B.pts, axis=0)
    k = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / 0.005).astype(int))
    j = np.repeat(np.arange(len(seg)), k)
    f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / k[j]
    BP = B.pts[j] + f[:, None] * seg[j]
    BR = B.r_out[j] + f * (B.r_in[j + 1] - B.r_out[j])
    for _ in range(12):
        d = _unit(ax.pts[-1] - P)
        L = np.linalg.norm(ax.pts[-1] - P)
        t = np.clip((BP - P) @ d, 0, L)
        foot = P + t[:, None] * d
        dist = np.linalg.norm(BP - foot, axis=1)
        q = int(np.argmin(dist - BR))
        Q, rq, tq = BP[q], BR[q], t[q]
        sq = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ax.pts, axis=0), axis=1))])
        rc = float(np.interp(tq, sq, ax.r_in))
        off = foot[q] - Q
        n = _unit(off) if np.linalg.norm(off) > 1e-6 else _unit(np.cross(d, BP[min(q + 1, len(BP) - 1)] - Q))
        target = Q + n * (rq + rc + gap)
        d_new = _unit(target - P)
        R = _rotation(d, d_new)
        for a in sub:
            axes[a].pts = (axes[a].pts - P) @ R.T + P
