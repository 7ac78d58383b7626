"""Node and edge verification: the paper's comparison of a computed graph with a reference graph.

Both graphs are first reduced to their *fork graphs*: every node with exactly two connections is
removed and its two edges are joined, so what is left are the root, the forks and the tips, joined
by *chains* (the polylines of the removed nodes). Before that, side subtrees that reach less than
``spur_length`` (default: 50 mm, the node tolerance) beyond their fork are removed (the
farthest-reaching child of a node always stays, so branch ends keep their tips): a cluster graph
grows many side spurs one or two clusters long, and a spur that short is below the evaluation's
resolution, not a branch fork (the paper reduces the graph so "that there were only
branch fork points in the graph"). ``spur_length=0`` is the paper's literal procedure.

Node verification
    A reference node is true when a computed fork-graph node lies within ``node_tolerance`` with
    at least one *equivalent connection*. A reference connection (chain from r) and a computed
    connection (chain from c) are equivalent when their directions agree within
    ``connection_angle_deg``; each direction is measured from the node to the point of its chain at
    the same arc length ``s = min(reference chain length, computed chain length)``, so a long
    curved computed chain is compared with a straight reference edge over the same distance. The
    pairing is one-to-one (Hungarian assignment on distance among the equivalent pairs), so one
    computed node never confirms two reference forks. A reference node whose candidate has no
    direction agreement is still true when a computed neighbour of the candidate is matched to a
    reference neighbour of the node (topological equivalence).
Edge verification
    A reference edge (a chain of the reference fork graph) is true when both its end nodes are
    matched and their computed partners are joined directly by one chain of the computed fork graph.
    Shares are plain and weighted by the reference chain length.
Groups
    A node belongs to its ``leading_branch`` (trunk nodes, ``leading_branch`` null, form the 'trunk'
    group); an edge belongs to the group of its end further from the root.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from treeskel.evaluate.params import EvalParams
from treeskel.evaluate.report import EdgeFailure, GraphScores, GroupScore, NodeMatch, pct
from treeskel.schema.graph import Edge, LeadingBranch, Node, TreeGraph

_UNMATCHED_COST = 1e9


@dataclass
class Chain:
    """A fork-graph edge: kept nodes ``a`` and ``b`` (indices) and the original polyline between them."""

    a: int
    b: int
    path: np.ndarray  # original node indices, a first
    points: np.ndarray  # (k, 3) positions along the path
    cumlen: np.ndarray  # (k,) arc length from a

    @property
    def length(self) -> float:
        return float(self.cumlen[-1])

    def point_at(self, s: float, from_node: int) -> np.ndarray:
        """Point at arc length ``s`` from end ``from_node`` (``a`` or ``b``)."""
        if from_node == self.a:
            t = s
        else:
            t = self.length - s
        return np.array([np.interp(t, self.cumlen, self.points[:, k]) for k in range(3)])


@dataclass
class ForkGraph:
    """A graph reduced to root, forks and tips (see module docstring). Indices are into ``nodes``."""

    nodes: list[Node]
    xyz: np.ndarray
    chains: list[Chain]
    incident: list[list[int]] = field(default_factory=list)  # chain indices per node
    root: int | None = None
    depth: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # hops from root, -1 unreachable

    def neighbours(self, i: int) -> set[int]:
        return {self.chains[c].b if self.chains[c].a == i else self.chains[c].a for c in self.incident[i]}


def _prune_spurs(adj: list[set[int]], xyz: np.ndarray, root: int | None, spur_length: float) -> np.ndarray:
    """Remove side subtrees that reach less than ``spur_length`` beyond their fork.

    The graph is rooted at ``root`` (breadth-first); a child subtree's *reach* is the edge to it
    plus its longest path down. At each node, every child subtree reaching less than
    ``spur_length`` is removed, except the farthest-reaching child when all are short (that is the
    end of a branch, whose tip stays). Spurs on spurs go with their spur, and since the
    farthest-reaching child always stays, no real branch is shortened. Subtrees that touch a
    cycle, and parts the root does not reach, are left alone. Returns the mask of removed nodes;
    ``adj`` is updated in place.
    """
    n = len(adj)
    dead = np.zeros(n, dtype=bool)
    if root is None or n == 0:
        return dead
    parent = np.full(n, -1, dtype=np.int64)
    order, seen = [root], {root}
    cyclic = np.zeros(n, dtype=bool)
    for v in order:  # grows while iterating: breadth-first
        for w in adj[v]:
            if w not in seen:
                seen.add(w)
                parent[w] = v
                order.append(w)
            elif w != parent[v]:
                cyclic[v] = cyclic[w] = True
    children: list[list[int]] = [[] for _ in range(n)]
    for v in order[1:]:
        children[parent[v]].append(v)
    height = np.zeros(n)
    for v in reversed(order):  # bottom-up: longest path down, and whether a cycle touches the subtree
        for c in children[v]:
            height[v] = max(height[v], float(np.linalg.norm(xyz[c] - xyz[v])) + height[c])
            cyclic[v] |= cyclic[c]
    for v in order:
        if dead[v] or len(children[v]) < 1:
            continue
        reach = [(float(np.linalg.norm(xyz[c] - xyz[v])) + height[c], c) for c in children[v]]
        far = max(reach)[1]
        for r, c in reach:
            if r < spur_length and c != far and not cyclic[c]:
                stack = [c]
                while stack:
                    u = stack.pop()
                    dead[u] = True
                    stack.extend(children[u])
    for v in np.flatnonzero(dead):
        for w in adj[v]:
            adj[w].discard(v)
        adj[v].clear()
    return dead


def fork_graph(graph: TreeGraph, *, contract: bool = True, spur_length: float = 0.0) -> ForkGraph:
    """Reduce a graph to its fork graph: remove every degree-2 node (the root is always kept).

    With ``spur_length > 0``, side subtrees reaching less than that beyond their fork are removed
    first (see :func:`_prune_spurs`), so side spurs too short to verify do not count as forks. With
    ``contract=False`` every node is kept and each edge is its own chain. Duplicate edges and
    self-loops are ignored; a closed ring of degree-2 nodes with no fork is dropped.
    """
    nodes = list(graph.nodes)
    n = len(nodes)
    index = {node.id: i for i, node in enumerate(nodes)}
    xyz = np.array([node.xyz for node in nodes], dtype=np.float64).reshape(n, 3)
    pairs = {tuple(sorted((index[e.source], index[e.target]))) for e in graph.edges if e.source != e.target}
    adj_sets: list[set[int]] = [set() for _ in range(n)]
    for a, b in pairs:
        adj_sets[a].add(b)
        adj_sets[b].add(a)
    root = index.get(graph.root)
    dead = _prune_spurs(adj_sets, xyz, root, spur_length) if spur_length > 0 else np.zeros(n, dtype=bool)
    adj = [sorted(a) for a in adj_sets]
    keep = np.array([len(a) != 2 for a in adj], dtype=bool) if contract else np.ones(n, bool)
    keep &= ~dead
    if root is not None:
        keep[root] = True
    new_of_old = -np.ones(n, dtype=np.int64)
    new_of_old[keep] = np.arange(int(keep.sum()))

    chains: list[Chain] = []
    used: set[tuple[int, int]] = set()
    for start in np.flatnonzero(keep):
        for first in adj[start]:
            if (start, first) in used:
                continue
            path = [int(start)]
            prev, cur = int(start), int(first)
            used.add((prev, cur))
            while not keep[cur]:
                path.append(cur)
                nxt = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
                prev, cur = cur, nxt
                used.add((prev, cur))
            path.append(cur)
            used.add((cur, prev))  # the same chain walked from its other end
            p = np.asarray(path)
            pts = xyz[p]
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            chains.append(Chain(int(new_of_old[p[0]]), int(new_of_old[p[-1]]), p, pts, cum))

    kept = np.flatnonzero(keep)
    fg = ForkGraph([nodes[i] for i in kept], xyz[kept], chains)
    fg.incident = [[] for _ in kept]
    for ci, ch in enumerate(chains):
        fg.incident[ch.a].append(ci)
        if ch.b != ch.a:
            fg.incident[ch.b].append(ci)
    fg.root = None if root is None else int(new_of_old[root])
    fg.depth = -np.ones(len(kept), dtype=np.int64)
    if fg.root is not None:
        fg.depth[fg.root] = 0
        queue = deque([fg.root])
        while queue:
            i = queue.popleft()
            for j in fg.neighbours(i):
                if fg.depth[j] < 0:
                    fg.depth[j] = fg.depth[i] + 1
                    queue.append(j)
    return fg


def reduce_to_forks(graph: TreeGraph, *, spur_length: float = 0.0) -> TreeGraph:
    """The graph with every degree-2 node removed, as a :class:`TreeGraph` (the paper's fork graph).

    Edges point away from the root and carry the length of the joined chain; leading branches keep
    their ids and point counts, with the base node moved to the branch's fork-graph node nearest
    the root.

    Examples
    --------
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": i, "xyz": [0, 0, i], "kind": "trunk"} for i in range(4)],
    ...     "edges": [{"source": i, "target": i + 1, "length": 1.0} for i in range(3)]})
    >>> f = reduce_to_forks(g)
    >>> [n.id for n in f.nodes], [(e.source, e.target, e.length) for e in f.edges]
    ([0, 3], [(0, 3, 3.0)])
    """
    fg = fork_graph(graph, spur_length=spur_length)
    ids = [node.id for node in fg.nodes]
    edges = []
    for ch in fg.chains:
        if ch.a == ch.b:
            continue
        a, b = ch.a, ch.b
        if fg.depth[b] >= 0 and (fg.depth[a] < 0 or fg.depth[b] < fg.depth[a]):
            a, b = b, a
        edges.append(Edge(source=ids[a], target=ids[b], length=ch.length))
    lbs = []
    for lb in graph.leading_branches:
        members = [i for i, node in enumerate(fg.nodes) if node.leading_branch == lb.id]
        if members:
            base = min(members, key=lambda i: (fg.depth[i] < 0, fg.depth[i]))
            lbs.append(LeadingBranch(id=lb.id, base_node=ids[base], n_points=lb.n_points))
    return TreeGraph(
        units=graph.units, frame=graph.frame, transform=graph.transform, root=graph.root,
        nodes=fg.nodes, edges=edges, leading_branches=lbs,
    )


def _equivalent(ref: ForkGraph, r: int, comp: ForkGraph, c: int, cos_tol: float) -> bool:
    """True when some connection of reference node r and some of computed node c point the same way."""
    for rc in ref.incident[r]:
        rch = ref.chains[rc]
        for cc in comp.incident[c]:
            cch = comp.chains[cc]
            s = min(rch.length, cch.length)
            if s <= 0:
                continue
            u = rch.point_at(s, r) - ref.xyz[r]
            v = cch.point_at(s, c) - comp.xyz[c]
            nu, nv = np.linalg.norm(u), np.linalg.norm(v)
            if nu > 0 and nv > 0 and float(u @ v) >= cos_tol * nu * nv:
                return True
    return False


def match_nodes(ref: ForkGraph, comp: ForkGraph, params: EvalParams) -> dict[int, int]:
    """One-to-one matching of reference to computed fork-graph nodes (indices), see module docstring."""
    if len(ref.nodes) == 0 or len(comp.nodes) == 0:
        return {}
    tree = cKDTree(comp.xyz)
    near = tree.query_ball_point(ref.xyz, params.node_tolerance)
    cos_tol = float(np.cos(np.radians(params.connection_angle_deg)))
    pairs = [(r, c) for r, cs in enumerate(near) for c in cs if _equivalent(ref, r, comp, c, cos_tol)]
    match: dict[int, int] = {}
    if pairs:
        rows = sorted({r for r, _ in pairs})
        cols = sorted({c for _, c in pairs})
        ri = {r: i for i, r in enumerate(rows)}
        ci = {c: i for i, c in enumerate(cols)}
        cost = np.full((len(rows), len(cols)), _UNMATCHED_COST)
        for r, c in pairs:
            cost[ri[r], ci[c]] = np.linalg.norm(ref.xyz[r] - comp.xyz[c])
        for i, j in zip(*linear_sum_assignment(cost), strict=True):
            if cost[i, j] < _UNMATCHED_COST:
                match[rows[i]] = cols[j]
    # Topological rescue: a close computed node whose neighbour is the partner of a reference neighbour.
    changed = True
    while changed:
        changed = False
        taken = set(match.values())
        for r, cs in enumerate(near):
            if r in match:
                continue
            partners = {match[q] for q in ref.neighbours(r) if q in match}
            best = [
                (float(np.linalg.norm(ref.xyz[r] - comp.xyz[c])), c)
                for c in cs
                if c not in taken and comp.neighbours(c) & partners
            ]
            if best:
                match[r] = min(best)[1]
                taken.add(match[r])
                changed = True
    return match


def _hops(fg: ForkGraph, a: int, b: int) -> int | None:
    """Fork-graph edges on the shortest path from a to b, None when not connected."""
    dist = {a: 0}
    queue = deque([a])
    while queue:
        u = queue.popleft()
        if u == b:
            return dist[u]
        for w in fg.neighbours(u):
            if w not in dist:
                dist[w] = dist[u] + 1
                queue.append(w)
    return None


def _group_of(node: Node) -> tuple[int, str, int | None]:
    if node.leading_branch is None:
        return (0, "trunk", None)
    return (node.leading_branch, f"LB {node.leading_branch}", node.leading_branch)


def verify_graph(computed: TreeGraph, reference: TreeGraph, params: EvalParams | None = None) -> GraphScores:
    """Node and edge verification of ``computed`` against ``reference``, overall and per leading branch.

    Parameters
    ----------
    computed : TreeGraph
        The graph to score, any node density (it is reduced to forks here).
    reference : TreeGraph
        The reference fork graph, same coordinate frame (see ``docs/reference-graph.md``).
    params : EvalParams, optional

    Examples
    --------
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}, {"id": 1, "xyz": [0, 0, 1], "kind": "trunk"}],
    ...     "edges": [{"source": 0, "target": 1, "length": 1.0}]})
    >>> s = verify_graph(g, g)
    >>> s.overall.nodes_true_pct, s.overall.edges_true_pct
    (100.0, 100.0)
    """
    params = params or EvalParams()
    comp = fork_graph(computed, spur_length=params.spur_length)
    ref = fork_graph(reference, contract=params.contract_reference, spur_length=params.spur_length)
    match = match_nodes(ref, comp, params)
    comp_edges = {frozenset((ch.a, ch.b)) for ch in comp.chains}
    failures: list[EdgeFailure] = []

    groups: dict[tuple[int, str, int | None], dict[str, float]] = {}

    def bucket(key: tuple[int, str, int | None]) -> dict[str, float]:
        return groups.setdefault(key, dict(n=0, nt=0, e=0, et=0, L=0.0, Lt=0.0))

    for r, node in enumerate(ref.nodes):
        b = bucket(_group_of(node))
        b["n"] += 1
        b["nt"] += r in match
    for ch in ref.chains:
        if ch.a == ch.b:
            continue
        da, db = ref.depth[ch.a], ref.depth[ch.b]
        # the end further from the root owns the edge; an end the root cannot reach counts as further
        far = ch.a if (da < 0 <= db) or (min(da, db) >= 0 and da > db) else ch.b
        owner = ref.nodes[far]
        ok = ch.a in match and ch.b in match and frozenset((match[ch.a], match[ch.b])) in comp_edges
        if not ok:
            near = ch.b if far == ch.a else ch.a
            both = ch.a in match and ch.b in match
            failures.append(EdgeFailure(
                source=ref.nodes[near].id, target=ref.nodes[far].id, group=_group_of(owner)[1],
                reason="not joined directly" if both else "unmatched end",
                computed_hops=_hops(comp, match[ch.a], match[ch.b]) if both else None,
            ))
        b = bucket(_group_of(owner))
        b["e"] += 1
        b["et"] += ok
        b["L"] += ch.length
        b["Lt"] += ch.length if ok else 0.0

    def score(name: str, lb: int | None, b: dict[str, float]) -> GroupScore:
        return GroupScore(
            group=name, leading_branch=lb,
            n_nodes=int(b["n"]), nodes_true=int(b["nt"]), nodes_true_pct=pct(b["nt"], b["n"]),
            n_edges=int(b["e"]), edges_true=int(b["et"]), edges_true_pct=pct(b["et"], b["e"]),
            edge_length=b["L"], edge_length_true=b["Lt"], edges_length_weighted_pct=pct(b["Lt"], b["L"]),
        )

    total = dict(n=0, nt=0, e=0, et=0, L=0.0, Lt=0.0)
    for b in groups.values():
        for k in total:
            total[k] += b[k]
    matches = [
        NodeMatch(reference=ref.nodes[r].id, computed=comp.nodes[c].id, distance=float(np.linalg.norm(ref.xyz[r] - comp.xyz[c])))
        for r, c in sorted(match.items())
    ]
    return GraphScores(
        n_reference_nodes=len(ref.nodes),
        n_computed_nodes=len(comp.nodes),
        n_computed_edges=len(comp_edges),
        overall=score("all", None, total),
        groups=[score(name, lb, groups[key]) for key in sorted(groups) for _, name, lb in [key]],
        matches=matches,
        unmatched_reference=[node.id for r, node in enumerate(ref.nodes) if r not in match],
        failed_edges=failures,
    )
