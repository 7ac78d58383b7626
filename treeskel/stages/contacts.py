"""Stage 9b: a branch reached from both ends through a contact is hung back from its own base.

Dijkstra from the trunk reaches every node by its shortest path. A branch whose bark passes
another branch within the gap limit (a crossing or rubbing branch, the very thing a pruner looks
for) is then reached from both ends: from its base, and through the contact. The shortest paths
split it in the middle into two pieces whose tips face each other head-on, and the outer piece
hangs from the branch it touches, pointing back toward its own base. Its cut would land at the
contact, a metre from where the branch grows.

Two leaf chains whose tips lie within ``max_tip_gap`` of each other, their last 10 cm pointing at
each other within ``max_deviation_deg`` and each tip within 4 cm of the line the other heads along,
are such a split branch. Which of the two hangs at the contact: a branch that passes another goes on
beyond it, so at the contact a branch leaves the same place in the opposite direction (the part of
the crossing branch on the far side); at a fork no branch leaves straight backward (the parent's own
continuation aside: an inward branch leaves its scaffold backward against it). The piece with such
an opposite branch at its junction (cosine of at least ``min_opposite_cos``) while the other piece
has none is turned round and hung from the other piece's tip, and the branch going on beyond the
contact (the one leaving straight backward the most, when it is no bigger than the two pieces
together) from the branch's new end there: the branch is one again, from its base. A pair where
both or neither have one is left as it is. Tips whose points do not touch (a hole in the bark
between them) count only when that part beyond the contact is found: two tips a hole's width apart
that both head for the crown's centre are two branches. Where that reading, with the parent's continuation left out, rejoins nothing (neither
or both junctions look like a contact, or across a hole the part beyond is not found), the pair is
read once more with it counted: when a branch's tip touches another at a shallow angle, the touched
branch's part beyond the contact is the child best aligned with the way the touching branch
arrives, and only counting it finds the contact or its part beyond.

A crossing branch whose base part the shortest paths reached through the contact, all of it, has no
tip at its base to face: its far end there touches its parent's bark, or ends at a hole in the
cloud before it. Such a branch hangs at the contact from a junction where its part beyond leaves
straight backward (at least ``min_opposite_cos``, at least ``BASE_MIN_BEYOND`` nodes, no bigger
than the branch). When one of its ends, at least ``BASE_MIN_REACH`` from the contact, is linked to
another branch or heads for one within ``max_tip_gap`` (across a hole), and that branch lies at
least ``BASE_MIN_PATH`` and ``BASE_PATH_RATIO`` times as far along the tree as in space, its path
to that end is turned round, the end hung from that branch, and the part beyond from the branch's
node at the contact. Nodes within ``BASE_MIN_REACH`` of the tip of a branch running at least that
far from its last fork do not count: an end facing a branch's end is the first reading's to judge
(a shorter stub, as of the crossing branch's own base, does count). The child that carries the
junction's own branch on is never such a branch, and a branch turned so is not read again.

Examples
--------
A branch 0-1-2-3 from trunk node 0 passes a branch 4-5-9 and was reached through it: its outer
part 7-8 hangs from 5 pointing back toward 3, and its part beyond, 6, hangs from 5 too. Afterwards
8 hangs from 3, 7 from 8 and 6 from 7:

>>> import numpy as np
>>> centres = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0],       # trunk, branch
...                     [0.55, -0.3, 0], [0.55, 0, 0], [0.8, 0, 0],              # other branch, beyond
...                     [0.45, 0, 0], [0.33, 0, 0], [0.55, 0.3, 0]], float)      # outer part, other's end
>>> parent = np.array([-1, 0, 1, 2, 0, 4, 5, 5, 7, 5])
>>> new, n = rejoin_contacts(parent, np.ones(10, bool), 1, centres, max_tip_gap=0.15,
...                          max_deviation_deg=45, min_opposite_cos=0.8)
>>> n, new.tolist()
(1, [-1, 0, 1, 2, 0, 4, 7, 8, 3, 5])

A branch 9-13 growing from a branch 5-8-17 crosses the branch 1-4 at node 2 and was reached
through it, its part beyond, 14-16, hanging from 2 as well; its end 13 stops at a hole 10 cm short
of node 8. Afterwards 13 hangs from 8, the path back to 9 is turned round, and 14 hangs from 9:

>>> centres = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0], [0.4, 0, 0],   # trunk, crossed
...                     [-0.1, 0.2, 0], [0, 0.4, 0], [0.1, 0.6, 0], [0.2, 0.65, 0],       # the parent
...                     [0.2, 0.1, 0], [0.2, 0.2, 0], [0.2, 0.3, 0], [0.2, 0.4, 0], [0.2, 0.55, 0],
...                     [0.2, -0.1, 0], [0.2, -0.2, 0], [0.2, -0.3, 0], [0.5, 0.8, 0]], float)
>>> parent = np.array([-1, 0, 1, 2, 3, 0, 5, 6, 7, 2, 9, 10, 11, 12, 2, 14, 15, 8])
>>> new, n = rejoin_contacts(parent, np.ones(18, bool), 1, centres, max_tip_gap=0.15,
...                          max_deviation_deg=45, min_opposite_cos=0.8)
>>> n, new[9:17].tolist()
(1, [10, 11, 12, 13, 8, 9, 14, 15])
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.stages.leading import children_lists, depth_order

#: Length of a tip's last stretch whose direction is its heading, m.
TIP_SPAN = 0.1
#: How far out a piece's and an opposite branch's directions are taken from their junction, m.
LEAVE_SPAN = 0.3
#: Junctions of an opposite branch within this of the piece's junction count (forks of the
#: level-set graph near a contact spread over a few cm of the touched branch), m.
OPPOSITE_REACH = 0.12
#: Each tip must lie this close to the line the other heads along, m (about a branch diameter).
FACING_OFFSET = 0.04
#: An opposite branch must run at least this far to have a direction, m.
MIN_OPPOSITE_LENGTH = 0.08
#: A branch hung at a contact is hung from its own base only from an end at least this far from
#: the contact (shorter pieces there are as often stubs of the touched branch's fork), m ...
BASE_MIN_REACH = 0.3
#: ... when its part beyond the contact has at least this many nodes (one or two are a knob) ...
BASE_MIN_BEYOND = 3
#: ... and the branch that end touches lies at least this far along the tree, m, and this many times
#: as far along it as in space (the crossing rule's test of a branch far along the tree) ...
BASE_MIN_PATH = 0.5
BASE_PATH_RATIO = 3.0
#: ... or, across a hole, that branch lies ahead of the end within this cosine of its heading.
BASE_AHEAD_COS = 0.7


def _arrival(v: int, parent, centres, min_length: float) -> np.ndarray | None:
    """Unit direction in which the tree arrives at node ``v`` over its last ``TIP_SPAN`` of path;
    None when the straight line over it is shorter than ``min_length``."""
    k, acc = v, 0.0
    while parent[k] >= 0 and acc < TIP_SPAN:
        acc += float(np.linalg.norm(centres[k] - centres[parent[k]]))
        k = int(parent[k])
    d = centres[v] - centres[k]
    n = float(np.linalg.norm(d))
    return d / n if n >= min_length and n > 0 else None


def _heading(v: int, parent, centres) -> np.ndarray | None:
    """A leaf's heading: its arrival over at least half of ``TIP_SPAN`` (shorter chains have none)."""
    return _arrival(v, parent, centres, TIP_SPAN / 2)


def _piece(v: int, parent, kids, n_trunk: int) -> tuple[list[int], int]:
    """The chain from leaf ``v`` up to its junction (tip first) and the junction node."""
    chain = [v]
    while parent[chain[-1]] >= n_trunk and len(kids[parent[chain[-1]]]) == 1:
        chain.append(int(parent[chain[-1]]))
    return chain, int(parent[chain[-1]])


def _outward(start: int, junction: int, kids, centres, weight) -> np.ndarray | None:
    """Direction from ``junction`` to the node ``LEAVE_SPAN`` down the heaviest path from ``start``."""
    k = start
    while np.linalg.norm(centres[k] - centres[junction]) < LEAVE_SPAN and kids[k]:
        k = max(kids[k], key=lambda c: (weight[c], -c))
    d = centres[k] - centres[junction]
    n = float(np.linalg.norm(d))
    return d / n if n >= MIN_OPPOSITE_LENGTH else None


def _subtree_size(parent: np.ndarray, reached: np.ndarray) -> np.ndarray:
    """Reached nodes in each node's subtree, itself included."""
    size = reached.astype(np.int64)
    for v in depth_order(parent, reached)[::-1]:
        if parent[v] >= 0:
            size[parent[v]] += size[v]
    return size


def _carrier(j: int, parent, kids, centres, weight, dirs: dict | None = None) -> int:
    """The child of ``j`` best aligned with the way the tree arrives there (-1: none); ``dirs``, the
    children's :func:`_outward` directions, when the caller has them."""
    incoming = _arrival(j, parent, centres, 1e-9)
    if incoming is None:
        return -1
    if dirs is None:
        dirs = {w: _outward(w, j, kids, centres, weight) for w in kids[j]}
    return max((w for w in kids[j] if dirs[w] is not None), key=lambda w: (float(dirs[w] @ incoming), -w), default=-1)


def _opposite(chain: list[int], junction: int, parent, kids, centres, weight, tree: cKDTree,
              n_trunk: int, max_weight: int, min_cos: float, skip_carrier: bool = True) -> tuple[float, int]:
    """Largest cosine between the piece's outward direction and the reverse of another branch leaving a
    fork within ``OPPOSITE_REACH`` of its junction; and the crossing branch's part beyond the contact
    (-1: none): the branch leaving straight backward the most, not counting the way the piece hangs
    from the tree, when it leaves at a cosine of at least ``min_cos`` and has at most ``max_weight``
    nodes (the end of the branch; when the straightest is a limb bigger than all of it, a lighter one
    less straight is not the crossing branch's end either). With ``skip_carrier`` the child that
    carries the fork's parent on (the best aligned with the way the tree arrives there) does not count."""
    own = _outward(chain[-1], junction, kids, centres, weight)
    if own is None:
        return 0.0, -1
    mine = set(chain)
    best, best_on, best_w = 0.0, 0.0, -1
    for j in sorted(tree.query_ball_point(centres[junction], OPPOSITE_REACH)):
        if len(kids[j]) < 2 or j < n_trunk:
            continue  # scaffolds leave the trunk on opposite sides as a rule
        # The child that carries the parent on is not a branch leaving it: an inward branch leaves
        # its scaffold backward against the scaffold's own continuation.
        dirs = {w: _outward(w, j, kids, centres, weight) for w in kids[j]}
        carries = _carrier(j, parent, kids, centres, weight, dirs) if skip_carrier else -1
        for w in kids[j]:
            if w in mine or w < n_trunk or w == carries or dirs[w] is None:
                continue
            cos = float(-(dirs[w] @ own))
            best = max(best, cos)
            if cos > best_on and not _is_ancestor(w, junction, parent):
                best_on, best_w = cos, w
    light = best_w >= 0 and weight[best_w] <= max_weight
    return best, best_w if light and best_on >= min_cos else -1


def _is_ancestor(a: int, v: int, parent) -> bool:
    while v >= 0:
        if v == a:
            return True
        v = int(parent[v])
    return False


def _which_turns(first, second, touching: bool, used: set[int], parent, kids, centres, weight, nodes,
                 n_trunk: int, size: int, min_cos: float, skip_carrier: bool):
    """(kept tip, piece to turn, its tip, part beyond or -1) for a pair of facing pieces, or None.

    Exactly one junction must have a branch leaving straight backward. Read first with the parent's
    continuation left out (an inward branch leaves its scaffold backward against it); the caller
    reads again with it counted where that gives None (module docstring).
    """
    (piece_a, ja, a), (piece_c, jc, c) = first, second
    opp_a, beyond_a = _opposite(piece_a, ja, parent, kids, centres, weight, nodes, n_trunk, size, min_cos,
                                skip_carrier)
    opp_c, beyond_c = _opposite(piece_c, jc, parent, kids, centres, weight, nodes, n_trunk, size, min_cos,
                                skip_carrier)
    if (opp_a >= min_cos) == (opp_c >= min_cos):
        return None  # both or neither look like a contact: no telling which end the branch grows from
    if opp_c >= min_cos:
        keep, turn, tip, turned_j, beyond = a, piece_c, c, jc, beyond_c
    else:
        keep, turn, tip, turned_j, beyond = c, piece_a, a, ja, beyond_a
    if turned_j < n_trunk or _is_ancestor(turn[-1], keep, parent) or beyond in used:
        return None  # a piece hanging from the trunk is reached from its base
    if not touching and beyond < 0:
        # Across a hole, two tips heading at each other may be two branches (say, both making for
        # the crown's centre): only the part beyond the contact, found, tells it is one.
        return None
    return keep, turn, tip, beyond


def _hang(v: int, new_parent: int, parent, kids) -> None:
    """Node ``v`` (with its subtree) moved to hang from ``new_parent``; in place."""
    kids[int(parent[v])].remove(v)
    parent[v] = new_parent
    kids[new_parent].append(v)


def _turn_round(path: list[int], new_parent: int, parent, kids) -> None:
    """Reverse a chain (``path``: its far end first, the node hanging from the tree last): the far end
    hangs from ``new_parent``, each node from the one that was its child; in place."""
    kids[int(parent[path[-1]])].remove(path[-1])
    for up, down in zip(path[1:], path[:-1], strict=False):
        kids[up].remove(down)
        kids[down].append(up)
        parent[up] = down
    parent[path[0]] = new_parent
    kids[new_parent].append(path[0])


def _ancestors(v: int, parent, centres) -> dict[int, float]:
    """Node ``v`` and every ancestor of it, with the path length to it from ``v``."""
    out, acc = {v: 0.0}, 0.0
    while parent[v] >= 0:
        acc += float(np.linalg.norm(centres[v] - centres[parent[v]]))
        v = int(parent[v])
        out[v] = acc
    return out


def _tree_distance(a: int, up_b: dict[int, float], parent, centres) -> float:
    """Path length along the tree from ``a`` to the node whose ancestors are ``up_b``."""
    acc = 0.0
    while a not in up_b:
        if parent[a] < 0:
            return np.inf
        acc += float(np.linalg.norm(centres[a] - centres[parent[a]]))
        a = int(parent[a])
    return acc + up_b[a]


def _subtree(c: int, kids) -> list[int]:
    out, stack = [], [c]
    while stack:
        v = stack.pop()
        out.append(v)
        stack.extend(kids[v])
    return out


def _run_from_fork(u: int, parent, kids, centres) -> float:
    """Path length from the nearest fork (or root) above ``u`` down to ``u``."""
    acc = 0.0
    while parent[u] >= 0 and len(kids[parent[u]]) < 2:
        acc += float(np.linalg.norm(centres[u] - centres[parent[u]]))
        u = int(parent[u])
    return acc + (float(np.linalg.norm(centres[u] - centres[parent[u]])) if parent[u] >= 0 else 0.0)


def _own_base(c: int, sub: set[int], beyond_part: set[int], parent, kids, centres, reached, height, neighbours,
              nodes: cKDTree, max_gap: float) -> tuple[int, int] | None:
    """(end, node it touches) of the branch from ``c`` hung at a contact, or None (module docstring)."""
    best = None
    for v in sorted(v for v in sub if not kids[v]):
        up = _ancestors(v, parent, centres)
        reach = up[c] - up[v]
        if reach < BASE_MIN_REACH:
            continue
        touching = set(neighbours.get(v, ()))
        heading = _heading(v, parent, centres)
        if heading is not None:
            for u in nodes.query_ball_point(centres[v], max_gap):
                step = centres[u] - centres[v]
                if float(step @ heading) >= BASE_AHEAD_COS * float(np.linalg.norm(step)):
                    touching.add(int(u))
        for u in sorted(touching):
            if u in sub or u in beyond_part or not reached[u]:
                continue
            if height[u] < BASE_MIN_REACH and _run_from_fork(u, parent, kids, centres) + height[u] >= BASE_MIN_REACH:
                continue  # the end of a branch facing this one is the first reading's to judge
            gap = float(np.linalg.norm(centres[u] - centres[v]))
            path = _tree_distance(u, up, parent, centres)
            if path >= BASE_MIN_PATH and path >= BASE_PATH_RATIO * gap:
                key = (reach, -gap, -v, -u)
                if best is None or key > best[0]:
                    best = (key, v, u)
    return None if best is None else (best[1], best[2])


def _hang_from_own_base(parent, reached, kids, n_trunk: int, centres, neighbours, nodes: cKDTree,
                        max_gap: float, min_cos: float) -> int:
    """Branches reached only through a contact, hung from their own base (module docstring); in place."""
    weight = _subtree_size(parent, reached)
    height = np.zeros(len(parent))  # longest path down from each node
    for v in depth_order(parent, reached)[::-1]:
        if parent[v] >= 0:
            height[parent[v]] = max(height[parent[v]], height[v] + float(np.linalg.norm(centres[v] - centres[parent[v]])))
    used: set[int] = set()
    n = 0
    for j in range(n_trunk, len(parent)):
        if not reached[j] or len(kids[j]) < 2 or j in used:
            continue
        carrier = _carrier(j, parent, kids, centres, weight)
        for c in sorted(kids[j]):
            if c == carrier or c in used or j in used or parent[c] != j:
                continue
            beyond = -1
            for skip_carrier in (True, False):
                _, beyond = _opposite([c], j, parent, kids, centres, weight, nodes, n_trunk, int(weight[c]), min_cos,
                                      skip_carrier)
                if beyond >= 0:
                    break
            if beyond < 0 or weight[beyond] < BASE_MIN_BEYOND or beyond in used:
                continue
            sub = set(_subtree(c, kids))
            if sub & used or beyond in sub:
                continue
            found = _own_base(c, sub, set(_subtree(beyond, kids)), parent, kids, centres, reached, height, neighbours,
                              nodes, max_gap)
            if found is None:
                continue
            end, base = found
            path = [end]
            while path[-1] != c:
                path.append(int(parent[path[-1]]))
            _turn_round(path, base, parent, kids)
            _hang(beyond, c, parent, kids)
            used |= sub | set(_subtree(base, kids)) | {j}
            n += 1
    return n


def rejoin_contacts(
    parent: np.ndarray,
    reached: np.ndarray,
    n_trunk: int,
    centres: np.ndarray,
    linked: tuple[np.ndarray, np.ndarray] | None = None,
    *,
    max_tip_gap: float,
    max_deviation_deg: float,
    min_opposite_cos: float,
) -> tuple[np.ndarray, int]:
    """Parents with every branch split at a contact hung back from its base (module docstring).

    Parameters
    ----------
    parent, reached : ndarray of shape (n,)
        The node tree (trunk nodes are ``0 .. n_trunk-1``).
    n_trunk : int
    centres : ndarray of shape (n, 3)
    linked : (ndarray, ndarray), optional
        Node pairs whose points lie within the graph's gap limit (:attr:`NodeTree.adjacency`). Two
        tips not linked so (a hole in the bark between them) are one branch only when the part of it
        beyond the contact is found too: two tips a hole's width apart that both head for the crown's
        centre are two branches. Without it, every pair counts as not linked.
    max_tip_gap : float
        Tips further apart (between their nodes) are not one branch, m (0: the stage does nothing).
    max_deviation_deg : float
        Largest angle between one tip's heading and the reverse of the other's, deg.
    min_opposite_cos : float
        Cosine from which a branch leaving a junction counts as leaving it straight backward.

    Returns
    -------
    parent : ndarray of shape (n,)
        A new array; the input is not changed.
    n_rejoined : int
        How many branches were hung back.
    """
    parent = parent.copy()
    if max_tip_gap <= 0:
        return parent, 0
    kids = children_lists(parent, reached)
    nodes = cKDTree(centres)
    neighbours: dict[int, list[int]] = {}  # clusters linked in the cloud, both ways
    if linked is not None:
        for x, y in zip(np.asarray(linked[0]).tolist(), np.asarray(linked[1]).tolist(), strict=True):
            neighbours.setdefault(x, []).append(y)
            neighbours.setdefault(y, []).append(x)
    n = _rejoin_facing(parent, reached, kids, n_trunk, centres, neighbours, nodes, max_tip_gap,
                       np.cos(np.radians(max_deviation_deg)), min_opposite_cos)
    n += _hang_from_own_base(parent, reached, kids, n_trunk, centres, neighbours, nodes, max_tip_gap, min_opposite_cos)
    return parent, n


def _rejoin_facing(parent, reached, kids, n_trunk: int, centres, neighbours, nodes: cKDTree, max_tip_gap: float,
                   cos_dev: float, min_opposite_cos: float) -> int:
    """Split branches whose two pieces' tips face each other, hung back from their base; in place."""
    leaves = [v for v in range(n_trunk, len(parent)) if reached[v] and parent[v] >= 0 and not kids[v]]
    heading = {v: _heading(v, parent, centres) for v in leaves}
    leaves = [v for v in leaves if heading[v] is not None]
    if len(leaves) < 2:
        return 0
    tips = cKDTree(centres[leaves])
    pairs = []
    for i, j in sorted(tips.query_pairs(max_tip_gap)):
        a, c = leaves[i], leaves[j]
        gap = centres[c] - centres[a]
        # facing each other: each tip lies near the line the other one heads along
        offset = max(float(np.linalg.norm(np.cross(gap, heading[a]))), float(np.linalg.norm(np.cross(gap, heading[c]))))
        if float(-(heading[a] @ heading[c])) >= cos_dev and offset <= FACING_OFFSET:
            pairs.append((float(np.linalg.norm(centres[a] - centres[c])), a, c, c in neighbours.get(a, ())))
    if not pairs:
        return 0
    weight = _subtree_size(parent, reached)
    used: set[int] = set()  # nodes a rejoin has placed: later pairs leave them be
    n = 0
    for _, a, c, touching in sorted(pairs):
        piece_a, ja = _piece(a, parent, kids, n_trunk)
        piece_c, jc = _piece(c, parent, kids, n_trunk)
        if used & (set(piece_a) | set(piece_c)) or set(piece_a) & set(piece_c):
            continue
        size = len(piece_a) + len(piece_c)
        choice = None
        for skip_carrier in (True, False):
            choice = _which_turns((piece_a, ja, a), (piece_c, jc, c), touching, used, parent, kids, centres, weight,
                                  nodes, n_trunk, size, min_opposite_cos, skip_carrier)
            if choice is not None:
                break
        if choice is None:
            continue
        keep, turn, tip, beyond = choice
        _turn_round(turn, keep, parent, kids)
        # The branch leaving the contact straight on is the crossing branch's part beyond what it
        # touches: it hangs from the branch's new end there.
        end = turn[-1]
        if beyond >= 0 and not _is_ancestor(beyond, end, parent):
            _hang(beyond, end, parent, kids)
        used.update(turn)
        used.update((keep, beyond) if beyond >= 0 else (keep,))
        n += 1
    return n
