"""Stage 2: ground plane by RANSAC and the levelling transform (z up, ground at z = 0).

Only the lowest part of the cloud may vote: the cloud's footprint is cut into square columns
(``GroundParams.column_size``) and a point is a candidate when it lies within ``candidate_band`` of
its column's lowest point, so a wall of crown can never out-vote the ground. Plane hypotheses are
drawn in vectorised batches from a fixed seed, those tilted more than ``max_tilt_deg`` are dropped,
the best is refined by least squares on its inliers. The plane is accepted as ground when

- its inliers cover at least ``min_coverage`` of the occupied columns (the ground is a wide surface,
  not the underside of one branch), and
- at most ``max_below_fraction`` of the cloud lies more than ``2 * ransac_distance`` below it
  (the tree stands on the ground, not under it).

Otherwise (e.g. a TLS cloud cut at the stem base) the frame is levelled on the cloud's lowest
points: z stays the input's up, z = 0 at the ``fallback_percentile`` of heights, and a warning says so.

The levelled frame keeps its x/y axes close to the input's and is centred on the cloud's median
x/y, which keeps coordinates small even for clouds at map offsets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from treeskel.params import GroundParams


@dataclass(frozen=True)
class GroundPlane:
    """Result of :func:`fit_ground`.

    Attributes
    ----------
    transform : ndarray of shape (4, 4)
        Input coordinates to the levelled frame.
    found : bool
        A plausible ground plane was found (else the frame comes from the lowest points).
    normal : ndarray of shape (3,)
        Ground normal in input coordinates (z up when not found).
    n_inliers : int
        Candidate points within ``ransac_distance`` of the plane.
    warnings : list of str
    """

    transform: np.ndarray
    found: bool
    normal: np.ndarray
    n_inliers: int
    warnings: list[str] = field(default_factory=list)


def apply_transform(transform: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points of shape (n, 3).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.eye(4); t[2, 3] = -1.0
    >>> apply_transform(t, np.array([[0.0, 0.0, 1.0]])).tolist()
    [[0.0, 0.0, 0.0]]
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.empty_like(xyz)
    # Column by column: a (n, 3) @ (3, 3) BLAS call is slow here, and contends with compiled threads.
    for r in range(3):
        out[:, r] = xyz[:, 0] * transform[r, 0] + xyz[:, 1] * transform[r, 1] + xyz[:, 2] * transform[r, 2] + transform[r, 3]
    return out


def rotation_to_z(normal: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``normal`` onto +z (Rodrigues' formula)."""
    n = normal / np.linalg.norm(normal)
    v = np.cross(n, [0.0, 0.0, 1.0])
    s = np.linalg.norm(v)
    c = n[2]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def _low_candidates(xyz: np.ndarray, params: GroundParams) -> tuple[np.ndarray, np.ndarray, int]:
    """Indices of points near their column's lowest point, their column ids, the number of columns."""
    ij = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / params.column_size).astype(np.int64)
    _, col = np.unique(ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1], return_inverse=True)
    col = col.ravel()
    n_cols = int(col.max()) + 1
    zmin = np.full(n_cols, np.inf)
    np.minimum.at(zmin, col, xyz[:, 2])
    cand = np.flatnonzero(xyz[:, 2] <= zmin[col] + params.candidate_band)
    return cand, col[cand], n_cols


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane: unit normal with positive z and offset d (n . x + d = 0)."""
    centre = points.mean(axis=0)
    rel = points - centre
    _, vec = np.linalg.eigh(rel.T @ rel)  # 3x3 scatter matrix: cheaper than an SVD of all points
    normal = vec[:, 0] if vec[2, 0] >= 0 else -vec[:, 0]
    return normal, -float(normal @ centre)


def _ransac(pts: np.ndarray, params: GroundParams, rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    cos_max = np.cos(np.radians(params.max_tilt_deg))
    score_pts = pts if len(pts) <= 5000 else pts[rng.choice(len(pts), 5000, replace=False)]
    best, best_score = None, -1
    batch = 250
    for start in range(0, params.ransac_iterations, batch):
        k = min(batch, params.ransac_iterations - start)
        tri = pts[rng.integers(0, len(pts), size=(k, 3))]
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(nrm, axis=1)
        ok = length > 1e-12
        nrm[ok] /= length[ok, None]
        nrm[nrm[:, 2] < 0] *= -1
        ok &= nrm[:, 2] >= cos_max
        if not ok.any():
            continue
        nrm, tri = nrm[ok], tri[ok]
        d = -np.einsum("ij,ij->i", nrm, tri[:, 0])
        score = (np.abs(score_pts @ nrm.T + d) <= params.ransac_distance).sum(axis=0)
        i = int(np.argmax(score))
        if score[i] > best_score:
            best_score, best = int(score[i]), (nrm[i], float(d[i]))
    return best


def fit_ground(xyz: np.ndarray, params: GroundParams | None = None, seed: int = 0) -> GroundPlane:
    """Find the ground plane of a cloud and the transform that levels it.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Points in input coordinates, z roughly up.
    params : GroundParams, optional
    seed : int

    Returns
    -------
    GroundPlane

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> ground = np.c_[rng.uniform(-2, 2, (4000, 2)), np.zeros(4000)]
    >>> stem = np.c_[0.1 * np.cos(np.arange(2000)), 0.1 * np.sin(np.arange(2000)), np.linspace(0, 2, 2000)]
    >>> g = fit_ground(np.r_[ground, stem] + [0, 0, 5.0])
    >>> g.found, round(float(g.transform[2, 3]), 3)
    (True, -5.0)
    """
    params = params or GroundParams()
    xyz = np.asarray(xyz, dtype=np.float64)
    rng = np.random.default_rng(seed)
    centre_xy = np.median(xyz[:, :2], axis=0) if len(xyz) else np.zeros(2)
    warnings: list[str] = []
    plane = None
    n_inliers = 0
    reason = "too few points"
    if len(xyz) >= 3:
        cand, cand_col, n_cols = _low_candidates(xyz, params)
        pts = xyz[cand]
        plane = _ransac(pts, params, rng) if len(pts) >= 3 else None
        reason = f"no plane within {params.max_tilt_deg:g} deg of horizontal"
        for _ in range(3 if plane is not None else 0):
            inl = np.abs(pts @ plane[0] + plane[1]) <= params.ransac_distance
            if inl.sum() < 3:
                break
            plane = _fit_plane(pts[inl])
        if plane is not None:
            normal, d = plane
            inl = np.abs(pts @ normal + d) <= params.ransac_distance
            n_inliers = int(inl.sum())
            coverage = len(np.unique(cand_col[inl])) / n_cols
            below = float(np.mean(xyz @ normal + d < -2 * params.ransac_distance))
            tilt = np.degrees(np.arccos(min(1.0, normal[2])))
            if tilt > params.max_tilt_deg:
                reason, plane = f"best plane tilted {tilt:.0f} deg", None
            elif coverage < params.min_coverage:
                reason, plane = f"plane covers only {100 * coverage:.0f} % of the footprint", None
            elif below > params.max_below_fraction:
                reason, plane = f"{100 * below:.1f} % of the points lie below the plane", None
    transform = np.eye(4)
    if plane is not None:
        normal, d = plane
        rot = rotation_to_z(normal)
        transform[:3, :3] = rot
        # A point on the plane goes to z = 0; the cloud's median x/y goes to x = y = 0.
        on_plane = np.r_[centre_xy, 0.0]
        on_plane[2] = -(d + normal[:2] @ centre_xy) / normal[2]
        transform[:3, 3] = -rot @ on_plane
        return GroundPlane(transform, True, normal, n_inliers, warnings)
    z0 = float(np.percentile(xyz[:, 2], params.fallback_percentile)) if len(xyz) else 0.0
    transform[:3, 3] = [-centre_xy[0], -centre_xy[1], -z0]
    warnings.append(f"no ground plane found ({reason}): levelled on the lowest points, z kept as the input's up")
    return GroundPlane(transform, False, np.array([0.0, 0.0, 1.0]), 0, warnings)
