"""Label colours shared by the PNG preview and the GLB export, so both pictures agree."""

from __future__ import annotations

import numpy as np

from treeskel import labels as L

# Fixed colours for the fixed codes; leading branches cycle through a qualitative palette
# (matplotlib's tab10 minus its brown/grey, which would read as trunk/noise).
_FIXED = {
    L.GROUND: (0.62, 0.55, 0.42),
    L.NOISE: (0.80, 0.80, 0.80),
    L.TRUNK: (0.40, 0.24, 0.12),
    L.MINOR: (0.62, 0.80, 0.52),
    L.UNASSIGNED: (0.95, 0.10, 0.75),
}
_PALETTE = np.array(
    [
        (0.12, 0.47, 0.71),
        (1.00, 0.50, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.40, 0.74),
        (0.09, 0.75, 0.81),
        (0.74, 0.74, 0.13),
        (0.00, 0.20, 0.45),
        (0.55, 0.00, 0.30),
    ]
)


def label_colours(codes: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] per label code, shape (n, 3) float32.

    Examples
    --------
    >>> label_colours(np.array([2, 11])).shape
    (2, 3)
    """
    codes = np.asarray(codes).astype(np.int64)
    out = np.empty((len(codes), 3), dtype=np.float32)
    out[:] = (0.5, 0.5, 0.5)
    for code, rgb in _FIXED.items():
        out[codes == code] = rgb
    k = codes >= L.LEADING_BASE
    out[k] = _PALETTE[(codes[k] - L.LEADING_BASE - 1) % len(_PALETTE)]
    return out
