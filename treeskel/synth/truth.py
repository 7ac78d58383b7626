"""Ground truth of a synthetic tree: skeleton, fork-only reference graph, pruning targets, files.

Skeleton (``skeleton.json``)
    Every node of every **major** axis (trunk and major branches, see
    :mod:`treeskel.synth.architecture`), spaced 5 cm on the trunk and 4 cm on branches. A branch's
    first node is its fork on the parent's axis (shared with the parent), its second where its axis
    leaves the parent's bark. ``radius`` is the exact mean tube radius arriving at the node. The root
    is the trunk base (on the ground). Minor shoots are not in the skeleton.

Reference graph (``reference_graph.json``)
    The skeleton reduced like the method paper's manual reference: the root, every fork (a node where
    a major branch leaves its parent: on the trunk and on branches) and every major tip; every node
    with exactly two connections is removed and its neighbours joined. Node ids are the skeleton's.
    ``n_points`` of a reference node counts the points of the skeleton path it stands for.

Pruning truth (``truth.json`` ``pruning``)
    One entry per planted defect that ended up major (``planted: true``) and per natural crossing
    of two major branches whose bark comes within 2 cm away from their forks (``planted: false``;
    the thinner branch is the target): its kind, the skeleton node ids of the removed branch (the
    whole subtree beyond the fork), the fork node on the parent, the cut position 3 cm out from the
    parent's bark along the branch axis (the branch collar), the diameter there and at the base, the
    parent's diameter at the fork and the ratio, the elevation of the branch chord (exit node to tip,
    levelled frame), the angle between its horizontal heading and the direction to the trunk axis,
    the removed wood volume (including the minor shoots on it) and ``measures`` (crossings: the
    smallest bark-to-bark clearance). Natural laterals that grow into the crown by the default pruning
    profile's own definition on the exact axes (:func:`treeskel.synth.pruning.natural_inward`) are
    listed too, ``kind: inward``, ``planted: false``, ``optional: true``: a cut there is not wrong,
    and not finding one is not a miss (they are placed at random near the crown's centre and sit
    near the rule's thresholds as often as not). Every other entry has ``optional: false``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from treeskel.errors import ReferenceFormatError
from treeskel.schema import Edge, LeadingBranch, Node, TreeGraph


def _apply(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ M[:3, :3].T + M[:3, 3]


@dataclass
class SkeletonIndex:
    """Where each (axis, node index) of the architecture sits in the skeleton."""

    ids: dict[tuple[int, int], int]
    xyz_local: np.ndarray
    radius: np.ndarray
    parent: np.ndarray
    kind: list[str]
    leading: list[int | None]
    extra: dict = field(default_factory=dict)


def index_skeleton(arch) -> SkeletonIndex:
    ids: dict[tuple[int, int], int] = {}
    xyz, rad, par, kind, lead, axis = [], [], [], [], [], []
    for ax in arch.axes:
        if not ax.major:
            continue
        for j in range(len(ax.pts)):
            if j == 0 and ax.parent >= 0:
                ids[(ax.id, 0)] = ids[(ax.parent, ax.parent_node)]
                continue
            nid = len(xyz)
            ids[(ax.id, j)] = nid
            xyz.append(ax.pts[j])
            rad.append(ax.r_in[j])
            par.append(-1 if (j == 0) else ids[(ax.id, j - 1)])
            kind.append("trunk" if ax.kind == "trunk" else "branch")
            lead.append(None if ax.kind == "trunk" else ax.leading)
            axis.append(ax.id)
    sk = SkeletonIndex(ids, np.array(xyz), np.array(rad), np.array(par), kind, lead)
    sk.extra["axis"] = axis
    sk.extra["order"] = [arch.axes[a].order for a in axis]
    sk.extra["axis_kind"] = [arch.axes[a].defect or arch.axes[a].kind for a in axis]
    return sk


def skeleton_graph(
    sk: SkeletonIndex,
    M: np.ndarray,
    transform: np.ndarray,
    n_points: np.ndarray,
    leading_base: dict[int, int],
    leading_points: dict[int, int],
) -> TreeGraph:
    xyz = _apply(M, sk.xyz_local)
    nodes = [
        Node(
            id=i,
            xyz=tuple(map(float, xyz[i])),
            kind=sk.kind[i],
            leading_branch=sk.leading[i],
            radius=float(sk.radius[i]),
            n_points=int(n_points[i]),
        )
        for i in range(len(xyz))
    ]
    edges = [
        Edge(source=int(p), target=i, length=float(np.linalg.norm(xyz[i] - xyz[p])))
        for i, p in enumerate(sk.parent)
        if p >= 0
    ]
    lbs = [
        LeadingBranch(id=k, base_node=leading_base[k], n_points=int(leading_points.get(k, 0)))
        for k in sorted(leading_base)
    ]
    return TreeGraph(transform=transform.tolist(), root=0, nodes=nodes, edges=edges, leading_branches=lbs)


def reference_graph(skeleton: TreeGraph) -> TreeGraph:
    """Reduce a skeleton to root, forks and tips (nodes with two connections removed).

    Examples
    --------
    >>> from treeskel.schema import Node, Edge, TreeGraph
    >>> g = TreeGraph(root=0, nodes=[Node(id=i, xyz=(0, 0, i), kind="trunk") for i in range(3)],
    ...               edges=[Edge(source=0, target=1, length=1), Edge(source=1, target=2, length=1)])
    >>> [n.id for n in reference_graph(g).nodes]
    [0, 2]
    """
    parent = {e.target: e.source for e in skeleton.edges}
    children: dict[int, list[int]] = {}
    for e in skeleton.edges:
        children.setdefault(e.source, []).append(e.target)
    nodes = skeleton.node_index()

    def degree(i):
        return len(children.get(i, [])) + (0 if i == skeleton.root else 1)

    keep = {i for i in nodes if i == skeleton.root or degree(i) != 2}
    kept_parent: dict[int, int] = {}
    pts = {i: nodes[i].n_points for i in keep}
    for i in nodes:
        if i == skeleton.root:
            continue
        if i in keep:
            p = parent[i]
            while p not in keep:
                p = parent[p]
            kept_parent[i] = p
        else:
            # a collapsed node has one child: its points go to the kept node below it
            c = i
            while c not in keep:
                c = children[c][0]
            pts[c] += nodes[i].n_points

    def first_kept(i: int) -> int:
        # a leading branch's base node (where it leaves the trunk's bark) may be collapsed: its
        # first fork or tip stands for it in the reference
        while i not in keep:
            i = children[i][0]
        return i

    ref_nodes = [nodes[i].model_copy(update={"n_points": pts[i]}) for i in sorted(keep)]
    edges = [
        Edge(source=p, target=i, length=float(np.linalg.norm(np.subtract(nodes[i].xyz, nodes[p].xyz))))
        for i, p in sorted(kept_parent.items())
    ]
    return TreeGraph(
        transform=skeleton.transform,
        root=skeleton.root,
        nodes=ref_nodes,
        edges=edges,
        leading_branches=[
            lb.model_copy(update={"base_node": first_kept(lb.base_node)}) for lb in skeleton.leading_branches
        ],
    )


def segment_table(
    skeleton: TreeGraph, reference: TreeGraph, G: np.ndarray, node_order: list[int] | None = None,
    node_axis_kind: list[str] | None = None,
) -> list[dict]:  # fmt: skip
    """True geometry of every branch segment (reference edge: fork to fork or fork to tip).

    ``length`` follows the skeleton path; ``elevation_deg`` and ``azimuth_deg`` are of the chord in
    the levelled frame (azimuth counter-clockwise from the levelled +x axis); ``base_diameter`` is
    taken 5 cm past the first node after the start fork (for a branch: past where it leaves the
    parent's bark), ``tip_diameter`` at the end node. With the generator's per-node axis facts,
    ``order`` (0 trunk, 1 scaffolds and leader, 2 their laterals, ...; an axis keeps its order past
    its forks) and ``axis_kind`` (trunk, scaffold, lateral or the planted defect's kind).
    """
    nodes = skeleton.node_index()
    parent = {e.target: e.source for e in skeleton.edges}
    xyz = {i: _apply(G, np.asarray(n.xyz)[None])[0] for i, n in nodes.items()}
    out = []
    for e in reference.edges:
        path = [e.target]
        while path[-1] != e.source:
            path.append(parent[path[-1]])
        path = path[::-1]
        pts = np.array([xyz[i] for i in path])
        rad = np.array([nodes[i].radius or 0.0 for i in path])
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        chord = pts[-1] - pts[0]
        out.append({
            "source": e.source,
            "target": e.target,
            "kind": nodes[e.target].kind,
            "leading_branch": nodes[e.target].leading_branch,
            "length": float(s[-1]),
            "elevation_deg": float(np.degrees(np.arctan2(chord[2], np.hypot(chord[0], chord[1])))),
            "azimuth_deg": float(np.degrees(np.arctan2(chord[1], chord[0])) % 360),
            # the start fork's radius is the parent's: measure from the next node on
            "base_diameter": float(2 * np.interp(min(s[1] + 0.05, s[-1]), s[1:], rad[1:])),
            "tip_diameter": float(2 * rad[-1]),
            **({"order": node_order[e.target]} if node_order is not None else {}),
            **({"axis_kind": node_axis_kind[e.target]} if node_axis_kind is not None else {}),
        })  # fmt: skip
    return out


def trunk_diameter(trunk, height: float) -> float:
    """Diameter (twice the mean radius) of the trunk tube where its axis crosses ``height`` (local z)."""
    z = trunk.pts[:, 2]
    j = int(np.clip(np.searchsorted(z, height) - 1, 0, len(z) - 2))
    f = (height - z[j]) / max(z[j + 1] - z[j], 1e-9)
    return float(2 * (trunk.r_out[j] + (trunk.r_in[j + 1] - trunk.r_out[j]) * f))


# --- files ------------------------------------------------------------------------------------
def save_truth(tree, directory, *, compress: bool = False) -> Path:
    """Write ``labels.npy`` (or ``labels.npz`` when ``compress``), ``point_node``/``point_kind``,
    ``skeleton.json``, ``reference_graph.json`` and ``truth.json`` into ``directory``.

    Examples
    --------
    >>> import tempfile
    >>> from treeskel.synth import SynthParams, make_tree, load_truth
    >>> t = make_tree(SynthParams(seed=1, n_points=20_000))
    >>> d = save_truth(t, tempfile.mkdtemp())
    >>> bool((load_truth(d).labels == t.labels).all())
    True
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if compress:
        np.savez_compressed(
            d / "labels.npz", labels=tree.labels, point_node=tree.point_node, point_kind=tree.point_kind
        )
    else:
        np.save(d / "labels.npy", tree.labels)
        np.save(d / "point_node.npy", tree.point_node)
        np.save(d / "point_kind.npy", tree.point_kind)
    (d / "skeleton.json").write_text(tree.skeleton.model_dump_json())
    (d / "reference_graph.json").write_text(tree.reference.model_dump_json(indent=1))
    (d / "truth.json").write_text(json.dumps(tree.truth_dict(), indent=1))
    return d


@dataclass
class LoadedTruth:
    labels: np.ndarray
    skeleton: TreeGraph | None
    reference: TreeGraph
    info: dict
    point_node: np.ndarray | None = None
    point_kind: np.ndarray | None = None

    @property
    def params(self):
        """The generator's parameters (:class:`~treeskel.synth.SynthParams`), when ``truth.json`` has them."""
        from treeskel.synth.params import SynthParams

        return SynthParams.model_validate(self.info["params"]) if "params" in self.info else None

    @property
    def ground_transform(self) -> np.ndarray:
        return np.asarray(self.info["ground_transform"])

    @property
    def pruning_truth(self) -> list[dict]:
        return self.info.get("pruning", [])


def load_truth(directory) -> LoadedTruth:
    """Read what :func:`save_truth` wrote (``labels.npy`` or ``labels.npz``; skeleton optional)."""
    d = Path(directory)
    try:
        if (d / "labels.npz").exists():
            z = np.load(d / "labels.npz")
            labels, pn, pk = z["labels"], z.get("point_node"), z.get("point_kind")
        else:
            labels = np.load(d / "labels.npy")
            pn = np.load(d / "point_node.npy") if (d / "point_node.npy").exists() else None
            pk = np.load(d / "point_kind.npy") if (d / "point_kind.npy").exists() else None
        ref = TreeGraph.model_validate_json((d / "reference_graph.json").read_text())
        sk = (
            TreeGraph.model_validate_json((d / "skeleton.json").read_text()) if (d / "skeleton.json").exists() else None
        )
        info = json.loads((d / "truth.json").read_text()) if (d / "truth.json").exists() else {}
    except (OSError, ValueError, KeyError) as err:
        raise ReferenceFormatError(f"cannot read synthetic truth from {d}: {err}") from err
    return LoadedTruth(labels=labels, skeleton=sk, reference=ref, info=info, point_node=pn, point_kind=pk)
