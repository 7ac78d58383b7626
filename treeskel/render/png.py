"""Three-view PNG preview of a result: points coloured by label, the skeleton over them, cuts marked.

Views are drawn in the levelled frame (``graph.transform``: z up, ground at z = 0) so a tilted
scan still stands upright: front (x-z), side (y-z) and top (x-y), all at the same scale.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on workers; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from treeskel import labels as L  # noqa: E402
from treeskel.errors import TreeskelError  # noqa: E402
from treeskel.render.colours import label_colours  # noqa: E402
from treeskel.schema import PruningCandidate, PruningReport, TreeGraph  # noqa: E402

_VIEWS = (("front (x-z)", 0, 2), ("side (y-z)", 1, 2), ("top (x-y)", 0, 1))


def _apply(transform: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    return xyz @ transform[:3, :3].T + transform[:3, 3]


def _cut_arrays(cuts) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Cut positions (input frame), selected flags and text labels from any accepted cut form."""
    if cuts is None:
        return np.empty((0, 3)), np.empty(0, bool), []
    if isinstance(cuts, PruningReport):
        cuts = cuts.candidates
    if isinstance(cuts, np.ndarray):
        xyz = np.asarray(cuts, dtype=float).reshape(-1, 3)
        return xyz, np.ones(len(xyz), bool), [str(i + 1) for i in range(len(xyz))]
    cands: Sequence[PruningCandidate] = list(cuts)
    if not cands:
        return np.empty((0, 3)), np.empty(0, bool), []
    if not isinstance(cands[0], PruningCandidate):
        xyz = np.asarray(cands, dtype=float).reshape(-1, 3)
        return xyz, np.ones(len(xyz), bool), [str(i + 1) for i in range(len(xyz))]
    xyz = np.array([c.cut_xyz for c in cands], dtype=float)
    sel = np.array([c.selected for c in cands], bool)
    return xyz, sel, [str(c.id) for c in cands]


def render(
    xyz: np.ndarray,
    labels: np.ndarray | None,
    graph: TreeGraph | None,
    path: str | Path,
    cuts=None,
    *,
    max_points: int = 150_000,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Write a three-view PNG of a cloud, its labels, its skeleton and pruning cuts.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Points in the input frame (the frame of ``graph``).
    labels : ndarray of shape (n,) or None
        Label codes (:mod:`treeskel.labels`); None draws every point grey.
    graph : TreeGraph or None
        Skeleton in the input frame; its ``transform`` levels the views. None draws points only.
    path : str or Path
        Output PNG path; parent directories are created.
    cuts : PruningReport, list of PruningCandidate, or ndarray (k, 3), optional
        Cuts to mark: selected cuts as red crosses, deferred ones as orange crosses, with their ids.
    max_points : int
        Points drawn at most; a fixed-seed random subset keeps previews fast and deterministic.
    title : str, optional
        Figure title.
    dpi : int
        Resolution of the PNG.

    Returns
    -------
    Path
        The written file.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> pts = np.random.default_rng(0).normal(size=(500, 3))
    >>> out = render(pts, np.full(500, 2), None, os.path.join(tempfile.mkdtemp(), "t.png"))
    >>> out.stat().st_size > 1000
    True
    """
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise TreeskelError(f"render needs points of shape (n, 3), got {xyz.shape}")
    if labels is not None and len(labels) != len(xyz):
        raise TreeskelError(f"render got {len(labels)} labels for {len(xyz)} points")
    transform = np.asarray(graph.transform, dtype=float) if graph is not None else np.eye(4)
    idx = np.arange(len(xyz))
    if len(xyz) > max_points:
        idx = np.sort(np.random.default_rng(0).choice(len(xyz), max_points, replace=False))
    pts = _apply(transform, xyz[idx])
    codes = np.asarray(labels)[idx] if labels is not None else np.full(len(idx), -1)
    colours = label_colours(codes)
    # Ground and noise first, so tree points are drawn over them.
    order = np.argsort(np.isin(codes, [L.GROUND, L.NOISE]) == 0, kind="stable")
    pts, colours, codes = pts[order], colours[order], codes[order]

    segs = np.empty((0, 2, 3))
    trunk_edge = np.empty(0, bool)
    root = None
    if graph is not None and graph.nodes:
        nodes = graph.node_index()
        ids = list(nodes)
        pos = _apply(transform, np.array([nodes[i].xyz for i in ids], dtype=float))
        where = {i: k for k, i in enumerate(ids)}
        root = pos[where[graph.root]]  # drawn even when the graph is a lone root without edges
        if graph.edges:
            segs = np.stack(
                [np.stack([pos[where[e.source]], pos[where[e.target]]]) for e in graph.edges]
            )
            trunk_edge = np.array(
                [nodes[e.source].kind == "trunk" and nodes[e.target].kind == "trunk" for e in graph.edges]
            )
    cut_xyz, cut_sel, cut_text = _cut_arrays(cuts)
    cut_pts = _apply(transform, cut_xyz) if len(cut_xyz) else cut_xyz

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(16, 6), dpi=dpi)
    size = float(np.clip(40_000 / max(len(pts), 1), 0.05, 4.0))
    for ax, (name, a, b) in zip(axes, _VIEWS, strict=True):
        if len(pts):
            ax.scatter(pts[:, a], pts[:, b], s=size, c=colours, marker=".", linewidths=0, rasterized=True)
        if len(segs):
            ax.add_collection(LineCollection(segs[~trunk_edge][:, :, [a, b]], colors="k", linewidths=0.8))
            ax.add_collection(LineCollection(segs[trunk_edge][:, :, [a, b]], colors="k", linewidths=2.0))
        if root is not None:
            ax.scatter([root[a]], [root[b]], s=40, facecolors="none", edgecolors="k", linewidths=1.5, zorder=4)
        if len(cut_pts):
            for sel, colour in ((True, "red"), (False, "darkorange")):
                m = cut_sel == sel
                ax.scatter(cut_pts[m, a], cut_pts[m, b], s=70, c=colour, marker="x", linewidths=2.0, zorder=5)
            for p, t in zip(cut_pts, cut_text, strict=True):
                ax.annotate(t, (p[a], p[b]), xytext=(3, 3), textcoords="offset points", fontsize=7, color="red")
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.grid(True, linewidth=0.3, alpha=0.5)
        ax.set_xlabel("m")
    present = sorted(int(c) for c in np.unique(codes) if c >= 0)
    handles = [Line2D([], [], marker="o", linestyle="", color=label_colours(np.array([c]))[0], label=L.name(c))
               for c in present[:14]]
    if len(cut_pts):
        handles.append(Line2D([], [], marker="x", linestyle="", color="red", label="cut (selected)"))
        if (~cut_sel).any():
            handles.append(Line2D([], [], marker="x", linestyle="", color="darkorange", label="cut (deferred)"))
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=8, frameon=False)
    n_nodes = len(graph.nodes) if graph is not None else 0
    fig.suptitle(title or f"{len(xyz)} points ({len(idx)} drawn), {n_nodes} nodes, {len(cut_pts)} cuts", fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path)
    plt.close(fig)
    return path
