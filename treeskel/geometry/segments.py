"""Per-segment measures: length, diameters, elevation, azimuth, junction angle, order, diameter
ratio, radial angle to the trunk axis. Angles in degrees in the levelled frame."""

from __future__ import annotations

import numpy as np

from treeskel.geometry.topology import RawSegment, Topology
from treeskel.schema import Segment

#: Children bearing at least this share of the wood of the child bearing most count as equals when
#: choosing which one carries the parent's axis on (then the straightest does).
CODOMINANT_SHARE = 0.6
#: A child reaching less than this share of its longest sibling's reach never carries the axis on.
CARRIER_MIN_REACH = 0.5


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors, degrees (0 for a zero vector)."""
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))))


def elevation_azimuth(v: np.ndarray) -> tuple[float, float]:
    """Elevation above the horizontal and azimuth counter-clockwise from +x, degrees."""
    h = float(np.hypot(v[0], v[1]))
    elev = float(np.degrees(np.arctan2(v[2], h))) if (h > 0 or v[2] != 0) else 0.0
    az = float(np.degrees(np.arctan2(v[1], v[0]))) % 360.0
    if az >= 360.0:  # -0.0 % 360 can round to 360.0
        az = 0.0
    return elev, az


def back_point(topo: Topology, k: int, distance: float, stay_on_trunk: bool) -> np.ndarray:
    """The point ``distance`` back toward the root from node ``k`` (the root if closer)."""
    cur, d = k, 0.0
    while d < distance and topo.parent[cur] >= 0:
        p = int(topo.parent[cur])
        if stay_on_trunk and not topo.is_trunk[p]:
            break
        step = float(np.linalg.norm(topo.pos[cur] - topo.pos[p]))
        if d + step >= distance and step > 0:
            f = (distance - d) / step
            return topo.pos[cur] + f * (topo.pos[p] - topo.pos[cur])
        d += step
        cur = p
    return topo.pos[cur].copy()


def trunk_axis(topo: Topology) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit direction of the whole trunk's axis (vertical through the root when no trunk)."""
    t = np.flatnonzero(topo.is_trunk)
    root = int(np.flatnonzero(topo.parent == -1)[0])
    if len(t) < 2:
        return topo.pos[root].copy(), np.array([0.0, 0.0, 1.0])
    p = topo.pos[t]
    c = p.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((p - c).T))
    d = vecs[:, -1] * (1 if vecs[2, -1] >= 0 else -1)
    if d[2] < 0.5:
        d = np.array([0.0, 0.0, 1.0])
    return c, d


def parent_direction(topo: Topology, junction: int, span: float) -> np.ndarray:
    """Direction the parent grows in at a junction: along the trunk, or along the last ``span`` of the branch."""
    if topo.is_trunk[junction]:
        fwd = [c for c in topo.children[junction] if topo.is_trunk[c]]
        a = back_point(topo, junction, span / 2, stay_on_trunk=True)
        b = topo.pos[fwd[0]] if fwd else topo.pos[junction]
        v = b - a
        return v if np.linalg.norm(v) > 1e-9 else np.array([0.0, 0.0, 1.0])
    v = topo.pos[junction] - back_point(topo, junction, span, stay_on_trunk=False)
    return v if np.linalg.norm(v) > 1e-9 else np.array([0.0, 0.0, 1.0])


def axis_offset(axis: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> np.ndarray:
    """Horizontal offset of point ``p`` from an axis (point, unit direction): the outward direction there."""
    c, d = axis
    rel = p - c
    out = rel - np.dot(rel, d) * d
    out[2] = 0.0
    return out


def radial_angle(topo: Topology, axis: tuple[np.ndarray, np.ndarray], base: np.ndarray, direction: np.ndarray,
                 min_offset: float, max_elevation: float) -> float | None:
    """Angle between a direction's horizontal part and the outward horizontal from the trunk axis."""
    out = axis_offset(axis, base)
    h = direction.copy()
    h[2] = 0.0
    if np.linalg.norm(out) < min_offset or np.linalg.norm(h) < 1e-9:
        return None
    elev, _ = elevation_azimuth(direction)
    if abs(elev) > max_elevation:
        return None
    return angle_between(h, out)


def measure_segments(
    topo: Topology, raw: list[RawSegment], radius: np.ndarray, n_points: np.ndarray, *, direction_span: float,
    continuation_max_angle: float, into_crown_angle: float, radial_min_offset: float, radial_max_elevation: float,
    crown_base_length: float = 0.0,
) -> list[Segment]:
    """Measures of every segment; also fixes ``order`` and ``continues_parent`` on ``raw`` in place."""
    axis = trunk_axis(topo)
    by_junction: dict[int, list[RawSegment]] = {}
    for seg in raw[1:]:
        by_junction.setdefault(seg.junction, []).append(seg)
    init_dir: dict[int, np.ndarray] = {}
    jangle: dict[int, float | None] = {}
    for seg in raw[1:]:
        if seg.junction >= 0:
            init_dir[seg.id] = topo.path_point(seg.junction, seg.chain, direction_span) - topo.pos[seg.junction]
            jangle[seg.id] = angle_between(init_dir[seg.id], parent_direction(topo, seg.junction, direction_span))
        else:
            init_dir[seg.id] = topo.pos[seg.chain[-1]] - topo.pos[seg.chain[0]]
            jangle[seg.id] = None
    # Order: the child that carries the parent's axis on keeps its order, the others get one more;
    # everything growing from a trunk node is order 1 (a leading branch, the leader included).
    # The carrier is chosen among the children within the continuation angle: of those nearly as
    # thick as the thickest (a co-dominant pair is a matter of direction, not of a few millimetres),
    # the straightest. A trunk node that the trunk itself continues through has no branch carrier.
    # How far each node's subtree reaches beyond it, along the tree.
    reach = np.zeros(len(topo.ids))
    for k in np.argsort(-topo.depth, kind="stable"):
        p = topo.parent[k]
        if p >= 0:
            reach[p] = max(reach[p], reach[k] + topo.depth[k] - topo.depth[p])
    # Depth of the trunk node each branch node hangs from (its own depth on the trunk).
    anchor_depth = np.zeros(len(topo.ids))
    for k in np.argsort(topo.depth, kind="stable"):
        p = topo.parent[k]
        anchor_depth[k] = topo.depth[k] if (topo.is_trunk[k] or p < 0) else anchor_depth[p]
    # Wood volume carried by each node's subtree, the edge into it included (frusta).
    wood = np.zeros(len(topo.ids))
    for k in np.argsort(-topo.depth, kind="stable"):
        p = topo.parent[k]
        if p >= 0:
            r1, r2 = radius[p], radius[k]
            wood[k] += np.pi * (topo.depth[k] - topo.depth[p]) * (r1 * r1 + r1 * r2 + r2 * r2) / 3.0
            wood[p] += wood[k]
    order = {0: 0}
    on_stem_line = {0: True}  # the trunk and the chain of carriers continuing it
    for seg in raw[1:]:
        j = seg.junction
        siblings = by_junction.get(j, [seg])
        trunk_goes_on = j >= 0 and topo.is_trunk[j] and any(topo.is_trunk[c] for c in topo.children[j])
        best = None
        if j >= 0 and not trunk_goes_on:
            # A side piece reaching much less far than its siblings is a stub or a cluster on the
            # parent's bark, never the parent's continuation, however thick its fitted radius; and
            # a branch whose other children are all stubs simply goes on, whatever the kink.
            longest = max(reach[s.chain[0]] for s in siblings)
            ok = [s for s in siblings if reach[s.chain[0]] >= CARRIER_MIN_REACH * longest]
            if len(ok) > 1:
                ok = [s for s in ok if (jangle[s.id] or 0.0) <= continuation_max_angle]
            if ok:
                # The carrier bears most of the wood beyond the fork (a fitted radius right at a fork
                # is a blend of parent and children; the subtree's volume is not). Of children bearing
                # nearly as much as the most, the straightest.
                most = max(wood[s.chain[0]] for s in ok)
                near = [s for s in ok if wood[s.chain[0]] >= CODOMINANT_SHARE * most]
                best = min(near, key=lambda s: (round(jangle[s.id] or 0.0, 6), s.id))
        seg.continues_parent = best is seg
        if seg.parent_segment is None or seg.parent_segment == 0 or (j >= 0 and topo.is_trunk[j]):
            seg.order = 1
        elif j >= 0 and topo.depth[j] - anchor_depth[j] < crown_base_length:
            seg.order = 1  # a fork at the crown base: the stem ended just below it, these are scaffolds
        elif best is None and on_stem_line.get(seg.parent_segment, False):
            seg.order = 1  # the line carrying the stem on splits with no child carrying it further
        else:
            parent_order = order.get(seg.parent_segment, 1)
            seg.order = parent_order if seg.continues_parent else parent_order + 1
        order[seg.id] = seg.order
        on_stem_line[seg.id] = seg.continues_parent and on_stem_line.get(seg.parent_segment, False)
    out: list[Segment] = []
    for seg in raw:
        chain = seg.chain
        if not chain:
            out.append(Segment(id=seg.id, nodes=[], order=0, length=0.0, elevation_deg=90.0, azimuth_deg=0.0))
            continue
        start = seg.junction if seg.junction >= 0 else chain[0]
        path = [start] + (chain if seg.junction >= 0 else chain[1:])
        length = float(np.sum(np.linalg.norm(np.diff(topo.pos[path], axis=0), axis=1))) if len(path) > 1 else 0.0
        chord = topo.pos[chain[-1]] - topo.pos[start]
        elev, az = elevation_azimuth(chord) if np.linalg.norm(chord) > 0 else (90.0, 0.0)
        ratio = jang = rad = None
        if seg.id != 0 and seg.junction >= 0:
            jang = jangle[seg.id]
            pr = radius[seg.junction]
            ratio = float(radius[chain[0]] / pr) if pr > 0 else None
            rad = radial_angle(topo, axis, topo.pos[seg.junction], chord, radial_min_offset, radial_max_elevation)
        out.append(Segment(
            id=seg.id,
            nodes=[int(topo.ids[k]) for k in chain],
            junction_node=int(topo.ids[seg.junction]) if seg.junction >= 0 else None,
            parent_segment=seg.parent_segment,
            continues_parent=seg.continues_parent,
            order=seg.order,
            length=length,
            base_diameter=float(2 * radius[chain[0]]),
            tip_diameter=float(2 * radius[chain[-1]]),
            elevation_deg=float(np.clip(elev, -90, 90)),
            azimuth_deg=az,
            junction_angle_deg=jang,
            diameter_ratio=ratio,
            radial_angle_deg=rad,
            points_into_crown=bool(rad is not None and rad >= into_crown_angle),
            n_points=int(n_points[chain].sum()),
        ))
    return out
