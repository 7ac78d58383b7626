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

import numba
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
        rc = ax.r_in[0]
        c0, c1 = nseg_of[ax.id]
        p0, p1 = nseg_of[par.id]
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ax.pts, axis=0), axis=1))])
        # child segments that may lie inside the parent: the one from the parent's axis to the
        # exit node, and the next when the child is thick
        child_near = [c0 + i for i in range(min(c1 - c0, len(s) - 1)) if s[i] < s[1] + rc]
        step = max(np.linalg.norm(par.pts[min(j + 1, len(par.pts) - 1)] - par.pts[max(j - 1, 0)]) / 2, 0.01)
        dp = par.pts[min(j + 1, len(par.pts) - 1)] - par.pts[max(j - 1, 0)]
        dc = ax.pts[1] - ax.pts[0]
        sin = np.linalg.norm(np.cross(_unit(dp), _unit(dc)))
        k = int(np.ceil(rc / max(sin, 0.35) / step)) + 1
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


def segment_areas(seg: Segments) -> np.ndarray:
    """Lateral area of every frustum, m^2."""
    L = np.linalg.norm(seg.b - seg.a, axis=1)
    return np.pi * (seg.r0 + seg.r1) * np.sqrt(L**2 + (seg.r0 - seg.r1) ** 2)


CHUNK_CELLS = 2_000_000


def sample(seg: Segments, arch: Architecture, spacing: float, rng: np.random.Generator):
    """Points on all tubes at the given spacing. Returns (xyz, normal float32, segment id int32).

    Works through the segments in chunks of about CHUNK_CELLS points so that memory stays a small
    multiple of the output.
    """
    d = seg.b - seg.a
    L = np.linalg.norm(d, axis=1)
    slant = np.sqrt(L**2 + (seg.r0 - seg.r1) ** 2)
    circ = np.pi * (seg.r0 + seg.r1)
    n_th = np.maximum(_stoch_round(circ / spacing, rng), 1)
    n_t = _stoch_round(slant * circ / spacing**2 / n_th, rng)
    cells = n_t * n_th
    phase = rng.uniform(0, 2 * np.pi, len(seg))
    du = _unit(d)
    u = _unit(np.cross(d, np.where(np.abs(du[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
    v = np.cross(du, u)
    bounds = np.searchsorted(np.cumsum(cells), np.arange(CHUNK_CELLS, cells.sum() + CHUNK_CELLS, CHUNK_CELLS))
    out = []
    lo = 0
    for hi in np.unique(np.append(bounds + 1, len(seg))):
        hi = min(int(hi), len(seg))
        if hi <= lo:
            continue
        out.append(_sample_chunk(seg, arch, rng, lo, hi, n_t, n_th, cells, phase, d, u, v))
        lo = hi
    if not out:
        return np.empty((0, 3)), np.empty((0, 3), np.float32), np.empty(0, np.int32)
    return tuple(np.concatenate(x) for x in zip(*out, strict=True))


def _sample_chunk(seg, arch, rng, lo, hi, n_t, n_th, cells, phase, d, u, v):
    c = cells[lo:hi]
    n = int(c.sum())
    start = (np.cumsum(c) - c).astype(np.int64)
    jit = rng.random((n, 2))
    xyz = np.empty((n, 3))
    nrm = np.empty((n, 3), np.float32)
    seg_id = np.empty(n, np.int32)
    inside = np.zeros(n, np.bool_)
    _kernel(lo, hi, start, n_t, n_th, jit, seg.a, d, seg.b, seg.r0, seg.r1, u, v, phase, seg.trunk,
            float(arch.ellipticity), float(arch.ellipse_phase), np.ascontiguousarray(arch.bark, dtype=np.float64),
            seg.block_ptr, seg.block_idx, xyz, nrm, seg_id, inside)  # fmt: skip
    keep = ~inside
    return xyz[keep], nrm[keep], seg_id[keep]


@numba.njit(cache=True, parallel=True)
def _kernel(lo, hi, start, n_t, n_th, jit, a, d, b, r0, r1, u, v, phase, trunk, ell, ell_phase, bark,
            block_ptr, block_idx, xyz, nrm, seg_id, inside):  # fmt: skip
    """One jittered grid per segment (rows: along the axis, columns: around it), then the test
    against the tubes that block this segment (its parent or child near a fork)."""
    two_pi = 2.0 * np.pi
    for sgi in numba.prange(hi - lo):
        sg = lo + sgi
        nt = n_t[sg]
        nth = n_th[sg]
        base = start[sgi]
        for k in range(nt * nth):
            q = base + k
            it = k // nth
            ith = k - it * nth
            t = (it + 0.5 + 0.8 * (jit[q, 0] - 0.5)) / nt
            th = two_pi * (ith + 0.5 * (it % 2) + 0.5 + 0.8 * (jit[q, 1] - 0.5)) / nth
            r = r0[sg] + (r1[sg] - r0[sg]) * t
            if trunk[sg]:
                # ellipse and bark ridges average to zero over the circumference; a fixed angular
                # origin along the trunk keeps them coherent from segment to segment
                z = a[sg, 2] + d[sg, 2] * t
                rough = 0.0
                for m in range(bark.shape[0]):
                    rough += bark[m, 3] * np.cos(int(bark[m, 0]) * th + bark[m, 1] + bark[m, 2] * z)
                r = r * (1.0 + ell * np.cos(2.0 * (th - ell_phase))) + rough
            else:
                th += phase[sg]
            ct = np.cos(th)
            st = np.sin(th)
            seg_id[q] = sg
            for c in range(3):
                nc = ct * u[sg, c] + st * v[sg, c]
                nrm[q, c] = nc
                xyz[q, c] = a[sg, c] + d[sg, c] * t + r * nc
            for bi in range(block_ptr[sg], block_ptr[sg + 1]):
                o = block_idx[bi]
                ab0 = b[o, 0] - a[o, 0]
                ab1 = b[o, 1] - a[o, 1]
                ab2 = b[o, 2] - a[o, 2]
                p0 = xyz[q, 0] - a[o, 0]
                p1 = xyz[q, 1] - a[o, 1]
                p2 = xyz[q, 2] - a[o, 2]
                ll = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
                tt = (p0 * ab0 + p1 * ab1 + p2 * ab2) / max(ll, 1e-12)
                tt = min(max(tt, 0.0), 1.0)
                e0 = p0 - ab0 * tt
                e1 = p1 - ab1 * tt
                e2 = p2 - ab2 * tt
                rb = r0[o] + (r1[o] - r0[o]) * tt
                if e0 * e0 + e1 * e1 + e2 * e2 < (0.995 * rb) ** 2:
                    inside[q] = True
                    break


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
