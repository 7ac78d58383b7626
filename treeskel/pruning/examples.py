"""Hand-made skeletons for documentation and tests: straight axes with linear taper.

:class:`TreeBuilder` grows a trunk and straight branches node by node; :meth:`TreeBuilder.graph`
returns a :class:`TreeGraph` with radii and segments (via :func:`treeskel.geometry.describe`).
All in a levelled frame (z up, ground at 0) unless a transform is given.
"""

from __future__ import annotations

import numpy as np

from treeskel.geometry import describe
from treeskel.schema import Edge, Node, TreeGraph


def unit_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector with the given elevation above the horizontal and azimuth from +x."""
    e, a = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


class TreeBuilder:
    """Build a tree graph from straight, tapering axes.

    Examples
    --------
    >>> b = TreeBuilder()
    >>> t = b.trunk(height=1.6, radius=0.12)
    >>> s = b.branch(t[-1], elevation=30, azimuth=0, length=2.0, r0=0.05, r1=0.02, leading=1)
    >>> g = b.graph()
    >>> len(g.segments), g.segments[1].order
    (2, 1)
    """

    def __init__(self, step: float = 0.05):
        self.step = step
        self.nodes: list[Node] = []
        self.edges: list[Edge] = []
        self.pos: dict[int, np.ndarray] = {}

    def _add(self, xyz, kind, radius, leading=None, parent=None) -> int:
        nid = len(self.nodes)
        self.nodes.append(Node(id=nid, xyz=tuple(float(v) for v in xyz), kind=kind, leading_branch=leading,
                               radius=float(radius), n_points=0))
        self.pos[nid] = np.asarray(xyz, dtype=float)
        if parent is not None:
            self.edges.append(Edge(source=parent, target=nid, length=float(np.linalg.norm(self.pos[parent] - xyz))))
        return nid

    def trunk(self, height: float = 1.6, radius: float = 0.12, top_radius: float | None = None) -> list[int]:
        """Trunk nodes from the ground to ``height``; returns their ids bottom to top."""
        n = max(2, int(round(height / (2 * self.step))) + 1)
        zs = np.linspace(0.0, height, n)
        r_top = radius * 0.9 if top_radius is None else top_radius
        ids, prev = [], None
        for k, z in enumerate(zs):
            prev = self._add((0.0, 0.0, z), "trunk", radius + (r_top - radius) * k / (n - 1), parent=prev)
            ids.append(prev)
        return ids

    def branch(self, parent_node: int, *, elevation: float, azimuth: float, length: float, r0: float, r1: float,
               leading: int = 1, start_at: float | None = None) -> list[int]:
        """A straight branch from ``parent_node`` (its junction); returns its node ids base to tip."""
        d = unit_direction(elevation, azimuth)
        n = max(2, int(round(length / self.step)))
        ids, prev = [], parent_node
        for k in range(1, n + 1):
            f = k / n
            prev = self._add(self.pos[parent_node] + d * length * f, "branch", r0 + (r1 - r0) * f, leading, prev)
            ids.append(prev)
        return ids

    def along(self, ids: list[int], distance: float) -> int:
        """The node of ``ids`` nearest ``distance`` along them from the first."""
        p0 = self.pos[ids[0]]
        return min(ids, key=lambda i: (abs(np.linalg.norm(self.pos[i] - p0) - distance), i))

    def graph(self, transform: np.ndarray | None = None) -> TreeGraph:
        """The graph (positions mapped back through ``transform`` if given) with segments."""
        nodes, tr = self.nodes, np.eye(4)
        if transform is not None:
            tr = np.asarray(transform, dtype=float)
            inv = np.linalg.inv(tr)
            nodes = [n.model_copy(update={"xyz": tuple(float(v) for v in inv[:3, :3] @ np.array(n.xyz) + inv[:3, 3])})
                     for n in nodes]
        g = TreeGraph(root=0, nodes=nodes, edges=self.edges, transform=tr.tolist())
        return describe(g)


def scaffold_tree(builder: TreeBuilder | None = None, n: int = 3) -> tuple[TreeBuilder, list[list[int]]]:
    """A 1.6 m stem with ``n`` scaffolds at 30 deg elevation, evenly spread in azimuth, at the top."""
    b = builder or TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    scaffolds = []
    for k in range(n):
        junction = t[-1 - 2 * k]
        scaffolds.append(b.branch(junction, elevation=30, azimuth=360.0 * k / n, length=2.5, r0=0.05, r1=0.02,
                                  leading=k + 1))
    return b, scaffolds


def sprout_tree() -> TreeGraph:
    """:func:`scaffold_tree` with one water sprout rising vertically from the first scaffold."""
    b, sc = scaffold_tree()
    b.branch(b.along(sc[0], 1.0), elevation=88, azimuth=10, length=1.0, r0=0.012, r1=0.008, leading=1)
    return b.graph()
