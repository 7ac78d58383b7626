"""What the pruning rules look at: the graph's segments as arrays, branch axes, volumes, cut points.

A *lateral* is a segment that does not carry its parent's axis on (``continues_parent`` false);
its *axis* is the lateral followed by the chain of segments that continue it. Rules judge laterals
by their axis (a water sprout is vertical over its first metre, not over the few centimetres to its
first twig), and a cut at a lateral's base removes the lateral's whole subtree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from treeskel.errors import TreeskelError
from treeskel.geometry.segments import (
    angle_between,
    axis_offset,
    elevation_azimuth,
    parent_direction,
    radial_angle,
    trunk_axis,
)
from treeskel.geometry.support import support as chain_support
from treeskel.geometry.support import typical_support
from treeskel.geometry.topology import Topology
from treeskel.schema import RuleHit, Segment, TreeGraph

#: Length of a branch axis over which a lateral's direction is judged, m: long enough to see past
#: the bend at the collar, short enough that a branch drooping under its own weight far out still
#: counts by how it leaves its parent.
AXIS_SPAN = 1.0
#: Length over which the parent's direction at a junction is taken, m.
PARENT_SPAN = 0.2
#: A branch's base diameter is taken this far past where it leaves the parent's bark, m: a hand's
#: width out, clear of the collar's swelling and of the parent's own wood that a junction placed short
#: of the fork hangs on the branch's first few cm (smoothing, which never lets a branch thicken toward
#: its tip, carries that thickness on for a node or two). A real branch tapers by well under a
#: millimetre over it. (At 5 cm, natural laterals of ratio 0.40 were measured at 0.57. The median of
#: five readings over 5-15 cm gave the same figures everywhere, as the smoothed radii only fall.)
BASE_OFFSET = 0.1
#: Below this junction angle the branch's axis line is not followed back to the parent's, deg: at a
#: narrow fork a small error in the line moves the meeting point by that error over sin(angle) along
#: the parent (3-4 times at 15-20 deg). There the cut comes from how the two arms part instead
#: (:meth:`Context._parting_cut`).
VIRTUAL_CUT_MIN_ANGLE = 45.0
#: Where a narrow fork's two arms are compared to find where they part, m along the branch from
#: the junction, and the step between compared points.
PARTING_WINDOW = (0.05, 0.35)
PARTING_STEP = 0.025
#: A cut (collar offset included) moved further than this back before the junction is not believed, m.
PARTING_MAX_BACK = 0.4
#: The junction angle whose sine turns the arms' gap into a distance is taken as at least this, deg:
#: below it a centimetre of error in the gap moves the cut 6 cm and more.
PARTING_MIN_ANGLE = 10.0
#: Side branches leaving their parent within this of each other leave one spot of it, m (the graph's
#: forks where a branch touches another spread over a few cm of the touched one).
THROUGH_REACH = 0.12
#: Length over which a side branch's direction from its junction is taken when two are compared, m.
THROUGH_SPAN = 0.3
#: A side branch must run at least this far from its junction to have a direction to compare, m.
THROUGH_MIN_LENGTH = 0.08


@dataclass
class Lateral:
    """A lateral segment with the measures the rules use (levelled frame)."""

    seg: Segment
    junction: int  # topo index
    chain: list[int]  # topo indices of the segment
    axis_nodes: list[int]  # topo indices along the axis (the lateral and its continuations)
    axis_length: float
    elevation: float  # of the axis chord over AXIS_SPAN, deg
    azimuth: float
    parent_elevation: float  # of the parent at the junction, deg
    junction_angle: float
    ratio: float  # base diameter / parent diameter at the junction
    radial_angle: float | None
    base_diameter: float
    approach: float = 0.0  # how much closer to the trunk axis its first AXIS_SPAN comes at most, horizontally, m


class Context:
    """Arrays and helpers derived once from a graph with geometry."""

    def __init__(self, graph: TreeGraph, default_radius: float = 0.01):
        if not graph.segments:
            raise TreeskelError("the graph has no segments: run treeskel.geometry.measure before pruning")
        self.graph = graph
        self.transform = np.asarray(graph.transform, dtype=float)
        self.topo = Topology.from_graph(graph)
        t = self.topo
        self.radius = np.array(
            [n.radius if n.radius is not None else default_radius for n in graph.nodes], dtype=float
        )
        self.segments = {s.id: s for s in graph.segments}
        #: (pair rule, segment) -> the rule's hit against every other segment it found, closest first
        self.pair_partners: dict[tuple[str, int], list[RuleHit]] = {}
        self._leaving: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # ids, junctions, directions
        self.chain = {s.id: [t.index[i] for i in s.nodes] for s in graph.segments}
        self.seg_of = np.full(len(t.ids), -1, dtype=np.int64)
        for sid, ch in self.chain.items():
            self.seg_of[ch] = sid
        self.continuation: dict[int, int] = {}
        self.children: dict[int, list[int]] = {}
        for s in sorted(graph.segments, key=lambda s: s.id):
            if s.parent_segment is not None:
                self.children.setdefault(s.parent_segment, []).append(s.id)
                if s.continues_parent:
                    self.continuation[s.parent_segment] = s.id
        self.trunk_axis = trunk_axis(t)
        # Frustum volume of every edge, indexed by its child node.
        par = t.parent
        has = par >= 0
        length = np.zeros(len(t.ids))
        length[has] = np.linalg.norm(t.pos[has] - t.pos[par[has]], axis=1)
        r1 = np.where(has, self.radius[np.maximum(par, 0)], 0.0)
        r2 = self.radius
        self.edge_volume = np.pi * length * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0
        self.crown_volume = float(self.edge_volume[~t.is_trunk].sum())
        self.edge_length = length
        row = {n.id: k for k, n in enumerate(graph.nodes)}
        self.n_points = np.array([n.n_points for n in graph.nodes], dtype=float)[
            [row[i] for i in t.ids]] if graph.nodes else np.zeros(0)
        self.typical_support = typical_support(
            (chain for sid, chain in self.chain.items() if sid != 0), self.n_points, self.edge_length, self.radius)

    # -- axes ------------------------------------------------------------------------------
    def straightest_opposite(self, sid: int) -> tuple[float, int | None]:
        """The side branch leaving within ``THROUGH_REACH`` of lateral ``sid``'s junction (off the
        trunk) closest to straight opposite it, as the cosine between one's direction and the
        reverse of the other's over ``THROUGH_SPAN``, and its id; (0.0, None) when no side branch
        there points back at all. Branches running less than ``THROUGH_MIN_LENGTH`` (knobs) do not
        count. The other branch may hang from another segment: where a branch touches another, the
        graph's forks spread over a few cm of the touched one."""
        if self._leaving is None:
            t = self.topo
            ids, at, way = [], [], []
            for s in sorted(self.segments.values(), key=lambda s: s.id):
                if s.id == 0 or s.continues_parent or s.junction_node is None or not s.nodes:
                    continue
                j = t.index[s.junction_node]
                if t.is_trunk[j]:
                    continue  # scaffolds leave the trunk on opposite sides as a rule
                d = t.path_point(j, self.axis_nodes(s.id), THROUGH_SPAN) - t.pos[j]
                n = float(np.linalg.norm(d))
                if n >= THROUGH_MIN_LENGTH:
                    ids.append(s.id), at.append(t.pos[j]), way.append(d / n)
            self._leaving = (np.array(ids, dtype=np.int64), np.reshape(at, (-1, 3)), np.reshape(way, (-1, 3)))
        ids, at, way = self._leaving
        row = np.flatnonzero(ids == sid)
        if len(row) == 0:
            return 0.0, None
        k = int(row[0])
        cos = -(way @ way[k])
        cos[(np.linalg.norm(at - at[k], axis=1) > THROUGH_REACH) | (ids == sid)] = 0.0
        best = int(np.argmax(cos))
        return (float(cos[best]), int(ids[best])) if cos[best] > 0 else (0.0, None)

    def axis_segments(self, sid: int) -> list[int]:
        out = [sid]
        while out[-1] in self.continuation:
            out.append(self.continuation[out[-1]])
        return out

    def axis_nodes(self, sid: int) -> list[int]:
        """Topology indices along segment ``sid``'s axis: its own chain and those continuing it."""
        return [k for a in self.axis_segments(sid) for k in self.chain[a]]

    def carrier(self, lat: Lateral) -> int | None:
        """The segment carrying a lateral's parent on from the lateral's own fork (None: the parent
        ends there with no carrier, or goes on from another fork)."""
        cont = self.continuation.get(lat.seg.parent_segment) if lat.seg.parent_segment is not None else None
        return cont if cont is not None and self.segments[cont].junction_node == lat.seg.junction_node else None

    def axis_start(self, sid: int) -> int:
        """The lateral whose axis contains segment ``sid`` (0 for the trunk and what continues it)."""
        while sid != 0 and self.segments[sid].continues_parent and self.segments[sid].parent_segment is not None:
            sid = self.segments[sid].parent_segment
        return sid

    def lateral(self, sid: int) -> Lateral | None:
        s = self.segments[sid]
        if sid == 0 or s.junction_node is None or not s.nodes:
            return None
        t = self.topo
        j = t.index[s.junction_node]
        nodes = self.axis_nodes(sid)
        pts = np.vstack([t.pos[j][None], t.pos[nodes]])
        axis_length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        chord = t.path_point(j, nodes, AXIS_SPAN) - t.pos[j]
        elev, az = elevation_azimuth(chord)
        pdir = parent_direction(t, j, PARENT_SPAN)
        pelev, _ = elevation_azimuth(pdir)
        init = t.path_point(j, self.chain[sid], PARENT_SPAN) - t.pos[j]
        lat = Lateral(
            seg=s, junction=j, chain=self.chain[sid], axis_nodes=nodes, axis_length=axis_length,
            elevation=elev, azimuth=az, parent_elevation=pelev, junction_angle=angle_between(init, pdir),
            ratio=0.0, radial_angle=radial_angle(t, self.trunk_axis, t.pos[j], chord, 0.1, 75.0),
            base_diameter=0.0,
        )
        lat.approach = max(0.0, self._axis_offset(t.pos[j]) - min(
            self._axis_offset(t.path_point(j, nodes, s)) for s in np.arange(0.05, AXIS_SPAN + 1e-9, 0.05)))
        # Diameters at a fork node are a blend of parent and child (their points mix there): the
        # branch is measured a little past where it leaves the parent's bark, the parent upstream.
        base_r = self.radius_along(lat, self._exit_distance(lat, 0.0) + BASE_OFFSET)
        parent_r = self.parent_radius(lat)
        lat.base_diameter = float(2 * base_r)
        lat.ratio = float(base_r / parent_r) if parent_r > 0 else 0.0
        return lat

    def _axis_offset(self, p: np.ndarray) -> float:
        """Horizontal distance of a point from the trunk axis, m."""
        return float(np.linalg.norm(axis_offset(self.trunk_axis, p)))

    def stubby(self, lat: Lateral, min_slenderness: float) -> bool:
        """Whether a lateral's axis is shorter than ``min_slenderness`` times its base diameter: a
        knob, a stub or its parent's own wood split off at a fork in the graph, not a branch."""
        return lat.axis_length < min_slenderness * lat.base_diameter

    def support(self, lat: Lateral) -> float:
        """How many points carry the first ``AXIS_SPAN`` of a lateral's axis, as a share of the tree's
        typical support (points per metre of axis and per metre of diameter); nan when the graph has
        no point counts.

        A branch that was scanned carries about as many points for its size as the rest of the tree;
        a few clusters strung across a gap (stray twigs, a hole bridged) carry a small share.
        """
        if self.typical_support <= 0:
            return float("nan")
        nodes = list(lat.axis_nodes)
        reach = self.arc_length(lat)
        nodes = [k for k, r, e in zip(nodes, reach, self.edge_length[nodes], strict=True) if r - e < AXIS_SPAN]
        return chain_support(self.n_points, self.edge_length, nodes, lat.base_diameter) / self.typical_support

    def arc_length(self, lat: Lateral) -> np.ndarray:
        """Distance along the branch's axis from its junction to each of its axis nodes, m (every axis
        node's parent is the one before it, the first one's the junction)."""
        return np.cumsum(self.edge_length[lat.axis_nodes])

    def radius_along(self, lat: Lateral, distance: float) -> float:
        """Smoothed radius of the branch ``distance`` along its axis from the junction."""
        return float(np.interp(distance, self.arc_length(lat), self.radius[lat.axis_nodes]))

    def parent_radius(self, lat: Lateral, span: float = 0.25) -> float:
        """Median radius of the parent's nodes up to ``span`` upstream of the junction (the junction's own
        radius when it has none)."""
        t = self.topo
        k, d, rs = lat.junction, 0.0, []
        while t.parent[k] >= 0:
            d += float(np.linalg.norm(t.pos[k] - t.pos[t.parent[k]]))
            k = int(t.parent[k])
            if d > span:
                break
            rs.append(self.radius[k])
        return float(np.median(rs)) if rs else float(self.radius[lat.junction])

    def reach(self, sid: int) -> float:
        """How far the subtree of segment ``sid`` reaches beyond its junction, along the tree, m."""
        s = self.segments[sid]
        if s.junction_node is None:
            return 0.0
        j = self.topo.index[s.junction_node]
        return float(self.topo.depth[self.removed(sid)].max() - self.topo.depth[j])

    # -- what a cut removes ------------------------------------------------------------------
    def removed(self, sid: int) -> list[int]:
        return self.topo.subtree(self.chain[sid][0])

    def removed_volume(self, sid: int) -> float:
        return float(self.edge_volume[self.removed(sid)].sum())

    def parent_line(self, lat: Lateral, span: float = 0.6) -> list[int]:
        """Node indices of the parent's axis around a junction: back toward the root and on along
        the branch (or trunk) that carries the parent on, about ``span`` each way."""
        t = self.topo
        back, k, d = [lat.junction], lat.junction, 0.0
        while d < span and t.parent[k] >= 0:
            d += float(np.linalg.norm(t.pos[k] - t.pos[t.parent[k]]))
            k = int(t.parent[k])
            back.append(k)
        fwd, k, d = [], lat.junction, 0.0
        while d < span:
            if t.is_trunk[k]:
                nxt = [c for c in t.children[k] if t.is_trunk[c]]
            else:
                sid = self.seg_of[k]
                cont = self.continuation.get(int(sid)) if k == self.chain[int(sid)][-1] else None
                nxt = [self.chain[cont][0]] if cont is not None else [c for c in t.children[k] if self.seg_of[c] == sid]
            if not nxt:
                break
            d += float(np.linalg.norm(t.pos[nxt[0]] - t.pos[k]))
            k = nxt[0]
            fwd.append(k)
        return back[::-1] + fwd

    def cut(self, lat: Lateral, collar_offset: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Cut point and direction (levelled frame) and the diameter there.

        The cut is ``collar_offset`` along the branch beyond where it leaves the parent's bark (its
        distance to the parent's centre line exceeds the parent's radius), so a junction node placed
        a little off the true fork does not move the cut into the parent's wood. At junction angles of
        ``VIRTUAL_CUT_MIN_ANGLE`` and more, that point is taken on the branch's own axis line followed
        back to the parent's (:meth:`_virtual_cut`); below that angle, the graph's junction sits
        where the arms part, and the cut moves back to where they meet (:meth:`_parting_cut`).
        Without a parent line, the branch is taken to leave the bark ``r_parent / sin(junction
        angle)`` from the junction.
        """
        t = self.topo
        nodes = lat.axis_nodes
        virtual = self._virtual_cut(lat, collar_offset) if lat.junction_angle >= VIRTUAL_CUT_MIN_ANGLE else None
        if virtual is not None:
            return virtual
        d = self._exit_distance(lat, collar_offset)
        s = np.concatenate([[0.0], self.arc_length(lat)])
        r_along = np.concatenate([[self.radius[nodes[0]]], self.radius[nodes]])
        # The wound is the branch's own cross-section: at a cut moved back into a narrow fork the
        # fitted radii blend both arms, so the diameter is read on the branch's clear wood.
        diameter = float(2 * np.interp(d, s, r_along))
        parting = self._parting_cut(lat, collar_offset, d) if lat.junction_angle < VIRTUAL_CUT_MIN_ANGLE else None
        if parting is not None:
            return parting[0], parting[1], diameter
        p = t.path_point(lat.junction, nodes, d)
        q = t.path_point(lat.junction, nodes, d + 0.02)
        direction = q - p
        if np.linalg.norm(direction) < 1e-9:
            direction = t.pos[nodes[-1]] - t.pos[lat.junction]
        direction = direction / max(np.linalg.norm(direction), 1e-12)
        return p, direction, diameter

    def _parting_cut(self, lat: Lateral, collar_offset: float, current: float):
        """Cut point and direction at a narrow fork from where its two arms part; None to keep ``current``.

        At a narrow fork the graph's junction is where the two arms' bark parts, not where their axes
        meet: before it the node clusters hold both arms. The branch then leaves its parent's bark
        well before the junction, and the cut taken from it lands beyond the collar, by up to the two
        arms' radii over the sine of the crotch angle (15-20 cm at 15-20 deg). Where the arms are
        clear of each other (``PARTING_WINDOW``), the distance between the branch's axis and the
        carrier's grows by the sine of the junction angle per metre; extrapolated back to the junction
        and down to the parent's radius, it gives where the branch's axis leaves the parent's bark.
        Only a cut moved back toward the parent, by at most ``PARTING_MAX_BACK``, is used. (Where the
        carrier turns away too, the gap grows faster than that sine and the cut moves back a little
        too far; the angle between the two arms' lines, tried instead, found 3 cuts fewer, as the
        arms bend.)
        """
        carrier = self.carrier(lat)
        if carrier is None:
            return None
        t = self.topo
        lo, hi = PARTING_WINDOW
        arms = (lat.axis_nodes, self.axis_nodes(carrier))
        if min(self.edge_length[nodes].sum() for nodes in arms) < hi:  # both arms reach past the window
            return None
        u = np.arange(lo, hi + 1e-9, PARTING_STEP)
        branch, other = (np.array([t.path_point(lat.junction, nodes, x) for x in u]) for nodes in arms)
        _, gap = np.polyfit(u, np.linalg.norm(branch - other, axis=1), 1)
        sin = np.sin(np.radians(max(lat.junction_angle, PARTING_MIN_ANGLE)))
        leaves = (self.parent_radius(lat) - gap) / sin + collar_offset
        if not -PARTING_MAX_BACK <= leaves < current:
            return None
        centre = branch.mean(axis=0)
        _, vecs = np.linalg.eigh((branch - centre).T @ (branch - centre))
        direction = vecs[:, -1] if vecs[:, -1] @ (branch[-1] - branch[0]) >= 0 else -vecs[:, -1]
        return branch[0] + (leaves - u[0]) * direction, direction

    def _distance_to_parent(self, line: list[int], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance of points ``q`` (k, 3) to the parent's centre line and the parent's radius there."""
        t = self.topo
        a, b = t.pos[line[:-1]], t.pos[line[1:]]
        ra, rb = self.radius[line[:-1]], self.radius[line[1:]]
        ab = b - a
        tt = np.clip(np.einsum("qkd,kd->qk", q[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        dist = np.linalg.norm(q[:, None, :] - (a[None] + tt[..., None] * ab[None]), axis=2)
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(q))
        return dist[rows, k], ra[k] + tt[rows, k] * (rb[k] - ra[k])

    def _virtual_cut(self, lat: Lateral, collar_offset: float, span: float = 0.3, back: float = 0.5,
                     step: float = 0.005):
        """Cut from the branch's own axis line, extended back to where it meets the parent's.

        A junction node may sit a little off the true fork (cluster centres near a fork lie off the
        axes). The branch's nodes clear of the parent's bark give its axis; followed back, it meets
        the parent's axis at the fork, and the cut is where that line leaves the parent's bark plus
        the collar offset. None when the lines do not meet. :meth:`cut` uses it only at junction
        angles of ``VIRTUAL_CUT_MIN_ANGLE`` and more.
        """
        t = self.topo
        line = self.parent_line(lat)
        if len(line) < 2:
            return None
        path_nodes = lat.axis_nodes
        dist, rp = self._distance_to_parent(line, t.pos[path_nodes])
        s = self.arc_length(lat)
        outside = np.flatnonzero(dist >= rp)
        if len(outside) == 0:
            return None
        first = outside[0]
        use = [k for k in range(first, len(path_nodes)) if s[k] - s[first] <= span]
        if len(use) < 2:
            return None
        pts = t.pos[[path_nodes[k] for k in use]]
        centre = pts.mean(axis=0)
        _, vecs = np.linalg.eigh((pts - centre).T @ (pts - centre))
        d = vecs[:, -1]
        if d @ (pts[-1] - pts[0]) < 0:
            d = -d
        origin = pts[0]
        v = np.arange(-back, span, step)
        q = origin + v[:, None] * d
        qd, qr = self._distance_to_parent(line, q)
        # Right at a fork the parent's fitted radius swells with the branch's own points: above the
        # radius upstream of the junction, that one is the better measure of the parent's bark.
        qr = np.minimum(qr, self.parent_radius(lat))
        behind = v <= 0
        k_min = int(np.argmin(np.where(behind, qd, np.inf)))
        if qd[k_min] > qr[k_min]:
            return None  # the branch's line never enters the parent's wood
        ahead = np.flatnonzero((np.arange(len(v)) > k_min) & (qd >= qr))
        if len(ahead) == 0:
            return None
        # the collar: a few cm further along the branch from where it leaves the parent's bark
        v_cut = v[ahead[0]] + collar_offset
        p = origin + v_cut * d
        # diameter from the branch's nodes clear of the bark, nearest the cut along the line
        proj = (t.pos[path_nodes[first:]] - origin) @ d
        order = np.argsort(proj, kind="stable")
        diameter = float(2 * np.interp(v_cut, proj[order], self.radius[path_nodes[first:]][order]))
        return p, d, diameter

    def _exit_distance(self, lat: Lateral, collar_offset: float, step: float = 0.005) -> float:
        t = self.topo
        rp = self.radius[lat.junction]
        sin = np.sin(np.radians(max(lat.junction_angle, 1.0)))
        fallback = min(rp / max(sin, 0.35), 3 * rp) + collar_offset
        line = self.parent_line(lat)
        if len(line) < 2:
            return fallback
        a, b = t.pos[line[:-1]], t.pos[line[1:]]
        ra, rb = self.radius[line[:-1]], self.radius[line[1:]]
        path = np.vstack([t.pos[lat.junction][None], t.pos[lat.axis_nodes]])
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        total = float(seg.sum())
        s = np.arange(0.0, min(total, AXIS_SPAN), step)
        if len(s) == 0:
            return fallback
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        f = ((s - cum[j]) / np.maximum(seg[j], 1e-12))[:, None]
        q = path[j] + f * (path[j + 1] - path[j])
        ab = b - a
        tt = np.clip(np.einsum("qkd,kd->qk", q[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        near = a[None] + tt[..., None] * ab[None]
        dist = np.linalg.norm(q[:, None, :] - near, axis=2)
        k = np.argmin(dist, axis=1)
        r_here = (ra[k] + tt[np.arange(len(q)), k] * (rb[k] - ra[k]))
        out = np.flatnonzero(dist[np.arange(len(q)), k] >= r_here)
        return float(s[out[0]]) + collar_offset if len(out) else fallback

    def to_input(self, p: np.ndarray, direction: np.ndarray) -> tuple[tuple, tuple]:
        """Levelled-frame point and direction back to the input frame."""
        inv = np.linalg.inv(self.transform)
        q = inv[:3, :3] @ p + inv[:3, 3]
        v = inv[:3, :3] @ direction
        v = v / max(np.linalg.norm(v), 1e-12)
        return tuple(float(x) for x in q), tuple(float(x) for x in v)
