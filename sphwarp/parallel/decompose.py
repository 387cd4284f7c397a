"""Recursive coordinate bisection (RCB) of the particles by count (Berger & Bokhari, 1987, IEEE
Trans. Computers C-36, 570): the particle set is cut at the count-weighted median of its longest
axis into two halves holding parts_left / parts numbers of particles, recursively, until each part
is one rank's. Every rank then owns the same number of particles to within one per cut, so the
owned counts are balanced exactly at every decomposition; each part's region is a box (the cuts'
half-spaces), which the halo selection (halo.py) measures distances to.

Deterministic: ties in a coordinate are broken by the particle's index (a stable sort), so every
call with the same positions gives the same parts.
"""

from __future__ import annotations

import numpy as np


def bisect(x: np.ndarray, parts: int, dimension: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Split the points ``x`` (N, 3) (m) into ``parts`` sets of (nearly) equal counts.

    Returns (labels (N,) int32: the part of each point, boxes (parts, 2, 3): each part's box, lower
    and upper corner, with -inf/inf on the sides no cut bounds). Only the first ``dimension`` axes
    are cut."""
    n = x.shape[0]
    if parts < 1:
        raise ValueError(f"parts must be at least 1, got {parts}")
    labels = np.zeros(n, dtype=np.int32)
    boxes = np.empty((parts, 2, 3))
    boxes[:, 0, :] = -np.inf
    boxes[:, 1, :] = np.inf
    stack = [(np.arange(n), 0, parts, boxes[0].copy())]
    while stack:
        idx, first, count, box = stack.pop()
        if count == 1:
            labels[idx] = first
            boxes[first] = box
            continue
        left = count // 2
        pts = x[idx, :dimension]
        if idx.size:
            axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        else:
            axis = 0
        order = np.argsort(pts[:, axis], kind="stable") if idx.size else idx
        k = (idx.size * left) // count  # particles of the left part
        lo_idx, hi_idx = idx[order[:k]], idx[order[k:]]
        if 0 < k < idx.size:
            cut = 0.5 * (x[lo_idx, axis].max() + x[hi_idx, axis].min())
        elif k == 0 and idx.size:
            cut = x[hi_idx, axis].min()
        else:
            cut = x[lo_idx, axis].max() if idx.size else 0.0
        lo_box, hi_box = box.copy(), box.copy()
        lo_box[1, axis] = cut
        hi_box[0, axis] = cut
        stack.append((hi_idx, first + left, count - left, hi_box))
        stack.append((lo_idx, first, left, lo_box))
    return labels, boxes


def box_distance(x: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) of each point of ``x`` (N, 3) to the box ``box`` (2, 3); 0 inside.
    Only the box's finite sides are measured for the finite points (an infinite side adds 0: a
    bisection's boxes have few finite sides); a point with a coordinate that is not finite gets
    the whole formula (NaN or inf, as the formula gives)."""
    x = np.asarray(x, dtype=np.float64)
    d2 = np.zeros(x.shape[0])
    for a in range(3):
        lo, hi = box[0, a], box[1, a]
        if np.isfinite(lo) or np.isfinite(hi):
            d = np.maximum(lo - x[:, a], 0.0) + np.maximum(x[:, a] - hi, 0.0)
            d2 += d * d
    out = np.sqrt(d2)
    odd = ~np.isfinite(x.sum(axis=1))  # (a superset of the points with a coordinate not finite)
    if odd.any():
        d = np.maximum(box[0] - x[odd], 0.0) + np.maximum(x[odd] - box[1], 0.0)
        out[odd] = np.sqrt((d * d).sum(axis=1))
    return out


def _order_keys(values: np.ndarray) -> np.ndarray:
    """int64 keys that sort as the float64 ``values`` do (IEEE bits, negative numbers flipped)."""
    bits = np.ascontiguousarray(values, dtype=np.float64).view(np.int64)
    return bits ^ ((bits >> 63) & np.int64(0x7FFFFFFFFFFFFFFF))


def _kth_keys(comm, keys: list[np.ndarray], ks: list[int]) -> list[int]:
    """For each group g, the smallest key t with at least ``ks[g]`` (>= 1) of the group's keys,
    over all ranks, <= t: a bisection on the integers, one reduction of every group's counts per
    halving (at most 64)."""
    bounds = comm.allreduce(np.array([[float(k.min()) if k.size else np.inf, -float(k.max()) if k.size else np.inf]
                                      for k in keys]).reshape(-1), "min").reshape(-1, 2)
    # (the float64 bounds of int64 keys are rounded: widen by one unit of their last place)
    lo = [int(np.floor(b[0])) - 2048 for b in bounds]
    hi = [int(np.ceil(-b[1])) + 2048 for b in bounds]
    lo = [max(v, -(2**63)) for v in lo]
    hi = [min(v, 2**63 - 1) for v in hi]
    while any(a < b for a, b in zip(lo, hi)):
        mids = [(a + b) // 2 for a, b in zip(lo, hi)]
        counts = comm.allreduce(np.array([float(np.count_nonzero(k <= np.int64(m))) for k, m in zip(keys, mids)]))
        for g, (m, c) in enumerate(zip(mids, counts)):
            if lo[g] < hi[g]:
                if c >= ks[g]:
                    hi[g] = m
                else:
                    lo[g] = m + 1
    return lo


def parallel_bisect(comm, x: np.ndarray, ids: np.ndarray, parts: int, dimension: int = 3
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bisect` of the particles spread over the ranks of ``comm`` (collective): each rank
    gives its particles' positions ``x`` (n, 3) (m) and global ids ``ids`` (n,), and gets their
    parts (n,) and the boxes of all parts, the same as :func:`bisect` of all particles in the
    order of their ids would give. No rank sees another's particles: per cut, the extent of the
    part's particles by a reduction (min, max), the count-weighted median by bisection on the
    coordinate's bits with a reduction of counts per halving, ties broken by the id as the serial
    stable sort breaks them (a second bisection on the ids), and the cut between the two halves'
    nearest coordinates by a reduction. The cuts of one level of the tree are found together."""
    if parts < 1:
        raise ValueError(f"parts must be at least 1, got {parts}")
    n = x.shape[0]
    labels = np.zeros(n, dtype=np.int32)
    boxes = np.empty((parts, 2, 3))
    boxes[:, 0, :] = -np.inf
    boxes[:, 1, :] = np.inf
    ids = np.asarray(ids, dtype=np.int64)
    level = [(np.arange(n), 0, parts, boxes[0].copy())]
    while level:
        split = [node for node in level if node[2] > 1]
        for idx, first, count, box in level:
            if count == 1:
                labels[idx] = first
                boxes[first] = box
        if not split:
            break
        d = dimension
        ext = []
        for idx, _, _, _ in split:
            pts = x[idx, :d]
            ext.append(np.concatenate([pts.min(axis=0), -pts.max(axis=0)]) if idx.size else np.full(2 * d, np.inf))
        ext = comm.allreduce(np.concatenate(ext), "min").reshape(len(split), 2, d)
        sizes = comm.allreduce(np.array([float(node[0].size) for node in split]))
        axes, ks, coord_keys = [], [], []
        for g, (idx, _, count, _) in enumerate(split):
            extent = np.where(np.isfinite(ext[g, 0]), -ext[g, 1] - ext[g, 0], 0.0)
            axis = int(np.argmax(extent)) if sizes[g] else 0
            axes.append(axis)
            ks.append(int(sizes[g]) * (count // 2) // count)
            coord_keys.append(_order_keys(x[idx, axis]))
        # the k-th key, then among the particles at that key the ids to take (serial: stable sort)
        want = [g for g, k in enumerate(ks) if k > 0]
        t = dict(zip(want, _kth_keys(comm, [coord_keys[g] for g in want], [ks[g] for g in want])))
        below = comm.allreduce(np.array([float(np.count_nonzero(coord_keys[g] < np.int64(t[g]))) for g in want]))
        at = [split[g][0][coord_keys[g] == np.int64(t[g])] for g in want]
        id_limit = dict(zip(want, _kth_keys(comm, [ids[a] for a in at], [ks[g] - int(b) for g, b in zip(want, below)])))
        lefts = []
        for g, (idx, _, _, _) in enumerate(split):
            if g in t:
                ck = coord_keys[g]
                left = (ck < np.int64(t[g])) | ((ck == np.int64(t[g])) & (ids[idx] <= id_limit[g]))
            else:
                left = np.zeros(idx.size, dtype=bool)
            lefts.append(left)
        near = []
        for g, (idx, _, _, _) in enumerate(split):
            c = x[idx, axes[g]]
            lo_part, hi_part = c[lefts[g]], c[~lefts[g]]
            near += [-lo_part.max() if lo_part.size else np.inf, hi_part.min() if hi_part.size else np.inf]
        near = comm.allreduce(np.array(near), "min").reshape(-1, 2)
        nxt = []
        for g, (idx, first, count, box) in enumerate(split):
            left_max, right_min = -near[g, 0], near[g, 1]
            k, total = ks[g], int(sizes[g])
            if 0 < k < total:
                cut = 0.5 * (left_max + right_min)
            elif k == 0 and total:
                cut = right_min
            else:
                cut = left_max if total else 0.0
            half = count // 2
            lo_box, hi_box = box.copy(), box.copy()
            lo_box[1, axes[g]] = cut
            hi_box[0, axes[g]] = cut
            nxt.append((idx[lefts[g]], first, half, lo_box))
            nxt.append((idx[~lefts[g]], first + half, count - half, hi_box))
        level = nxt
    return labels, boxes


def locate(x: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The part (n,) int32 whose box holds each point of ``x`` (n, 3), the boxes of a bisection
    taken half-open (a point on a cut belongs to the upper side), so every point has exactly one."""
    out = np.full(x.shape[0], -1, dtype=np.int32)
    finite = np.isfinite(x.sum(axis=1))  # (the others, a superset of the points not finite, by the whole test)
    for r in range(boxes.shape[0]):
        # a finite point is inside the sides that are infinite: only the finite sides are tested
        inside = finite.copy()
        for a in range(3):
            lo, hi = boxes[r, 0, a], boxes[r, 1, a]
            if np.isfinite(lo):
                inside &= x[:, a] >= lo
            if np.isfinite(hi):
                inside &= x[:, a] < hi
        if not finite.all():
            odd = ~finite
            inside[odd] = np.all((x[odd] >= boxes[r, 0]) & ((x[odd] < boxes[r, 1]) | np.isposinf(boxes[r, 1])), axis=1)
        out[(out < 0) & inside] = r
    return out
