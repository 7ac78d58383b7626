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


def _track_stem(t, uv, t0, height, n_slices, r, params: TrunkParams) -> tuple[np.ndarray, int]:
    """Follow the stem up slice by slice; returns the slice of each point (-1: not stem) and the last slice.

    The stem centre is tracked by circle fits, so a leaning or curved stem stays inside its tube.
    A stem slice is a hollow ring; where the last scaffolds split the stem their bark crosses the
    centre, so points appear in the core (``core_fraction`` of a typical slice within ``core_radius``
    * r of the centre). Where branches leave sideways, the points in the shell outside the tube
    outnumber the tube's (``crown_ratio``). Either ends the stem, but never below the middle of the
    band the cylinder was fitted to (t = 0): below it the stem is a stem by construction, and root
    flare or ground clutter at the foot must not end it. Two empty slices in a row end it too.
    """
    outer = r + params.inlier_distance
    centre = np.zeros(2)
    slice_all = np.floor((t - t0) / height).astype(np.int64)
    order = np.argsort(slice_all, kind="stable")
    bounds = np.searchsorted(slice_all[order], np.arange(n_slices + 1))
    member = np.full(len(t), -1, np.int64)
    seen: list[int] = []
    empty = 0
    last = -1
    for s in range(n_slices):
        sel = order[bounds[s] : bounds[s + 1]]
        dc = np.linalg.norm(uv[sel] - centre, axis=1)
        tube = dc <= outer
        n_tube = int(tube.sum())
        if n_tube == 0:
            empty += 1
            if empty >= 2 and last >= 0:
                break
            continue
        empty = 0
        # A hole in the bark thins a slice: compare with a typical slice, not only with this one.
        typical = max(n_tube, float(np.median(seen))) if seen else n_tube
        above_band = t0 + (s + 0.5) * height > 0
        if above_band and s > 0:
            core = int((dc < params.core_radius * r).sum())
            ring = int(((dc > outer) & (dc <= outer + params.crown_ring_width)).sum())
            # The shell is compared with at least half a typical slice too: where an occlusion hole
            # thins the tube, the first scaffold leaving beside it would otherwise end the stem
            # far below the crown base (everything above then becomes one leading branch).
            if core > params.core_fraction * typical or ring > params.crown_ratio * max(n_tube, 0.5 * typical):
                break
        member[sel[tube]] = s
        last = s
        seen.append(n_tube)
        fit = _circle_fit(uv[sel][tube & (dc > params.core_radius * r)])
        well_covered = n_tube >= 0.5 * typical
        if well_covered and fit is not None and np.linalg.norm(fit[0] - centre) < 0.3 * r and 0.5 * r < fit[1] < 1.5 * r:
            centre = fit[0]
    return member, last


def find_trunk(xyz: np.ndarray, major: np.ndarray, cylinder, params: TrunkParams | None = None) -> Trunk | None:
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
    params = params or TrunkParams()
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
    if not in_tube.any():
        return None
    height = max(params.slice_factor * 2 * r, 1e-3)
    u, v = _plane_basis(cyl.axis)
    uv = np.column_stack([rel @ u, rel @ v])

    # The stem foot: the bottom of the straight tube's part that holds the stem base.
    comp = voxel_components(xyz[idx[in_tube]], params.connect_gap)
    t_c = t[in_tube]
    low = t_c <= t_c.min() + max(4 * r, 0.2)
    base_comp = np.bincount(comp[low]).argmax()
    t0 = t_c[comp == base_comp].min()

    if params.crown_ring_width > 0:
        above = t >= t0
        n_max = int(np.floor((t[above].max() - t0) / height)) + 1
        member = np.full(len(t), -1, np.int64)
        member[above], _ = _track_stem(t[above], uv[above], t0, height, n_max, r, params)
    else:
        # The paper: every point within the inlier distance of the cylinder.
        member = np.where(in_tube & (t >= t0), np.floor((t - t0) / height).astype(np.int64), -1)
    cand_local = np.nonzero(member >= 0)[0]
    if len(cand_local) == 0:
        return None
    # Connectivity: keep the connected part holding the foot.
    comp = voxel_components(xyz[idx[cand_local]], params.connect_gap)
    foot_comp = np.bincount(comp[member[cand_local] == member[cand_local].min()]).argmax()
    cand_local = cand_local[comp == foot_comp]
    slice_c = member[cand_local]
    cand = idx[cand_local]
    n_slices = int(slice_c.max()) + 1

    slice_of_point = np.full(m, -1, np.int64)
    slice_of_point[cand] = slice_c
    centres = np.empty((n_slices, 3))
    radii = np.full(n_slices, r)
    for s in range(n_slices):
        mid = t0 + (s + 0.5) * height
        on_axis = cyl.point + mid * cyl.axis
        in_slice = slice_c == s
        if not in_slice.any():
            centres[s] = on_axis if s == 0 else centres[s - 1] + height * cyl.axis
            continue
        pts_uv = uv[cand_local[in_slice]]
        centre_uv = pts_uv.mean(axis=0)
        fit = _circle_fit(pts_uv)
        # Trust a per-slice fit only when it is a plausible stem circle near the slice's points
        # (partial coverage and branch stubs make wild circles).
        if fit is not None and 0.5 * r <= fit[1] <= 1.5 * r and np.linalg.norm(fit[0] - centre_uv) <= r:
            centre_uv = fit[0]
            radii[s] = fit[1]
        centres[s] = on_axis + centre_uv[0] * u + centre_uv[1] * v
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
