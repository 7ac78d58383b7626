"""Everything around the wood: meadow ground, occlusion holes, sky fringe, outliers, colours, placement.

All functions work in the levelled local frame except :func:`scene_matrix`, which places the scene
(rotation about z, then a tilt about a horizontal axis, then the offset).
"""

from __future__ import annotations

import numba
import numpy as np

# finer truth than the labels: what each point really is
POINT_KINDS = ("soil", "grass", "trunk", "major_branch", "minor_branch", "fringe", "outlier", "noise_clump")
SOIL, GRASS, TRUNK_BARK, MAJOR_BARK, MINOR_BARK, FRINGE, OUTLIER, CLUMP = range(len(POINT_KINDS))


def fourier_field(rng: np.random.Generator, dim: int, n_waves: int, wavelengths: tuple[float, float]):
    """A smooth random field (sum of random plane waves), unit variance; returns f(x) for (n, dim) x."""
    k = rng.normal(size=(n_waves, dim))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    k *= (2 * np.pi / rng.uniform(*wavelengths, n_waves))[:, None]
    ph = rng.uniform(0, 2 * np.pi, n_waves)
    amp = np.sqrt(2.0 / n_waves)

    k32 = k.astype(np.float32)

    def f(x: np.ndarray) -> np.ndarray:
        # float32 in chunks: the field is smooth, a micrometre of rounding does not matter
        out = np.empty(len(x), dtype=np.float32)
        for s in range(0, len(x), 1_000_000):
            xs = x[s : s + 1_000_000].astype(np.float32)
            acc = np.zeros(len(xs), dtype=np.float32)
            for i in range(n_waves):
                acc += np.cos(xs @ k32[i] + np.float32(ph[i]))
            out[s : s + len(xs)] = acc * np.float32(amp)
        return out

    return f


def hole_mask(rng, xyz, nrm, seg_axis, n_axes, hole_rate, trunk_top, radius=None):
    """True for points kept. Holes are contiguous: the lowest ``hole_rate`` share of a smooth field,
    biased toward what a camera ring at 1.5-1.9 m sees badly (upper sides of high branches, the inner
    crown, the thinnest twigs against the sky) and toward one side of a few branches (one-sided
    coverage)."""
    if hole_rate <= 0:
        return np.ones(len(xyz), dtype=bool)
    field = fourier_field(rng, 3, 10, (0.12, 0.6))
    fine = fourier_field(rng, 3, 6, (0.03, 0.1))
    # large patches, smaller ones, and ragged edges (thinning where the score is near the cut)
    score = (
        field(xyz) + np.float32(0.45) * fine(xyz) + np.float32(0.2) * rng.standard_normal(len(xyz), dtype=np.float32)
    )
    z = xyz[:, 2]
    high = np.clip((z - 2.0) / 3.0, 0, 1).astype(np.float32)
    score -= 0.9 * high * np.maximum(nrm[:, 2], 0)
    rho = np.hypot(xyz[:, 0], xyz[:, 1])
    score -= (0.6 * np.exp(-((rho / 0.7) ** 2)) * (z > trunk_top + 0.2)).astype(np.float32)
    if radius is not None:
        score -= (0.5 * np.clip((0.004 - radius) / 0.002, 0, 1)).astype(np.float32)
    one_sided = rng.random(n_axes) < 0.2
    side = rng.normal(size=(n_axes, 3))
    side[:, 2] *= 0.3
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    sel = one_sided[seg_axis]
    if sel.any():
        facing = np.einsum("ij,ij->i", nrm[sel], side[seg_axis[sel]].astype(np.float32))
        score[sel] -= 1.5 * np.maximum(-facing, 0)
    thr = np.quantile(score, hole_rate)
    return score > thr


class DensityField:
    """Keep probability of a bark point: photogrammetric density varies smoothly over the tree and
    falls with height (the cameras circle the tree at 1.5-1.9 m)."""

    def __init__(self, rng: np.random.Generator, strength: float, grass: bool):
        self.strength = strength
        self.grass = grass
        self.field = fourier_field(rng, 3, 6, (0.5, 2.5))

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        keep = np.ones(len(xyz), np.float32)
        if self.strength > 0:
            f01 = np.clip(0.5 + 0.35 * self.field(xyz), 0, 1)
            high = np.clip((xyz[:, 2] - 2.5) / 4.0, 0, 1).astype(np.float32)
            keep *= (1 - 0.6 * self.strength * f01) * (1 - 0.6 * self.strength * high)
        if self.grass:
            # grass hides the foot of the trunk
            keep *= np.clip(0.15 + xyz[:, 2] / 0.08, 0, 1).astype(np.float32)
        return keep


def ground_points(rng, n, radius_inner, radius_outer, trunk_base_r):
    """Meadow: a disc with grass roughness (density falls off beyond the crown) and grass tufts."""
    n_tuft = int(round(0.12 * n))
    n_soil = n - n_tuft
    undul = fourier_field(rng, 2, 8, (0.6, 4.0))
    xy = np.empty((0, 2))
    while len(xy) < n_soil:
        m = int((n_soil - len(xy)) * 1.6) + 100
        r = radius_outer * np.sqrt(rng.random(m))
        w = np.clip((radius_outer - r) / max(radius_outer - radius_inner, 1e-6), 0, 1)
        ok = (rng.random(m) < w) & (r > trunk_base_r)
        a = rng.uniform(0, 2 * np.pi, m)
        xy = np.vstack([xy, np.column_stack([r * np.cos(a), r * np.sin(a)])[ok]])
    xy = xy[:n_soil]
    z = 0.012 * undul(xy) + np.abs(rng.normal(0, 0.012, n_soil))
    soil = np.column_stack([xy, z])
    # tufts: clumps of near-vertical blades up to 8-30 cm
    n_t = max(1, n_tuft // 150)
    centres_r = radius_inner * 1.1 * np.sqrt(rng.random(n_t))
    ca = rng.uniform(0, 2 * np.pi, n_t)
    centres = np.column_stack([centres_r * np.cos(ca), centres_r * np.sin(ca)])
    centres = centres[np.hypot(*centres.T) > trunk_base_r + 0.1] if n_t > 1 else centres
    if len(centres) == 0:
        centres = np.array([[radius_inner, 0.0]])
    which = rng.integers(0, len(centres), n_tuft)
    h = rng.uniform(0.05, 0.22, len(centres))[which]
    frac = rng.random(n_tuft) ** 0.7
    lean = rng.normal(0, 0.25, (n_tuft, 2))
    txy = centres[which] + rng.normal(0, 0.035, (n_tuft, 2)) + lean * (frac * h)[:, None]
    tz = 0.012 * undul(txy) + frac * h
    tuft = np.column_stack([txy, tz])
    xyz = np.vstack([soil, tuft])
    kind = np.concatenate([np.full(n_soil, SOIL, np.int8), np.full(n_tuft, GRASS, np.int8)])
    return xyz, kind


def fringe_points(rng, n, xyz, nrm, radius):
    """Sky-coloured fringe: photogrammetric halo a few mm to a few cm off thin branches."""
    thin = np.flatnonzero(radius < 0.03)
    if n == 0 or len(thin) == 0:
        return np.empty((0, 3)), np.empty((0, 3), np.float32)
    # thin wood seen against the sky: mostly on the upper side, as the cameras look up into the crown
    w = (0.4 + np.maximum(nrm[thin, 2], 0)) / np.maximum(radius[thin], 0.002)
    src = thin[rng.choice(len(thin), n, p=w / w.sum())]
    off = 0.003 + np.abs(rng.normal(0, 0.01, n))
    pts = xyz[src] + nrm[src] * off[:, None] + rng.normal(0, 0.003, (n, 3))
    return pts, src


def outlier_points(rng, n, lo, hi):
    """Far outliers: half scattered over the scene's box, half in small floating clumps."""
    n_scatter = n - n // 2
    pad = np.array([1.0, 1.0, 0.5])
    scatter = rng.uniform(np.array([lo[0] - pad[0], lo[1] - pad[1], 0.3]), hi + pad, (n_scatter, 3))
    n_clump = n - n_scatter
    k = max(1, n_clump // 60)
    centres = rng.uniform(lo, hi, (k, 3))
    centres[:, 2] = np.maximum(centres[:, 2], 1.0)
    clumps = centres[rng.integers(0, k, n_clump)] + rng.normal(0, 0.025, (n_clump, 3))
    xyz = np.vstack([scatter, clumps])
    kind = np.concatenate([np.full(n_scatter, OUTLIER, np.int8), np.full(n_clump, CLUMP, np.int8)])
    return xyz, kind


def colours(rng, xyz, nrm, kind):
    """RGB uint8 by point kind: bark browns/greys with lichen patches and sun shading, reddish young
    shoots, grass greens with dry patches, sky blue/white for fringe and outliers (the caller blends
    fringe with the bark behind it). One formula with per-kind tables, no per-kind copies."""
    n = len(xyz)
    f32 = np.float32
    patch = np.clip(fourier_field(rng, 3, 6, (0.2, 1.0))(xyz), 0, None)[:, None]
    bark = np.array([102, 92, 80], f32) * f32(rng.uniform(0.85, 1.15))
    blue, white = np.array([150, 190, 235], f32), np.array([238, 242, 246], f32)
    base = np.zeros((len(POINT_KINDS), 3), f32)
    base[[SOIL, GRASS]] = [[72, 118, 48], [88, 140, 55]]
    base[TRUNK_BARK], base[MAJOR_BARK], base[MINOR_BARK] = bark, bark * np.array([1.05, 1.0, 0.95], f32), [125, 82, 62]
    base[[FRINGE, OUTLIER, CLUMP]] = blue
    lichen = np.zeros((len(POINT_KINDS), 3), f32)
    lichen[[TRUNK_BARK, MAJOR_BARK, MINOR_BARK]] = [10, 22, 8]
    dry = np.zeros(len(POINT_KINDS), f32)
    dry[[SOIL, GRASS]] = 0.4
    lum = np.zeros(len(POINT_KINDS), f32)
    lum[[TRUNK_BARK, MAJOR_BARK]], lum[MINOR_BARK] = 18, 20
    amp = np.full(len(POINT_KINDS), 6, f32)
    amp[[SOIL, GRASS]], amp[[FRINGE, OUTLIER, CLUMP]] = 14, 12
    wood = (kind == TRUNK_BARK) | (kind == MAJOR_BARK) | (kind == MINOR_BARK)
    sky = kind >= FRINGE
    b = base[kind]
    b[sky & (rng.random(n) < 0.35)] = white
    d = dry[kind][:, None] * patch
    rgb = b * (1 - d) + np.array([150, 135, 85], f32) * d + lichen[kind] * patch
    rgb += lum[kind][:, None] * rng.standard_normal((n, 1), dtype=f32)
    if nrm is not None:
        shade = np.where(wood, f32(0.8) + f32(0.3) * np.clip(nrm[:, 2], -1, 1), f32(1))
        rgb *= shade[:, None]
    rgb += amp[kind][:, None] * rng.standard_normal((n, 3), dtype=f32)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def scene_matrix(rotation_deg: float, tilt_deg: float, tilt_azimuth_deg: float, offset) -> np.ndarray:
    """4x4 local -> input frame: rotate about z, tilt about a horizontal axis, then translate."""
    c, s = np.cos(np.radians(rotation_deg)), np.sin(np.radians(rotation_deg))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    ax = np.array([np.cos(np.radians(tilt_azimuth_deg)), np.sin(np.radians(tilt_azimuth_deg)), 0.0])
    t = np.radians(tilt_deg)
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    Rt = np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K
    M = np.eye(4)
    M[:3, :3] = Rt @ Rz
    M[:3, 3] = offset
    return M


def invert_rigid(M: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = M[:3, :3].T
    inv[:3, 3] = -M[:3, :3].T @ M[:3, 3]
    return inv


@numba.njit(cache=True, parallel=True)
def _place(xyz, order, M, out):
    for i in numba.prange(len(order)):
        p = xyz[order[i]]
        for r in range(3):
            out[i, r] = M[r, 0] * p[0] + M[r, 1] * p[1] + M[r, 2] * p[2] + M[r, 3]


def place(xyz: np.ndarray, order: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``M`` applied to ``xyz[order]`` in one parallel pass (no intermediate copies)."""
    out = np.empty((len(order), 3))
    _place(np.ascontiguousarray(xyz, dtype=np.float64), order, np.ascontiguousarray(M, dtype=np.float64), out)
    return out
