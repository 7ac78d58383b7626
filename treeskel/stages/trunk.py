"""Stage 7: the trunk, as a stack of slices along the RANSAC cylinder.

The paper takes the points within 5 cm of the trunk cylinder, checks that they are connected, and
cuts them into slices whose height is half the cylinder diameter; each slice is a trunk node. Two
things are added here because a cylinder knows nothing about where the stem ends:

- Connectivity keeps only the connected part that contains the stem base, so a branch that dips
  into the tube higher up is not taken as trunk.
- The stem ends where the scaffolds leave it: going up slice by slice, the first slice where the
  major-branch points in a shell just outside the tube outnumber the trunk points in the tube
  (``crown_ratio``) is the crown base; nothing from there up is trunk. ``crown_ring_width=0``
  keeps the whole connected tube (the paper's behaviour).

Everything here works in the levelled frame (z up, ground at z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from treeskel.params import TrunkParams


@dataclass(frozen=True)
class Cylinder:
    """A trunk cylinder: a point on the axis, the unit axis direction (pointing up) and the radius, m."""

    point: np.ndarray
    axis: np.ndarray
    radius: float


@dataclass(frozen=True)
class Trunk:
    """The trunk found by :func:`find_trunk`.

    Attributes
    ----------
    slice_of_point : ndarray of shape (m,), int64
        Trunk slice of each subsample point, -1 for points that are not trunk.
    centres : ndarray of shape (t, 3)
        Slice centres (trunk nodes), bottom to top, levelled frame.
    radii : ndarray of shape (t,)
        Trunk radius at each slice (a circle fit where the slice is well covered, else the cylinder's).
    top : float
        Height along the axis (from the axis point) where the trunk ends.
    foot : ndarray of shape (3,)
        The stem foot: the axis at the lowest trunk point (the root of the graph).
    cylinder : Cylinder
        The cylinder the trunk was taken from.
    """

    slice_of_point: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    top: float
    foot: np.ndarray
    cylinder: Cylinder

    @property
    def mask(self) -> np.ndarray:
        return self.slice_of_point >= 0

    @property
    def n_slices(self) -> int:
        return len(self.centres)


def as_cylinder(value) -> Cylinder | None:
    """Accept a :class:`Cylinder`, any object with ``point``/``axis``/``radius`` or a 3-tuple."""
    if value is None:
        return None
    if isinstance(value, Cylinder):
        cyl = value
    elif all(hasattr(value, a) for a in ("point", "axis", "radius")):
        cyl = Cylinder(np.asarray(value.point, float), np.asarray(value.axis, float), float(value.radius))
    else:
        point, axis, radius = value
        cyl = Cylinder(np.asarray(point, float), np.asarray(axis, float), float(radius))
    axis = cyl.axis / np.linalg.norm(cyl.axis)
    if axis[2] < 0:
        axis = -axis
    return Cylinder(cyl.point.astype(float), axis, float(cyl.radius))


def voxel_components(xyz: np.ndarray, size: float, group: np.ndarray | None = None) -> np.ndarray:
    """Connected components of points, two points being connected when their voxels touch (26-neighbourhood).

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
    size : float
        Voxel edge; points closer than ``size`` are always connected, points further than
        ``2 * sqrt(3) * size`` never.
    group : ndarray of shape (n,), optional
        Only points of the same group are connected (used to split k-means clusters).

    Returns
    -------
    ndarray of shape (n,), int64
        Component id per point, numbered from 0.

    Examples
    --------
    >>> import numpy as np
    >>> voxel_components(np.array([[0, 0, 0], [0.01, 0, 0], [1, 0, 0]]), 0.02).tolist()
    [0, 0, 1]
    """
    n = len(xyz)
    if n == 0:
        return np.zeros(0, np.int64)
    ijk = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64) + 1
    dims = ijk.max(axis=0) + 2
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    if group is not None:
        key = key + np.asarray(group, np.int64) * int(dims.prod())
    ukey, vox_of_point = np.unique(key, return_inverse=True)
    rows, cols = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (dx, dy, dz) <= (0, 0, 0):
                    continue  # each unordered neighbour pair once
                nkey = ukey + (dx * dims[1] + dy) * dims[2] + dz
                pos = np.searchsorted(ukey, nkey)
                pos[pos == len(ukey)] = 0
                hit = ukey[pos] == nkey
                rows.append(np.nonzero(hit)[0])
                cols.append(pos[hit])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    adj = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(len(ukey), len(ukey)))
    _, comp = connected_components(adj, directed=False)
    return comp[vox_of_point].astype(np.int64)


def _circle_fit(uv: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Algebraic (Kasa) circle fit of 2-D points; None when degenerate."""
    if len(uv) < 10:
        return None
    a = np.column_stack([2 * uv, np.ones(len(uv))])
    b = (uv**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = sol[:2]
    r2 = sol[2] + centre @ centre
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return centre, float(np.sqrt(r2))


def _plane_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def _crown_base(t, uv, t0, height, n_slices, r, params: TrunkParams) -> int:
    """Last trunk slice: the one below the first slice where the stem has ended.

    The stem centre is tracked upwards by circle fits. A stem slice is a hollow ring; where the last
    scaffolds split the stem, their bark crosses the centre, so points appear in the core
    (``core_fraction`` of the slice's tube points within ``core_radius`` * r of the centre). Where
    branches leave sideways, the points in the shell outside the tube outnumber the tube's
    (``crown_ratio``). Either ends the stem.
    """
    outer = r + params.inlier_distance
    centre = np.zeros(2)
    slice_all = np.floor((t - t0) / height).astype(np.int64)
    order = np.argsort(slice_all, kind="stable")
    bounds = np.searchsorted(slice_all[order], np.arange(n_slices + 1))
    seen: list[int] = []
    for s in range(n_slices):
        sel = order[bounds[s] : bounds[s + 1]]
        dc = np.linalg.norm(uv[sel] - centre, axis=1)
        tube = dc <= outer
        n_tube = int(tube.sum())
        if s == 0 or n_tube == 0:
            continue  # the stem foot (root flare, ground clutter) never ends the trunk
        # A hole in the bark thins a slice: compare with a typical slice, not only with this one.
        typical = max(n_tube, float(np.median(seen))) if seen else n_tube
        core = int((dc < params.core_radius * r).sum())
        ring = int(((dc > outer) & (dc <= outer + params.crown_ring_width)).sum())
        if core > params.core_fraction * typical or ring > params.crown_ratio * n_tube:
            return s - 1
        seen.append(n_tube)
        fit = _circle_fit(uv[sel][tube & (dc > params.core_radius * r)])
        well_covered = n_tube >= 0.5 * typical
        if well_covered and fit is not None and np.linalg.norm(fit[0] - centre) < 0.3 * r and 0.5 * r < fit[1] < 1.5 * r:
            centre = fit[0]
    return n_slices - 1


def find_trunk(xyz: np.ndarray, major: np.ndarray, cylinder, params: TrunkParams = TrunkParams()) -> Trunk | None:
    """Trunk points and trunk nodes from the major-branch points and the trunk cylinder.

    Parameters
    ----------
    xyz : ndarray of shape (m, 3)
        Subsample coordinates, levelled frame.
    major : ndarray of shape (m,), bool
        Points that may be trunk (major-branch points not yet assigned).
    cylinder : Cylinder, (point, axis, radius) or None
    params : TrunkParams

    Returns
    -------
    Trunk or None
        None when there is no cylinder or no point near it.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, 2 * np.pi, 4000); z = rng.uniform(0, 1, 4000)
    >>> pts = np.column_stack([0.1 * np.cos(t), 0.1 * np.sin(t), z])
    >>> trunk = find_trunk(pts, np.ones(4000, bool), ((0, 0, 0), (0, 0, 1), 0.1))
    >>> trunk.n_slices
    10
    """
    cyl = as_cylinder(cylinder)
    m = len(xyz)
    if cyl is None or m == 0:
        return None
    idx = np.nonzero(major)[0]
    rel = xyz[idx] - cyl.point
    t = rel @ cyl.axis
    d = np.linalg.norm(rel - np.outer(t, cyl.axis), axis=1)
    r = cyl.radius
    in_tube = d <= r + params.inlier_distance
    cand = idx[in_tube]
    if len(cand) == 0:
        return None

    comp = voxel_components(xyz[cand], params.connect_gap)
    # The stem base is the bottom of the tube: keep the component with most points there.
    t_c = t[in_tube]
    low = t_c <= t_c.min() + max(4 * r, 0.2)
    base_comp = np.bincount(comp[low]).argmax()
    keep = comp == base_comp
    cand, t_c = cand[keep], t_c[keep]

    height = max(params.slice_factor * 2 * r, 1e-3)
    t0 = t_c.min()
    n_slices = int(np.floor((t_c.max() - t0) / height)) + 1
    slice_c = np.minimum(((t_c - t0) / height).astype(np.int64), n_slices - 1)
    n_in = np.bincount(slice_c, minlength=n_slices)

    u, v = _plane_basis(cyl.axis)
    uv = np.column_stack([(xyz[idx] - cyl.point) @ u, (xyz[idx] - cyl.point) @ v])
    last = n_slices - 1
    if params.crown_ring_width > 0:
        last = _crown_base(t, uv, t0, height, n_slices, r, params)
    last = max(last, 0)
    # Empty slices at the top (the tube's last points may be a few stray ones) are not trunk.
    nonempty = np.nonzero(n_in[: last + 1] > 0)[0]
    last = int(nonempty[-1])
    n_slices = last + 1

    inside = slice_c <= last
    slice_of_point = np.full(m, -1, np.int64)
    slice_of_point[cand[inside]] = slice_c[inside]

    centres = np.empty((n_slices, 3))
    radii = np.full(n_slices, r)
    for s in range(n_slices):
        mid = t0 + (s + 0.5) * height
        on_axis = cyl.point + mid * cyl.axis
        centres[s] = on_axis
        pts = xyz[cand[inside][slice_c[inside] == s]]
        fit = _circle_fit(np.column_stack([(pts - on_axis) @ u, (pts - on_axis) @ v]))
        # Trust a per-slice fit only when it agrees with the cylinder (partial coverage and
        # branch stubs make wild circles).
        if fit is not None and 0.5 * r <= fit[1] <= 1.5 * r and np.linalg.norm(fit[0]) <= 0.5 * r:
            centres[s] = on_axis + fit[0][0] * u + fit[0][1] * v
            radii[s] = fit[1]
    return Trunk(
        slice_of_point=slice_of_point, centres=centres, radii=radii, top=float(t0 + n_slices * height),
        foot=cyl.point + t0 * cyl.axis, cylinder=cyl,
    )


def junction_height(trunk: Trunk, base: np.ndarray, direction: np.ndarray) -> float:
    """Height along the trunk axis where a branch, followed back from its base along ``direction``, meets it.

    The closest approach of the branch line and the trunk axis; for a branch running almost along
    the trunk, the height of its base.

    Examples
    --------
    >>> import numpy as np
    >>> cyl = Cylinder(np.zeros(3), np.array([0, 0, 1.0]), 0.1)
    >>> tk = Trunk(np.zeros(0, int), np.zeros((1, 3)), np.ones(1), 2.0, np.zeros(3), cyl)
    >>> round(junction_height(tk, np.array([0.3, 0, 1.3]), np.array([1.0, 0, 1.0])), 3)
    1.0
    """
    cyl = trunk.cylinder
    d = direction / max(np.linalg.norm(direction), 1e-12)
    w = base - cyl.point
    b = float(d @ cyl.axis)
    if abs(b) > 0.95:
        return float(w @ cyl.axis)
    # Closest points of lines p + mu*a and base + lam*d: solve the 2x2 normal equations.
    mu = (w @ cyl.axis - b * (w @ d)) / (1 - b * b)
    return float(mu)
