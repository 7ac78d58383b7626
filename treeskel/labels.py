"""Per-point label codes, shared by the pipeline output, the synthetic truth and the evaluator.

The same codes are used in ``labels.npy``, in the ``label`` field of exported PLY/LAS files and in
user-supplied training clouds.

=====  ====================================================================
code   meaning
=====  ====================================================================
0      ground
1      noise (sky-coloured fringe, outliers, disconnected bits)
2      trunk
3      minor branch (thin shoots, twigs: not part of the skeleton)
4      unassigned (a major-branch point the graph could not attach)
10+k   leading branch k (k >= 1), the subtree attached to the trunk at base k
=====  ====================================================================
"""

import numpy as np

GROUND = 0
NOISE = 1
TRUNK = 2
MINOR = 3
UNASSIGNED = 4
LEADING_BASE = 10

DTYPE = np.int32

NAMES = {GROUND: "ground", NOISE: "noise", TRUNK: "trunk", MINOR: "minor_branch", UNASSIGNED: "unassigned"}


def leading(k: int) -> int:
    """Label code of leading branch ``k`` (k >= 1)."""
    if k < 1:
        raise ValueError(f"leading branch ids start at 1, got {k}")
    return LEADING_BASE + k


def leading_id(codes: np.ndarray) -> np.ndarray:
    """Leading-branch id per code: k for codes 10+k, 0 for every other code."""
    codes = np.asarray(codes)
    return np.where(codes >= LEADING_BASE, codes - LEADING_BASE, 0)


def is_major(codes: np.ndarray) -> np.ndarray:
    """True where a code is part of the woody skeleton: trunk, leading branches or unassigned."""
    codes = np.asarray(codes)
    return (codes == TRUNK) | (codes == UNASSIGNED) | (codes >= LEADING_BASE)


def is_tree(codes: np.ndarray) -> np.ndarray:
    """True where a code belongs to the tree (anything but ground and noise)."""
    codes = np.asarray(codes)
    return (codes != GROUND) & (codes != NOISE)


def name(code: int) -> str:
    """Readable name of a code, e.g. ``leading_branch_3``."""
    if code >= LEADING_BASE:
        return f"leading_branch_{code - LEADING_BASE}"
    return NAMES.get(int(code), f"unknown_{int(code)}")
