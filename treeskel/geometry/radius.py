"""Node radii: a robust circle fit per node in the plane normal to the local branch axis, then
smoothing along each segment (a weighted running median against outliers, then a weighted
non-increasing isotonic fit from base to tip, since a branch does not thicken toward its tip)."""

from __future__ import annotations

import numpy as np
from sklearn.isotonic import IsotonicRegression

from treeskel.geometry.circle import fit_circle, plane_basis, width_radius
from treeskel.geometry.topology import RawSegment, Topology


def node_axes(topo: Topology, span: float) -> np.ndarray:
    """Unit branch direction at every node, from graph neighbours about ``span`` away on each side."""
    n = len(topo.ids)
    axes = np.zeros((n, 3))
    for k in range(n):
        back, d = k, 0.0
        while d < span and topo.parent[back] >= 0:
            p = int(topo.parent[back])
            # Stay on the trunk when measuring a trunk node: a branch parent would tilt the axis.
            if topo.is_trunk[k] and not topo.is_trunk[p]:
                break
            d += float(np.linalg.norm(topo.pos[back] - topo.pos[p]))
            back = p
        fwd, d = k, 0.0
        while d < span:
            ch = topo.children[fwd]
            if topo.is_trunk[k]:
                ch = [c for c in ch if topo.is_trunk[c]]
            if len(ch) != 1:
                break
            d += float(np.linalg.norm(topo.pos[ch[0]] - topo.pos[fwd]))
            fwd = ch[0]
        v = topo.pos[fwd] - topo.pos[back]
        norm = np.linalg.norm(v)
        axes[k] = v / norm if norm > 1e-9 else (0.0, 0.0, 1.0)
    return axes


def points_by_node(xyz: np.ndarray, node_of_point: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The points grouped by node: node k's points are ``pts[bounds[k]:bounds[k + 1]]`` (input order
    within a node); points of node -1 are left out."""
    valid = node_of_point >= 0
    order = np.argsort(node_of_point[valid], kind="stable")
    bounds = np.searchsorted(node_of_point[valid][order], np.arange(n + 1))
    return xyz[valid][order], bounds


def fit_node_radii(
    topo: Topology,
    xyz: np.ndarray,
    node_of_point: np.ndarray,
    *,
    axis_span: float,
    min_points: int,
    min_coverage_deg: float,
    tolerance: float,
    max_radius: float,
    max_points: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Raw radius and fit weight per node (nan and 0 where no usable points).

    ``node_of_point`` holds the node index (position in ``topo.ids``) of each point, -1 for none.
    """
    n = len(topo.ids)
    radius = np.full(n, np.nan)
    weight = np.zeros(n)
    axes = node_axes(topo, axis_span)
    pts, bounds = points_by_node(xyz, node_of_point, n)
    for k in range(n):
        p = pts[bounds[k] : bounds[k + 1]]
        if len(p) < min_points:
            continue
        uv = (p - topo.pos[k]) @ plane_basis(axes[k]).T
        fit = fit_circle(uv, tolerance=tolerance, max_radius=max_radius, seed=int(topo.ids[k]) % (2**32),
                         max_points=max_points)
        if fit is not None and fit.coverage_deg >= min_coverage_deg and fit.n_inliers >= min_points:
            radius[k] = fit.radius
            weight[k] = fit.n_inliers * min(fit.coverage_deg, 360.0) / 360.0
        else:
            w = width_radius(uv)
            if w is not None and w > 0:
                radius[k] = min(w, max_radius)
                weight[k] = 0.2 * len(p) / max(1.0, len(p) ** 0.5)  # a weak vote
    return radius, weight


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    v, w = values[order], weights[order]
    cum = np.cumsum(w)
    return float(v[np.searchsorted(cum, cum[-1] / 2)])


def smooth_segment(s: np.ndarray, r: np.ndarray, w: np.ndarray, mode: str, window: int) -> np.ndarray:
    """Smoothed radii along one segment; ``s`` arc length from the base, nan radii are filled."""
    ok = np.isfinite(r) & (w > 0)
    if not ok.any():
        return np.full(len(r), np.nan)
    if mode == "none":
        return np.interp(s, s[ok], r[ok])
    rs, ws, ss = r[ok], w[ok], s[ok]
    half = window // 2
    med = np.array([_weighted_median(rs[max(0, i - half) : i + half + 1], ws[max(0, i - half) : i + half + 1])
                    for i in range(len(rs))])
    if mode == "isotonic" and len(med) >= 2:
        med = IsotonicRegression(increasing=False).fit(ss, med, sample_weight=ws).predict(ss)
    return np.interp(s, ss, med)


def smooth_radii(
    topo: Topology, segments: list[RawSegment], raw: np.ndarray, weight: np.ndarray, mode: str, window: int,
    default_radius: float,
) -> np.ndarray:
    """Smooth along each segment; segments with no fit inherit a share of their junction's radius."""
    out = np.full(len(raw), np.nan)
    for seg in segments:  # parents come before children, so a junction is already smoothed
        if not seg.chain:
            continue
        chain = np.array(seg.chain)
        s = topo.depth[chain] - topo.depth[chain[0]]
        sm = smooth_segment(s, raw[chain], weight[chain], mode, window)
        if not np.isfinite(sm).any():
            base = out[seg.junction] if seg.junction >= 0 and np.isfinite(out[seg.junction]) else default_radius
            sm = np.full(len(chain), 0.5 * base if seg.junction >= 0 else base)
        out[chain] = sm
    out[~np.isfinite(out)] = default_radius
    return out
