"""The branching structure of a synthetic high-stem orchard tree, in the levelled local frame.

The local frame has z up, the ground at z = 0 and the trunk base at the origin. The tree is a set of
:class:`Axis` objects (trunk, scaffolds, laterals, shoots), each a polyline of nodes with a radius per
node. A child axis starts at a node of its parent (its first node is that fork position, on the
parent's axis).

Radii follow the pipe model at every fork: the parent's radius before the fork ``r`` and after it
``r'`` satisfy ``r**a = r'**a + sum(r_child**a)`` with ``a = SynthParams.pipe_exponent``. Between forks
an axis tapers slowly (a stand-in for the twigs and foliage the model does not carry).

Major and minor (the split the branch classifier learns)
--------------------------------------------------------
An axis is **major** (part of the skeleton, labelled trunk or leading branch) when its base radius is
at least :data:`MAJOR_MIN_RADIUS` (10.5 mm) and it is at least :data:`MAJOR_MIN_LENGTH` (0.4 m) long.
A major axis ends where its radius would drop below :data:`MAJOR_END_RADIUS` (10 mm); the tip then
continues as a thin minor extension shoot. Every **minor** shoot (label 3) has a base radius of at
most :data:`MINOR_MAX_RADIUS` (7 mm). So a major surface is never thinner than 10 mm radius and a
minor one never thicker than 7 mm: the split is geometric and leaves a gap a classifier can learn.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAJOR_MIN_RADIUS = 0.0105
MAJOR_END_RADIUS = 0.010
MAJOR_MIN_LENGTH = 0.4
MINOR_MAX_RADIUS = 0.007
MINOR_MIN_RADIUS = 0.002
MAJOR_STEP = 0.04
TRUNK_STEP = 0.05
MINOR_STEP = 0.03
UP = np.array([0.0, 0.0, 1.0])


@dataclass
class Axis:
    """One branch axis: a polyline from its fork on the parent to its tip.

    ``r_in[j]`` is the radius arriving at node j (the node's radius in the skeleton), ``r_out[j]`` the
    radius leaving it (smaller at a fork, by the pipe model). Segment j runs from node j to j+1 with
    radius ``r_out[j]`` to ``r_in[j+1]``.
    """

    id: int
    parent: int
    parent_node: int
    kind: str
    order: int
    leading: int
    major: bool
    pts: np.ndarray
    r_in: np.ndarray = field(default_factory=lambda: np.zeros(0))
    r_out: np.ndarray = field(default_factory=lambda: np.zeros(0))
    defect: str | None = None
    children: list[int] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.pts, axis=0), axis=1).sum())


@dataclass
class Architecture:
    """All axes of one tree; ``axes[0]`` is the trunk."""

    axes: list[Axis]
    pipe_exponent: float
    clear_stem: float
    trunk_top: float
    ellipticity: float
    ellipse_phase: float
    bark: np.ndarray  # (m, 4) ridges: angular frequency, phase, along-axis wavenumber, amplitude

    def majors(self) -> list[Axis]:
        return [a for a in self.axes if a.major]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = _unit(np.cross(d, a))
    return u, np.cross(d, u)


def _elevation(d: np.ndarray) -> float:
    return float(np.degrees(np.arcsin(np.clip(d[2] / np.linalg.norm(d), -1, 1))))


def grow(rng, start, d0, length, step, first_step, curvature, tropism, min_elev=-10.0, max_elev=90.0):
    """Axis points from ``start``: smooth random bending (an Ornstein-Uhlenbeck process on the
    curvature vector) plus a tropism ``tropism(f)`` (rad/m toward +z, f = fraction of length)."""
    s = [0.0]
    if first_step < length:
        s.append(first_step)
    while s[-1] + step * 0.5 < length:
        s.append(min(s[-1] + step, length))
    if s[-1] < length - 1e-9:
        s.append(length)
    s = np.asarray(s)
    pts = np.empty((len(s), 3))
    pts[0] = start
    d = _unit(np.asarray(d0, float))
    b = np.zeros(3)
    rho = 0.85
    for j in range(1, len(s)):
        ds = s[j] - s[j - 1]
        b = rho * b + np.sqrt(1 - rho**2) * rng.normal(size=3)
        b -= d * (b @ d)
        f = s[j] / length
        d = _unit(d + ds * (curvature * b + tropism(f) * UP))
        el = _elevation(d)
        if el < min_elev or el > max_elev:
            target = np.radians(np.clip(el, min_elev, max_elev))
            h = d.copy()
            h[2] = 0
            h = _unit(h) if np.linalg.norm(h) > 1e-9 else np.array([1.0, 0, 0])
            d = np.cos(target) * h + np.sin(target) * UP
        pts[j] = pts[j - 1] + ds * d
    return pts, s


def direction(parent_dir, angle_deg, roll_rad):
    """A direction at ``angle_deg`` from ``parent_dir``, rolled by ``roll_rad`` around it."""
    p = _unit(np.asarray(parent_dir, float))
    u, v = _perp_basis(p)
    a = np.radians(angle_deg)
    return _unit(np.cos(a) * p + np.sin(a) * (np.cos(roll_rad) * u + np.sin(roll_rad) * v))


class _Builder:
    def __init__(self, rng: np.random.Generator, a: float):
        self.rng = rng
        self.a = a
        self.axes: list[Axis] = []

    def add(self, **kw) -> Axis:
        ax = Axis(id=len(self.axes), **kw)
        self.axes.append(ax)
        if ax.parent >= 0:
            self.axes[ax.parent].children.append(ax.id)
        return ax

    def radii(self, ax: Axis, s: np.ndarray, r0: float, taper: float, forks: dict[int, list[dict]], major: bool) -> int:
        """Walk the axis: taper, and the pipe-model drop at every fork.

        ``forks[j]`` lists the children at node j as dicts with ``ratio`` (of the parent's radius
        there), ``share`` (of the parent's ``r**a``) or ``radius``; the walk writes the radius given
        to each child into ``child["r"]``. The parent's drop from ``r`` to ``(r**a - sum r_c**a)**(1/a)``
        is spread over a collar of two child radii past the fork (no step in the bark), so the pipe
        model holds between the radius at the fork node and the radius one collar further on.
        A major axis ends before its radius falls below MAJOR_END_RADIUS; returns the kept node count.
        """
        n = len(s)
        r_in = np.empty(n)
        ramps: list[tuple[float, float, float]] = []  # (start s, length, ratio)
        end = n
        for j in range(n):
            r = r0 * np.exp(-taper * s[j])
            for sf, dl, ratio in ramps:
                r *= 1 + (ratio - 1) * min(max((s[j] - sf) / dl, 0.0), 1.0)
            if major and r < MAJOR_END_RADIUS:
                end = j
                break
            r_in[j] = r
            kids = forks.get(j, [])
            for c in kids:
                if "ratio" in c:
                    c["r"] = min(max(c["ratio"] * r, c.get("min_radius", 0.0)), 0.9 * r)
                elif "share" in c:
                    c["r"] = (c["share"] * r**self.a) ** (1 / self.a)
                else:
                    c["r"] = min(c["radius"], 0.6 * r)
            if kids:
                rest = max(r**self.a - sum(c["r"] ** self.a for c in kids), 0.0)
                ramps.append((s[j], max(2 * max(c["r"] for c in kids), 0.02), rest ** (1 / self.a) / r))
        ax.pts = ax.pts[:end]
        ax.r_in = r_in[:end]
        ax.r_out = r_in[:end].copy()
        return end
