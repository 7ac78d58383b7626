"""Designing one tree: trunk, scaffolds, laterals, minor shoots and planted pruning defects.

All lengths in metres, angles in degrees, in the levelled local frame (see
:mod:`treeskel.synth.architecture`). The design draws every random number from the one Generator
it is given, in a fixed order, so a seed gives one tree.

Natural branches are grown so that they do not look like pruning targets: laterals are 0.3-0.47 of
their parent's radius, leave it at 35-62 deg, never head into the crown, never hang below -10 deg
and keep 4 cm clear of other major branches (else they are re-grown or stopped short); minor
shoots stop short of other wood. The planted defects are the deliberate exceptions (see
:mod:`treeskel.synth.defects`); natural crossings that still happen are in the pruning truth.

The crown: a clear stem of ``clear_stem``, then ``n_leading`` scaffolds leaving the trunk 12-25 cm
apart along it (the last two from the trunk's top), 40-70 deg from vertical with evenly spread
azimuths, 2.3-3.6 m long (times a per-tree size of 0.95-1.3), curving up toward their tips; or,
with ``central_leader``, the last one a near-vertical leader (the pyramid crown). Scaffolds carry
major laterals every 22-50 cm, laterals their own laterals, every major axis minor shoots per
metre (8-9; 22 % near-vertical water sprouts on near-horizontal parents, 15 % spurs).
"""

from __future__ import annotations

import numpy as np

from treeskel.synth.architecture import (
    MAJOR_MIN_LENGTH,
    MAJOR_MIN_RADIUS,
    MAJOR_STEP,
    MINOR_MAX_RADIUS,
    MINOR_MIN_RADIUS,
    MINOR_STEP,
    TRUNK_STEP,
    UP,
    Architecture,
    Axis,
    _Builder,
    _elevation,
    _unit,
    direction,
    grow,
)
from treeskel.synth.defects import aim_crossing, plant


def _radial(p: np.ndarray) -> np.ndarray:
    h = np.array([p[0], p[1], 0.0])
    n = np.linalg.norm(h)
    return h / n if n > 1e-6 else np.array([1.0, 0, 0])


def _exit_step(r_parent: float, d_parent: np.ndarray, d_child: np.ndarray) -> float:
    """Distance along the child axis to leave the parent's tube."""
    sin = np.linalg.norm(np.cross(_unit(d_parent), _unit(d_child)))
    return float(min(r_parent / max(sin, 0.35), 3 * r_parent) + 0.005)


def _axis_dir(ax: Axis, j: int) -> np.ndarray:
    k = min(j, len(ax.pts) - 2)
    return _unit(ax.pts[k + 1] - ax.pts[k])


class CrownDesigner:
    def __init__(self, rng: np.random.Generator, pipe_exponent: float, size: float):
        self.rng = rng
        self.b = _Builder(rng, pipe_exponent)
        self.size = size
        self.obstacles: dict = {}  # key -> (points every ~2 cm, radius there)

    def add_obstacle(self, key, pts: np.ndarray, radius) -> None:
        from scipy.spatial import cKDTree

        seg = np.diff(pts, axis=0)
        L = np.linalg.norm(seg, axis=1)
        k = np.maximum(1, np.ceil(L / 0.02).astype(int))
        j = np.repeat(np.arange(len(L)), k)
        f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / k[j]
        r = np.broadcast_to(np.asarray(radius, float), (len(pts),))
        P = pts[j] + f[:, None] * seg[j]
        R = r[j] + f * (r[j + 1] - r[j])
        self.obstacles[key] = (P, R, cKDTree(P), P.min(axis=0) - R.max(), P.max(axis=0) + R.max())

    def conflict(self, pts: np.ndarray, s: np.ndarray, r: float, exclude, margin: float = 0.04,
                 skip: float = 0.15) -> float | None:  # fmt: skip
        """Arc length of the first place where a tube of radius r along pts comes within
        ``margin`` of another major branch's bark (None: clear). The first ``skip`` m are not checked."""
        far = s > skip
        if not far.any():
            return None
        q, sq = pts[far], s[far]
        lo, hi = q.min(axis=0) - r - margin, q.max(axis=0) + r + margin
        first = None
        for key, (_, R, tree, olo, ohi) in self.obstacles.items():
            if key == exclude or np.any(hi < olo) or np.any(lo > ohi):
                continue
            d, i = tree.query(q, k=1)
            bad = np.flatnonzero(d - R[i] - r < margin)
            if len(bad) and (first is None or sq[bad[0]] < first):
                first = float(sq[bad[0]])
        return first

    # --- minor shoots -------------------------------------------------------------------
    def minor(self, parent: Axis, j: int, r0: float, kind: str, d0: np.ndarray, length: float) -> Axis:
        rng = self.rng
        start = parent.pts[j]
        first = _exit_step(parent.r_in[j], _axis_dir(parent, j), d0)
        if kind == "sprout":
            trop, curv, lo, hi = (lambda f: 1.2), 0.4, 40.0, 90.0
        else:
            up = rng.uniform(-0.2, 0.8)
            trop, curv, lo, hi = (lambda f, up=up: up), 0.9, -35.0, 85.0
        pts, s = grow(rng, start, d0, max(length, first + 0.02), MINOR_STEP, first, curv, trop, lo, hi)
        # a shoot does not grow through other wood: it stops short of it
        hit = self.conflict(pts, s, r0, exclude=parent.id, margin=0.005, skip=first)
        if hit is not None:
            end = max(2, int(np.searchsorted(s, hit - 0.02)))
            pts, s = pts[:end], s[:end]
        tip = max(0.0012, 0.3 * r0)
        r = r0 + (tip - r0) * (s / s[-1])
        ax = self.b.add(
            parent=parent.id,
            parent_node=j,
            kind=kind,
            order=parent.order + 1,
            leading=parent.leading,
            major=False,
            pts=pts,
            r_in=r,
            r_out=r.copy(),
        )
        return ax

    def shoots(self, ax: Axis, s: np.ndarray, busy: set[int], density: float) -> list[tuple]:
        """Plan minor shoots along a major axis: (node, kind, radius, direction, length)."""
        rng = self.rng
        plans = []
        n = len(ax.pts)
        for j in range(2, n - 1):
            if any(abs(j - b) <= 1 for b in busy):
                continue
            if rng.random() > density * (s[j] - s[j - 1]):
                continue
            d = _axis_dir(ax, j)
            horizontalish = _elevation(d) < 50
            u = rng.random()
            if horizontalish and u < 0.22:
                kind = "sprout"
                length = rng.uniform(0.25, 1.0) * self.size
                rad = rng.uniform(0.0035, MINOR_MAX_RADIUS)
                dd = direction(UP, rng.uniform(0, 15), rng.uniform(0, 2 * np.pi))
            elif u < 0.37:
                kind = "spur"
                length = rng.uniform(0.03, 0.1)
                rad = rng.uniform(0.003, 0.006)
                dd = direction(d, rng.uniform(40, 90), rng.uniform(0, 2 * np.pi))
            else:
                kind = "shoot"
                length = float(np.exp(rng.uniform(np.log(0.08), np.log(0.6)))) * self.size
                rad = float(
                    np.clip((0.0018 + 0.009 * length) * rng.uniform(0.8, 1.2), MINOR_MIN_RADIUS, MINOR_MAX_RADIUS)
                )
                dd = direction(d, rng.uniform(30, 75), rng.uniform(0, 2 * np.pi))
                if _elevation(dd) < -30:
                    dd = _unit(dd + UP)
            plans.append((j, kind, rad, dd, length))
        return plans

    # --- major axes ---------------------------------------------------------------------
    def laterals(self, ax: Axis, s: np.ndarray, order: int) -> list[dict]:
        """Plan natural major laterals (they may still end up minor if too thin)."""
        rng = self.rng
        L = s[-1]
        plans = []
        pos = max(0.35, 0.12 * L) + rng.uniform(0, 0.2)
        roll_prev = rng.uniform(0, 2 * np.pi)
        while pos < 0.85 * L:
            j = int(np.searchsorted(s, pos))
            if 2 <= j < len(s) - 3:
                d = _axis_dir(ax, j)
                best = None
                for _ in range(16):
                    roll = roll_prev + np.pi + rng.normal(0, 0.8)
                    dd = direction(d, rng.uniform(35, 62), roll)
                    el = _elevation(dd)
                    outward = _radial(ax.pts[j]) @ _unit(np.array([dd[0], dd[1], 0.0]) + 1e-9)
                    if -10 < el < 72 and (outward > 0.05 or np.hypot(*ax.pts[j][:2]) < 0.3):
                        best = (roll, dd)
                        break
                if best is not None:
                    roll_prev = best[0]
                    remaining = L - s[j]
                    length = min(remaining * rng.uniform(0.4, 0.75) + 0.2, 1.8 * self.size)
                    plans.append(
                        {
                            "node": j,
                            "ratio": rng.uniform(0.3, 0.47),
                            "dir": best[1],
                            "length": length,
                            "kind": "lateral",
                            "order": order + 1,
                        }
                    )
            pos += rng.uniform(0.22, 0.5) * self.size
        return plans

    def major(
        self,
        parent: Axis | None,
        j: int,
        kind: str,
        order: int,
        leading: int,
        r0: float,
        pts,
        s,
        taper: float,
        children: list[dict],
        shoot_density: float,
        defect: str | None = None,
        max_order: int = 3,
    ) -> Axis:
        """Finish a major axis whose geometry is grown: radii, children, tip extension."""
        rng = self.rng
        ax = self.b.add(
            parent=-1 if parent is None else parent.id,
            parent_node=j,
            kind=kind,
            order=order,
            leading=leading,
            major=True,
            pts=pts,
            defect=defect,
        )
        busy = {c["node"] for c in children}
        shoots = self.shoots(ax, s, busy, shoot_density)
        forks: dict[int, list[dict]] = {}
        for c in children:
            forks.setdefault(c["node"], []).append(c)
        for sh in shoots:
            forks.setdefault(sh[0], []).append({"radius": min(sh[2], 0.45 * r0), "minor": sh})
        for _ in range(2):
            end = self.b.radii(ax, s.copy(), r0, taper, forks, major=True)
            demoted = False
            for c in children:
                if (
                    "minor" not in c
                    and c["node"] < end
                    and (c.get("r", 1) < MAJOR_MIN_RADIUS or c["length"] < MAJOR_MIN_LENGTH)
                ):
                    rad = min(MINOR_MAX_RADIUS * rng.uniform(0.75, 1.0), 0.45 * c.get("r", 1))
                    c.pop("ratio", None)
                    c["radius"] = rad
                    c["minor"] = (c["node"], "shoot", rad, c["dir"], min(c["length"], 0.6))
                    demoted = True
            if not demoted:
                break
        ax.pts = pts[:end]
        if kind == "scaffold":
            self.obstacles.pop(("scaffold", leading), None)
        if kind != "trunk" and len(ax.pts) >= 2:
            self.add_obstacle(ax.id, ax.pts, ax.r_in)
        for c in [c for cs in forks.values() for c in cs]:
            if c["node"] >= end if "node" in c else c["minor"][0] >= end:
                continue
            if "minor" in c:
                jj, k, _, dd, length = c["minor"]
                self.minor(ax, jj, c["r"], k, dd, length)
            else:
                self.child_major(ax, c, max_order)
        # a thin extension shoot continues every major tip
        tip = len(ax.pts) - 1
        if tip >= 1:
            r_ext = min(MINOR_MAX_RADIUS * rng.uniform(0.7, 1.0), 0.65 * ax.r_in[tip])
            d = _axis_dir(ax, tip)
            self.minor(ax, tip, r_ext, "extension", d, rng.uniform(0.15, 0.45) * self.size)
        return ax

    def child_major(self, parent: Axis, c: dict, max_order: int) -> Axis:
        rng = self.rng
        j = c["node"]
        d0 = c["dir"]
        first = _exit_step(parent.r_in[j], _axis_dir(parent, j), d0)
        kind = c["kind"]
        L = c["length"]
        if kind == "lateral":
            # natural laterals keep clear of other branches (crossings are planted defects only):
            # try other headings, else stop the lateral short of the conflict
            pd = _axis_dir(parent, j)
            for attempt in range(8):
                if attempt:
                    d0 = direction(pd, rng.uniform(35, 62), rng.uniform(0, 2 * np.pi))
                    if _elevation(d0) < -10 or _elevation(d0) > 72:
                        continue
                up = rng.uniform(0.05, 0.45)
                droop = rng.uniform(0.0, 0.35)
                pts, s = grow(
                    rng, parent.pts[j], d0, L, MAJOR_STEP, first, 0.45, lambda f, up=up, dr=droop: up - dr * f, -10, 75
                )
                s_conflict = self.conflict(pts, s, c["r"], exclude=parent.id)
                if s_conflict is None:
                    break
            if s_conflict is not None:
                end = max(2, int(np.searchsorted(s, s_conflict - 0.1)))
                pts, s = pts[:end], s[:end]
        else:
            pts, s = c["grow"](first)
        taper = np.log(max(c["r"] / max(0.011, 0.35 * c["r"]), 1.01)) / max(s[-1], 0.1) * 0.6
        if c.get("defect") in ("crossing", "water_sprout", "inward", "hanger"):
            # planted defects keep their size to the tip (they must stay major to be scored)
            taper = 0.02
        kids = []
        if kind == "lateral" and c["order"] < max_order and L > 0.7:
            kids = self.laterals_light(pts, s, c["order"])
        ax = self.major(
            parent, j, kind, c["order"], parent.leading, c["r"], pts, s, taper, kids,
            shoot_density=1.5 if c.get("defect") else 8.0,
            defect=c.get("defect"),
        )  # fmt: skip
        ax.info.update({k: c[k] for k in ("crosses_leading", "gap") if k in c})
        return ax

    def laterals_light(self, pts, s, order):
        tmp = Axis(id=-1, parent=-1, parent_node=0, kind="tmp", order=order, leading=0, major=True, pts=pts)
        return [p for p in self.laterals(tmp, s, order) if p["length"] >= MAJOR_MIN_LENGTH]


def design(
    rng: np.random.Generator,
    clear_stem: float,
    n_leading: int,
    trunk_radius: float,
    pipe_exponent: float,
    defects: list[str],
    central_leader: bool = False,
) -> Architecture:
    """Draw one tree. With ``central_leader`` the last leading branch is a near-vertical leader
    continuing the trunk (the classic pyramid crown of meadow orchards); the others are scaffolds
    at 40-70 deg from vertical."""
    size = rng.uniform(0.95, 1.3)
    cd = CrownDesigner(rng, pipe_exponent, size)
    a = pipe_exponent
    # --- trunk ----------------------------------------------------------------------------
    # scaffolds leave the trunk 12-25 cm apart along it (the crown base)
    zone = (n_leading - 2) * rng.uniform(0.12, 0.25)
    n_j = n_leading - 1
    heights = clear_stem + zone * np.linspace(0, 1, n_j) ** rng.uniform(0.8, 1.2)
    lean = np.radians(rng.uniform(0, 5))
    lean_az = rng.uniform(0, 2 * np.pi)
    d0 = np.array([np.sin(lean) * np.cos(lean_az), np.sin(lean) * np.sin(lean_az), np.cos(lean)])
    tpts, ts = grow(
        rng, np.zeros(3), d0, heights[-1] / np.cos(lean) + 0.1, TRUNK_STEP, TRUNK_STEP, 0.04, lambda f: 0.05, 75, 90
    )
    jn = [int(np.argmin(np.abs(tpts[:, 2] - h))) for h in heights]
    for i in range(1, len(jn)):
        jn[i] = max(jn[i], jn[i - 1] + 1)
    top = jn[-1]
    tpts, ts = tpts[: top + 1], ts[: top + 1]
    flare = rng.uniform(0.12, 0.35)
    taper_t = rng.uniform(0.01, 0.05)
    r_base = trunk_radius * np.exp(taper_t * 1.0)
    trunk = cd.b.add(parent=-1, parent_node=0, kind="trunk", order=0, leading=0, major=True, pts=tpts)
    # scaffold sizes by the pipe model: each junction takes a share of the remaining r**a
    forks: dict[int, list[dict]] = {}
    for i, j in enumerate(jn):
        remaining = n_leading - i
        if i < len(jn) - 1:
            forks[j] = [{"share": rng.uniform(0.8, 1.2) / remaining}]
        else:
            u = rng.uniform(0.4, 0.55) if central_leader else rng.uniform(0.4, 0.6)
            forks[j] = [{"share": u}, {"share": 1 - u}]
    cd.b.radii(trunk, ts, r_base, taper_t, forks, major=False)
    f = 1 + flare * np.exp(-tpts[:, 2] / 0.12)
    trunk.r_in = trunk.r_in * f
    trunk.r_out = trunk.r_out * f
    r_in = trunk.r_in
    scaffold_nodes = [j for j in jn for _ in forks[j]]
    scaffold_r = [c["r"] for j in jn for c in forks[j]]
    # --- scaffold geometry first (crossing defects aim at a neighbour) ----------------------
    n = n_leading
    n_side = n - 1 if central_leader else n
    az0 = rng.uniform(0, 2 * np.pi)
    az = az0 + 2 * np.pi * np.arange(n_side) / n_side + rng.normal(0, 0.12 * 2 * np.pi / n_side, n_side)
    az = np.append(az[rng.permutation(n_side)], az0)[:n]
    sc = []
    for k in range(n):
        j = scaffold_nodes[k]
        leader = central_leader and k == n - 1
        theta = rng.uniform(0, 12) if leader else rng.uniform(40, 70)
        dd = np.array(
            [
                np.sin(np.radians(theta)) * np.cos(az[k]),
                np.sin(np.radians(theta)) * np.sin(az[k]),
                np.cos(np.radians(theta)),
            ]
        )
        L = rng.uniform(2.3, 3.6) * size
        up = rng.uniform(0.15, 0.45)
        droop = rng.uniform(0.0, 0.2)
        if leader:
            L, up, droop = rng.uniform(2.0, 3.2) * size, rng.uniform(0.4, 0.8), 0.0
        first = _exit_step(r_in[j], _axis_dir(trunk, min(j, len(tpts) - 2)), dd)
        for _ in range(8):
            # scaffolds keep clear of each other (more than 30 cm out from the trunk)
            pts, s = grow(rng, tpts[j], dd, L, MAJOR_STEP, first, 0.35, lambda f, up=up, dr=droop: up * (1 - f) - dr * f,
                          -5, 90 if leader else 80)  # fmt: skip
            if cd.conflict(pts[s > 0.3], s[s > 0.3], scaffold_r[k], exclude=None, margin=0.08) is None:
                break
            up, droop = rng.uniform(0.15, 0.45), rng.uniform(0.0, 0.2)
        sc.append({"node": j, "r": scaffold_r[k], "pts": pts, "s": s, "az": az[k]})
        cd.add_obstacle(("scaffold", k + 1), pts, scaffold_r[k])
    # planted defects, each on its own scaffold where possible
    plans: list[list[dict]] = [[] for _ in range(n)]
    hosts = rng.permutation(n_side)
    for i, kind in enumerate(defects):
        k = int(hosts[i % n_side])
        p = plant(cd, kind, k, sc)
        if p is not None:
            plans[k].append(p)
    for k in range(n):
        c = sc[k]
        fake = Axis(id=-1, parent=-1, parent_node=0, kind="tmp", order=1, leading=0, major=True, pts=c["pts"])
        nat = cd.laterals(fake, c["s"], 1)
        taken = {p["node"] for p in plans[k]}
        nat = [p for p in nat if all(abs(p["node"] - t) > 3 for t in taken)]
        taper = np.log(max(c["r"] / 0.014, 1.01)) / c["s"][-1] * 0.5
        cd.major(
            trunk, c["node"], "scaffold", 1, k + 1, c["r"], c["pts"], c["s"], taper, plans[k] + nat, shoot_density=9.0
        )
    # a few epicormic shoots on the trunk itself
    for _ in range(int(rng.integers(0, 4))):
        j = int(rng.integers(2, max(3, jn[0] - 2)))
        dd = direction(d0, rng.uniform(30, 70), rng.uniform(0, 2 * np.pi))
        cd.minor(trunk, j, rng.uniform(0.003, 0.006), "shoot", dd, rng.uniform(0.1, 0.4))
    for ax in cd.b.axes:
        if ax.defect == "crossing":
            aim_crossing(cd.b.axes, ax)
    # leading ids in order of junction height (scaffolds were added in that order)
    return Architecture(
        axes=cd.b.axes,
        pipe_exponent=a,
        clear_stem=float(tpts[jn[0], 2]),
        trunk_top=float(tpts[top, 2]),
        ellipticity=float(rng.uniform(0.01, 0.04)),
        ellipse_phase=float(rng.uniform(0, np.pi)),
        bark=np.column_stack(
            [rng.integers(8, 30, 6), rng.uniform(0, 2 * np.pi, 6), rng.uniform(2, 12, 6), rng.uniform(0.0008, 0.002, 6)]
        ),
    )
