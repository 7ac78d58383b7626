"""Geometric scores of a skeleton: precision/recall/F1 within a tolerance and the trunk diameter.

Skeleton precision/recall
    Both graphs' edges are sampled every ``step`` (ends included). Precision is the share of the
    computed samples within ``tolerance`` of a reference sample, recall the share of reference
    samples within ``tolerance`` of a computed one; with equal spacing these are length-weighted
    shares. The sampling adds at most ``step / 2`` of error. Use the full reference skeleton here:
    a fork-only reference replaces curved branches by chords.
Trunk diameter
    A graph's measured trunk diameter (``graph.trunk.diameter_05`` / ``diameter_13``, from circle
    fits to the trunk points) is used when it exists for the height. Otherwise trunk nodes
    (``kind == 'trunk'`` with a radius) are put into the levelled frame with the graph's
    ``transform`` (z is height above ground) and their radii interpolated linearly at the height.
    Outside the trunk's height range the nearest node is used when it is within
    ``max_extrapolation``, else there is no value.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.evaluate.report import SkeletonScore, TrunkDiameter, pct
from treeskel.schema.graph import TreeGraph

_IDENTITY = np.eye(4)


def sample_edges(graph: TreeGraph, step: float = 0.005) -> tuple[np.ndarray, float]:
    """Points every ``step`` along every edge of ``graph`` and the total edge length.

    Examples
    --------
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}, {"id": 1, "xyz": [0, 0, 0.1], "kind": "trunk"}],
    ...     "edges": [{"source": 0, "target": 1, "length": 0.1}]})
    >>> pts, length = sample_edges(g, 0.05)
    >>> pts[:, 2].round(3).tolist(), round(length, 3)
    ([0.0, 0.05, 0.1], 0.1)
    """
    index = graph.node_index()
    if not graph.edges:
        pts = np.array([n.xyz for n in graph.nodes], dtype=np.float64).reshape(-1, 3)
        return pts, 0.0
    a = np.array([index[e.source].xyz for e in graph.edges], dtype=np.float64)
    b = np.array([index[e.target].xyz for e in graph.edges], dtype=np.float64)
    seg = np.linalg.norm(b - a, axis=1)
    k = np.maximum(np.ceil(seg / step).astype(np.int64), 1)  # pieces per edge
    edge_of = np.repeat(np.arange(len(seg)), k + 1)
    starts = np.concatenate([[0], np.cumsum(k + 1)[:-1]])
    t = (np.arange(edge_of.size) - np.repeat(starts, k + 1)) / np.repeat(k, k + 1)
    pts = a[edge_of] + t[:, None] * (b - a)[edge_of]
    return pts, float(seg.sum())


def skeleton_scores(
    computed: TreeGraph, reference: TreeGraph, *, tolerance: float = 0.02, step: float = 0.005
) -> SkeletonScore:
    """Precision, recall and F1 of ``computed`` against ``reference`` within ``tolerance`` (metres).

    Examples
    --------
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}, {"id": 1, "xyz": [0, 0, 1], "kind": "trunk"}],
    ...     "edges": [{"source": 0, "target": 1, "length": 1.0}]})
    >>> s = skeleton_scores(g, g)
    >>> s.precision, s.recall, s.f1
    (100.0, 100.0, 100.0)
    """
    cp, clen = sample_edges(computed, step)
    rp, rlen = sample_edges(reference, step)
    precision = recall = f1 = None
    if len(cp) and len(rp):
        d_c, _ = cKDTree(rp).query(cp, distance_upper_bound=tolerance)
        d_r, _ = cKDTree(cp).query(rp, distance_upper_bound=tolerance)
        precision = pct(np.count_nonzero(d_c <= tolerance), len(cp))
        recall = pct(np.count_nonzero(d_r <= tolerance), len(rp))
        f1 = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    elif len(rp):
        recall = 0.0
    return SkeletonScore(
        tolerance=tolerance, precision=precision, recall=recall, f1=f1, computed_length=clen, reference_length=rlen
    )


def _transform(graph: TreeGraph) -> np.ndarray:
    return np.asarray(graph.transform, dtype=np.float64)


def is_identity(graph: TreeGraph) -> bool:
    """True when ``graph.transform`` is the identity (no levelling recorded)."""
    return bool(np.allclose(_transform(graph), _IDENTITY))


def trunk_diameter_at(
    graph: TreeGraph, height: float = 0.5, *, transform: np.ndarray | None = None, max_extrapolation: float = 0.25
) -> float | None:
    """Trunk diameter (2 x interpolated radius) at ``height`` above ground, or None.

    ``transform`` overrides ``graph.transform`` (4x4, input to levelled frame).

    Examples
    --------
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk", "radius": 0.2},
    ...     {"id": 1, "xyz": [0, 0, 1], "kind": "trunk", "radius": 0.1}],
    ...     "edges": [{"source": 0, "target": 1, "length": 1.0}]})
    >>> round(trunk_diameter_at(g, 0.5), 3)
    0.3
    """
    trunk = [n for n in graph.nodes if n.kind == "trunk" and n.radius is not None]
    if not trunk:
        return None
    m = _transform(graph) if transform is None else np.asarray(transform, dtype=np.float64)
    xyz = np.array([n.xyz for n in trunk], dtype=np.float64)
    z = (np.c_[xyz, np.ones(len(xyz))] @ m.T)[:, 2]
    r = np.array([n.radius for n in trunk], dtype=np.float64)
    order = np.argsort(z, kind="stable")
    z, r = z[order], r[order]
    if height < z[0] - max_extrapolation or height > z[-1] + max_extrapolation:
        return None
    return 2.0 * float(np.interp(height, z, r))


def trunk_diameter_error(
    computed: TreeGraph, reference: TreeGraph, *, height: float = 0.5, max_extrapolation: float = 0.25
) -> TrunkDiameter:
    """Computed minus reference trunk diameter at ``height`` above ground.

    Both graphs are in the input frame; the reference is levelled with its own ``transform``, or
    with the computed graph's when the reference's is the identity (a hand-made reference usually
    has none).
    """
    note = None
    ref_m = None
    if is_identity(reference) and not is_identity(computed):
        ref_m = _transform(computed)
    dc, src_c = _diameter(computed, height, None, max_extrapolation)
    dr, src_r = _diameter(reference, height, ref_m, max_extrapolation)
    if ref_m is not None and src_r == "node radii":
        note = "reference levelled with the computed graph's transform"
    if dc is None or dr is None:
        missing = [name for name, d in (("computed", dc), ("reference", dr)) if d is None]
        note = f"no trunk radius at {height:g} m in the {' and '.join(missing)} graph"
    err = None if dc is None or dr is None else dc - dr
    return TrunkDiameter(
        height=height, computed=dc, reference=dr, error=err,
        error_pct=None if err is None or not dr else 100.0 * err / dr,
        computed_source=src_c, reference_source=src_r, note=note,
    )


def measured_diameter(graph: TreeGraph, height: float) -> float | None:
    """The graph's own trunk measurement at 0.5 m or 1.3 m (``graph.trunk``), if it has one."""
    trunk = getattr(graph, "trunk", None)
    if trunk is None:
        return None
    for h, name in ((0.5, "diameter_05"), (1.3, "diameter_13")):
        if abs(height - h) < 1e-9:
            return getattr(trunk, name, None)
    return None


def _diameter(graph, height, transform, max_extrapolation) -> tuple[float | None, str | None]:
    d = measured_diameter(graph, height)
    if d is not None:
        return d, "trunk measures"
    d = trunk_diameter_at(graph, height, transform=transform, max_extrapolation=max_extrapolation)
    return d, None if d is None else "node radii"
