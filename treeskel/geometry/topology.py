"""Array view of a :class:`TreeGraph` in the levelled frame, and its split into fork-to-fork segments.

Nodes are addressed by their position ``i`` in ``Topology.ids``; ``parent[i]`` is -1 at the root.
The split follows the spec of ``graph.json`` segments: the trunk nodes form segment 0; every other
segment starts at a branch node whose parent is a trunk node or a fork (two or more children) and
runs through single-child nodes to the next fork (included) or a tip.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from treeskel.errors import TreeskelError
from treeskel.schema import TreeGraph


def apply_transform(transform: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a 4x4 affine transform to points (n, 3)."""
    t = np.asarray(transform, dtype=float)
    return np.asarray(xyz, dtype=float) @ t[:3, :3].T + t[:3, 3]


@dataclass
class Topology:
    """Parent/child arrays of a tree graph with node positions in the levelled frame."""

    ids: np.ndarray
    pos: np.ndarray
    parent: np.ndarray
    children: list[list[int]]
    is_trunk: np.ndarray
    depth: np.ndarray
    index: dict[int, int] = field(default_factory=dict)

    @classmethod
    def from_graph(cls, graph: TreeGraph, transform: np.ndarray | None = None) -> Topology:
        """Build the arrays; ``transform`` defaults to ``graph.transform`` (input -> levelled)."""
        t = np.asarray(graph.transform if transform is None else transform, dtype=float)
        ids = np.array([n.id for n in graph.nodes], dtype=np.int64)
        index = {int(i): k for k, i in enumerate(ids)}
        pos = apply_transform(t, np.array([n.xyz for n in graph.nodes], dtype=float).reshape(-1, 3))
        parent = np.full(len(ids), -1, dtype=np.int64)
        children: list[list[int]] = [[] for _ in ids]
        for e in graph.edges:
            s, c = index[e.source], index[e.target]
            if parent[c] != -1:
                raise TreeskelError(f"node {e.target} has two parents; the graph must be a tree")
            parent[c] = s
            children[s].append(c)
        for ch in children:
            ch.sort(key=lambda k: int(ids[k]))  # deterministic order whatever the edge order
        is_trunk = np.array([n.kind == "trunk" for n in graph.nodes], dtype=bool)
        depth = np.full(len(ids), np.nan)
        root = index.get(graph.root)
        if root is None:
            raise TreeskelError("graph has no root node")
        depth[root] = 0.0
        stack = [root]
        order = []
        while stack:
            k = stack.pop()
            order.append(k)
            for c in children[k]:
                depth[c] = depth[k] + float(np.linalg.norm(pos[c] - pos[k]))
                stack.append(c)
        if len(order) != len(ids):
            raise TreeskelError(f"{len(ids) - len(order)} nodes are not reachable from the root")
        return cls(ids=ids, pos=pos, parent=parent, children=children, is_trunk=is_trunk, depth=depth, index=index)

    def subtree(self, k: int) -> list[int]:
        """Indices of ``k`` and every node below it, in depth-first order."""
        out, stack = [], [k]
        while stack:
            j = stack.pop()
            out.append(j)
            stack.extend(reversed(self.children[j]))
        return out

    def path_point(self, start: int, chain: list[int], distance: float) -> np.ndarray:
        """The point ``distance`` along the polyline ``start -> chain[0] -> ...`` (the end if shorter)."""
        pts = np.vstack([self.pos[start][None], self.pos[chain]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if distance >= cum[-1] or cum[-1] == 0:
            return pts[-1].copy()
        j = int(np.searchsorted(cum, distance, side="right") - 1)
        f = (distance - cum[j]) / max(seg[j], 1e-12)
        return pts[j] + f * (pts[j + 1] - pts[j])


@dataclass
class RawSegment:
    """A segment as node indices: ``chain`` from base to tip, grown from ``junction`` (-1 for the trunk)."""

    id: int
    chain: list[int]
    junction: int
    parent_segment: int | None
    order: int = 0
    continues_parent: bool = False


def split_segments(topo: Topology) -> tuple[list[RawSegment], np.ndarray]:
    """Split into segment 0 (the trunk) and fork-to-fork branch segments.

    Returns the segments (ids in depth-first order from the root, deterministic) and the segment
    index of every node. Orders and continuation flags are set later, once diameters are known.
    """
    n = len(topo.ids)
    seg_of = np.full(n, -1, dtype=np.int64)
    trunk = [int(k) for k in np.flatnonzero(topo.is_trunk)]
    trunk.sort(key=lambda k: (topo.depth[k], int(topo.ids[k])))
    segments = [RawSegment(id=0, chain=trunk, junction=-1, parent_segment=None)]
    seg_of[trunk] = 0
    root = int(np.flatnonzero(topo.parent == -1)[0])
    starts: list[tuple[int, int]] = []  # (junction, first node)

    def push_children(k: int) -> None:
        for c in reversed(topo.children[k]):
            if not topo.is_trunk[c]:
                starts.append((k, c))

    for k in reversed(trunk):
        push_children(k)
    if not trunk:  # a graph without trunk nodes: the root starts the first branch segment
        starts.append((-1, root))
    while starts:
        junction, first = starts.pop()
        chain = [first]
        while len(topo.children[chain[-1]]) == 1 and not topo.is_trunk[topo.children[chain[-1]][0]]:
            chain.append(topo.children[chain[-1]][0])
        sid = len(segments)
        parent_seg = int(seg_of[junction]) if junction >= 0 else None
        segments.append(RawSegment(id=sid, chain=chain, junction=junction, parent_segment=parent_seg))
        seg_of[chain] = sid
        if len(topo.children[chain[-1]]) >= 2:
            push_children(chain[-1])
    return segments, seg_of
