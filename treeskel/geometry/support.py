"""How many points carry a piece of skeleton for its size: points per metre of axis and per metre of diameter.

A branch the scan saw carries about as many points for its size as the rest of the tree; a few
clusters strung across a gap (stray twigs or fringe, a bridged hole) carry a small share. The node
finishing (sparse side spurs folded) and the pruning guards (laterals not judged) both measure it
this way, so they agree on what "typical" means.

Examples
--------
>>> import numpy as np
>>> points, edge, radius = np.array([0, 20, 20, 4]), np.array([0, 0.1, 0.1, 0.1]), np.full(4, 0.01)
>>> support(points, edge, [1, 2], 0.02)   # 40 points over 0.2 m of a 2 cm branch
10000.0
>>> typical_support([[1, 2], [3]], points, edge, radius, min_length=0.1)
6000.0
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np


def support(points: np.ndarray, edge: np.ndarray, nodes: Sequence[int], diameter: float) -> float:
    """Points on ``nodes`` per metre of the edges into them and per metre of ``diameter``; 0 when
    either is not positive."""
    length = float(edge[nodes].sum())
    if length <= 0 or diameter <= 0:
        return 0.0
    return float(points[nodes].sum() / length / diameter)


def typical_support(
    chains: Iterable[Sequence[int]], points: np.ndarray, edge: np.ndarray, radius: np.ndarray, min_length: float = 0.2
) -> float:
    """Median support of the ``chains`` at least ``min_length`` long, each at twice its median node
    radius; chains without support are left out, and 0 when none has any (no point counts)."""
    values = []
    for chain in chains:
        if len(chain) and edge[chain].sum() >= min_length:
            values.append(support(points, edge, chain, 2 * float(np.median(radius[chain]))))
    values = [v for v in values if v > 0]
    return float(np.median(values)) if values else 0.0
