"""The one in-memory point cloud type.

Coordinates are float64 in metres: clouds at UTM offsets (x around 5e5, y around 5e6) keep their
millimetres. Point order is the input's order and is never changed: every label array that
treeskel produces refers to this order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from treeskel.errors import TreeskelError


@dataclass(frozen=True)
class SourceInfo:
    """Where a cloud came from.

    Attributes
    ----------
    format : str
        ``"ply"``, ``"las"``, ``"laz"``, ``"xyz"`` or ``"memory"``.
    path : str or None
        The file it was read from.
    units : str
        The unit the file was written in (``"mm"``, ``"cm"`` or ``"m"``); the reader has already
        scaled ``Cloud.xyz`` to metres.
    header : dict
        Format facts worth showing a user: PLY encoding, LAS version and point format, scales,
        offsets, CRS presence, the original field names.
    """

    format: str = "memory"
    path: str | None = None
    units: str = "m"
    header: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Cloud:
    """A point cloud: xyz plus optional colour, intensity and extra per-point fields.

    Attributes
    ----------
    xyz : ndarray of shape (n, 3), float64
        Coordinates in metres, in input order.
    rgb : ndarray of shape (n, 3), uint8, or None
        Colour scaled to 0-255 whatever the file's integer width was.
    intensity : ndarray of shape (n,), float32, or None
    extra : dict of str to ndarray of shape (n,)
        Any other per-point property the file carried (kept, not interpreted), e.g. ``label``.
    source : SourceInfo

    Examples
    --------
    >>> import numpy as np
    >>> c = Cloud(np.zeros((3, 3)))
    >>> len(c)
    3
    """

    xyz: np.ndarray
    rgb: np.ndarray | None = None
    intensity: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    source: SourceInfo = field(default_factory=SourceInfo)

    def __post_init__(self) -> None:
        xyz = np.asarray(self.xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise TreeskelError(f"xyz must have shape (n, 3), got {xyz.shape}")
        if xyz.dtype != np.float64:
            xyz = xyz.astype(np.float64)
        object.__setattr__(self, "xyz", xyz)
        n = len(xyz)
        if self.rgb is not None:
            rgb = np.asarray(self.rgb)
            if rgb.shape != (n, 3):
                raise TreeskelError(f"rgb must have shape ({n}, 3), got {rgb.shape}")
            if rgb.dtype != np.uint8:
                raise TreeskelError(f"rgb must be uint8 (0-255), got {rgb.dtype}")
        if self.intensity is not None and np.shape(self.intensity) != (n,):
            raise TreeskelError(f"intensity must have shape ({n},), got {np.shape(self.intensity)}")
        for key, values in self.extra.items():
            if np.shape(values) != (n,):
                raise TreeskelError(f"extra field {key!r} must have shape ({n},), got {np.shape(values)}")

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def has_colour(self) -> bool:
        return self.rgb is not None

    def subset(self, index: np.ndarray) -> Cloud:
        """A new cloud with the points selected by ``index`` (boolean mask or integer indices)."""
        return Cloud(
            xyz=self.xyz[index],
            rgb=None if self.rgb is None else self.rgb[index],
            intensity=None if self.intensity is None else self.intensity[index],
            extra={k: v[index] for k, v in self.extra.items()},
            source=self.source,
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Minimum and maximum corner, each of shape (3,)."""
        return self.xyz.min(axis=0), self.xyz.max(axis=0)
