"""Points on the bark: every axis segment is a tapered tube (a frustum), sampled by area.

Sampling is a jittered grid in (along-axis, around-axis) cells of the target spacing, which looks like
a minimum-distance subsampled photogrammetric cloud rather than Poisson noise. Cell counts are
stochastically rounded so the expected count is exactly area / spacing**2.

Points of a child's tube inside its parent (and the parent's bark inside the child's base) are removed,
so forks look like forks and no point lies inside wood. The trunk has a slight elliptic section and
bark ridges of zero mean (its mean radius is the skeleton radius). Tips of major axes and the trunk top
get a short cone cap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from treeskel.synth.architecture import Architecture


@dataclass
class Segments:
    """All tube segments of a tree, flat arrays of length m."""

    a: np.ndarray  # (m, 3) start point
    b: np.ndarray  # (m, 3) end point
    r0: np.ndarray  # start radius
    r1: np.ndarray  # end radius
    axis: np.ndarray  # axis id
    node: np.ndarray  # index of the end node in its axis (the cap: the tip node)
    trunk: np.ndarray  # bool
    major: np.ndarray  # bool
    # blockers: CSR lists of segment ids whose tube removes this segment's points
    block_ptr: np.ndarray
    block_idx: np.ndarray

    def __len__(self) -> int:
        return len(self.r0)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def build_segments(arch: Architecture) -> Segments:
    parts = {k: [] for k in ("a", "b", "r0", "r1", "axis", "node", "trunk", "major")}
    first_seg = {}
    total = 0
    for ax in arch.axes:
        first_seg[ax.id] = total
        m = len(ax.pts)
        a, b = ax.pts[:-1], ax.pts[1:]
        r0, r1 = ax.r_out[:-1], ax.r_in[1:]
        node = np.arange(1, m)
        if ax.major and m >= 2:
            # cone cap over the tip (trunk top: over the stub between the scaffolds)
            d = _unit(ax.pts[-1] - ax.pts[-2])
            rt = ax.r_in[-1]
            a = np.vstack([a, ax.pts[-1:]])
            b = np.vstack([b, ax.pts[-1:] + d * 0.6 * rt])
            r0, r1 = np.append(r0, rt), np.append(r1, 0.15 * rt)
            node = np.append(node, m - 1)
        k = len(r0)
        for key, val in (
            ("a", a),
            ("b", b),
            ("r0", r0),
            ("r1", r1),
            ("node", node),
            ("axis", np.full(k, ax.id)),
            ("trunk", np.full(k, ax.kind == "trunk")),
            ("major", np.full(k, ax.major)),
        ):
            parts[key].append(val)
        total += k
    S = {key: np.concatenate(v) for key, v in parts.items()}
    r0 = S["r0"]
    nseg_of = {
        ax.id: (first_seg[ax.id], (first_seg[ax.id + 1] if ax.id + 1 < len(arch.axes) else len(r0))) for ax in arch.axes
    }
    blockers: list[set] = [set() for _ in range(len(r0))]
    for ax in arch.axes:
        if ax.parent < 0 or len(ax.pts) < 2:
            continue
        par = arch.axes[ax.parent]
        j = ax.parent_node
        rp = par.r_in[j]
        rc = ax.r_in[0]
        c0, c1 = nseg_of[ax.id]
        p0, p1 = nseg_of[par.id]
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ax.pts, axis=0), axis=1))])
        # child segments that may lie inside the parent
        reach = 3.2 * rp + 0.02
        child_near = [c0 + i for i in range(c1 - c0) if i < len(s) and s[min(i, len(s) - 1)] < reach]
        step = max(np.linalg.norm(par.pts[min(j + 1, len(par.pts) - 1)] - par.pts[max(j - 1, 0)]) / 2, 0.01)
        k = int(np.ceil(3.2 * rc / step)) + 1
        par_near = [p0 + i for i in range(max(0, j - k), min(p1 - p0, j + k))]
        for cs in child_near:
            blockers[cs].update(par_near)
        for ps in par_near:
            blockers[ps].update(child_near)
        # siblings from the same node block each other
        for sib in par.children:
            if sib != ax.id and arch.axes[sib].parent_node == j:
                q0, q1 = nseg_of[sib]
                for cs in child_near:
                    blockers[cs].update(range(q0, min(q1, q0 + len(child_near))))
    ptr = np.zeros(len(r0) + 1, dtype=np.int64)
    ptr[1:] = np.cumsum([len(x) for x in blockers])
    idx = np.fromiter((i for x in blockers for i in sorted(x)), dtype=np.int64, count=int(ptr[-1]))
    return Segments(**S, block_ptr=ptr, block_idx=idx)


def _stoch_round(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    f = np.floor(x)
    return (f + (rng.random(x.shape) < (x - f))).astype(np.int64)


def surface_area(seg: Segments) -> float:
    L = np.linalg.norm(seg.b - seg.a, axis=1)
    return float(np.sum(np.pi * (seg.r0 + seg.r1) * np.sqrt(L**2 + (seg.r0 - seg.r1) ** 2)))


def sample(seg: Segments, arch: Architecture, spacing: float, rng: np.random.Generator):
    """Points on all tubes at the given spacing. Returns (xyz, normal float32, segment id int32)."""
    d = seg.b - seg.a
    L = np.linalg.norm(d, axis=1)
    slant = np.sqrt(L**2 + (seg.r0 - seg.r1) ** 2)
    circ = np.pi * (seg.r0 + seg.r1)
    n_th = np.maximum(_stoch_round(circ / spacing, rng), 1)
    n_t = _stoch_round(slant * circ / spacing**2 / n_th, rng)
    cells = n_t * n_th
    seg_id = np.repeat(np.arange(len(seg), dtype=np.int32), cells)
    start = np.repeat(np.cumsum(cells) - cells, cells)
    k = np.arange(len(seg_id), dtype=np.int64) - start
    del start
    nth = n_th[seg_id]
    it = k // nth
    ith = k - it * nth
    del k
    jit = 0.8
    n = len(seg_id)
    t = (it + 0.5 + jit * (rng.random(n) - 0.5)) / n_t[seg_id]
    phase = rng.uniform(0, 2 * np.pi, len(seg))
    th = 2 * np.pi * (ith + 0.5 * (it % 2) + 0.5 + jit * (rng.random(n) - 0.5)) / nth + phase[seg_id]
    del it, ith, nth
    u = _unit(np.cross(d, np.where(np.abs(_unit(d)[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
    v = np.cross(_unit(d), u)
    r = seg.r0[seg_id] + (seg.r1 - seg.r0)[seg_id] * t
    is_trunk = seg.trunk[seg_id]
    if is_trunk.any():
        # ellipse and bark ridges on the trunk; both average to zero over the circumference
        tt = th[is_trunk] - phase[seg_id[is_trunk]]
        z = seg.a[:, 2][seg_id[is_trunk]] + d[:, 2][seg_id[is_trunk]] * t[is_trunk]
        f = 1 + arch.ellipticity * np.cos(2 * (tt - arch.ellipse_phase))
        rough = np.zeros(len(tt))
        for m, ph, w, amp in arch.bark:
            rough += amp * np.cos(int(m) * tt + ph + w * z)
        r[is_trunk] = r[is_trunk] * f + rough
        th[is_trunk] = tt  # a fixed angular origin along the trunk keeps the ellipse coherent
    cos, sin = np.cos(th), np.sin(th)
    del th
    nrm = (cos[:, None] * u[seg_id] + sin[:, None] * v[seg_id]).astype(np.float32)
    del cos, sin
    xyz = seg.a[seg_id] + d[seg_id] * t[:, None] + r[:, None] * nrm
    keep = ~_inside_blockers(xyz, seg_id, seg)
    return xyz[keep], nrm[keep], seg_id[keep]


def _inside_blockers(xyz: np.ndarray, seg_id: np.ndarray, seg: Segments) -> np.ndarray:
    nb = np.diff(seg.block_ptr)
    cand = np.flatnonzero(nb[seg_id] > 0)
    inside = np.zeros(len(xyz), dtype=bool)
    if len(cand) == 0:
        return inside
    cnt = nb[seg_id[cand]]
    pi = np.repeat(cand, cnt)
    off = np.arange(len(pi)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    bi = seg.block_idx[seg.block_ptr[seg_id[pi]] + off]
    A, B = seg.a[bi], seg.b[bi]
    AB = B - A
    P = xyz[pi]
    t = np.clip(np.einsum("ij,ij->i", P - A, AB) / np.maximum(np.einsum("ij,ij->i", AB, AB), 1e-12), 0, 1)
    dist = np.linalg.norm(P - A - AB * t[:, None], axis=1)
    rb = seg.r0[bi] + (seg.r1[bi] - seg.r0[bi]) * t
    hit = dist < rb * 0.995
    inside[pi[hit]] = True
    return inside
