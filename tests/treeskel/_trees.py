"""Hand-made tree clouds (cylinders) and a perfect preprocessing of them, for the skeleton-stage tests."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from treeskel import labels as L


def tube(p0, p1, radius, spacing, rng) -> np.ndarray:
    """Points on the surface of a cylinder from p0 to p1, about one per spacing^2 of bark."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = np.linalg.norm(axis)
    axis /= length
    n = max(int(2 * np.pi * radius * length / spacing**2), 10)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = rng.uniform(0, length, n)
    a = rng.uniform(0, 2 * np.pi, n)
    return p0 + np.outer(t, axis) + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))


@dataclass
class HandTree:
    xyz: np.ndarray  # levelled frame
    truth: np.ndarray  # 2 trunk, 10+k scaffold k
    stem_top: float
    trunk_radius: float
    forks: list = field(default_factory=list)


def hand_tree(seed: int = 0, spacing: float = 0.008, stem: float = 1.2, n_scaffolds: int = 3) -> HandTree:
    """A stem of radius 0.1 m up to ``stem``, scaffolds leaving at its top, each with one side branch."""
    rng = np.random.default_rng(seed)
    r = 0.1
    parts = [tube((0, 0, 0), (0, 0, stem), r, spacing, rng)]
    truth = [np.full(len(parts[0]), L.TRUNK)]
    forks = [np.array([0, 0, stem])]
    for k in range(n_scaffolds):
        az = 2 * np.pi * k / n_scaffolds + 0.3
        d = np.array([np.cos(az), np.sin(az), 1.0]) / np.sqrt(2)
        a = np.array([0, 0, stem])
        pts = tube(a, a + 1.0 * d, 0.045, spacing, rng)
        m = a + 0.6 * d
        d2 = np.array([np.cos(az + 0.9), np.sin(az + 0.9), 0.4])
        d2 /= np.linalg.norm(d2)
        side = tube(m, m + 0.5 * d2, 0.02, spacing, rng)
        parts += [pts, side]
        truth += [np.full(len(pts), L.leading(k + 1)), np.full(len(side), L.leading(k + 1))]
        forks.append(m)
    xyz = np.vstack(parts)
    return HandTree(xyz, np.concatenate(truth).astype(np.int32), stem, r, forks)


@dataclass(frozen=True)
class Pre:
    """The preprocessing's result for a cloud that is already levelled and all wood."""

    transform: np.ndarray
    sample_index: np.ndarray
    inverse: np.ndarray
    xyz: np.ndarray
    labels: np.ndarray
    cylinder: tuple | None
    warnings: list = field(default_factory=list)
    timings: list = field(default_factory=list)
    colour_filtered: bool = False  # as for a cloud without colour: the off-bark stage runs on these


def perfect_pre(levelled: np.ndarray, transform=None, cylinder=((0, 0, 0.5), (0, 0, 1), 0.1)) -> Pre:
    n = len(levelled)
    return Pre(
        transform=np.eye(4) if transform is None else np.asarray(transform, float),
        sample_index=np.arange(n),
        inverse=np.arange(n),
        xyz=levelled,
        labels=np.full(n, L.UNASSIGNED, np.int32),
        cylinder=cylinder,
    )


def default_models_problem() -> str | None:
    """Why the installed default models cannot run the pipeline (missing, stale), or None when they can."""
    from treeskel import modelstore, preprocess
    from treeskel.cloud import Cloud
    from treeskel.errors import ModelError, TreeskelError

    if not modelstore.exists():
        return "no default models (run `treeskel train`)"
    try:
        # The model checks come first; a 3-point cloud fails later, cheaply, if the models are fine.
        preprocess.run(Cloud(np.zeros((3, 3))), models=modelstore.load_default())
    except ModelError as err:
        return f"default models unusable: {err}"
    except (TreeskelError, ValueError):
        pass
    return None
