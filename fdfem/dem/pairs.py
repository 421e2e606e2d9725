"""Broad phase: the Verlet list of body pairs that may touch.

Pairs closer than R_i + R_j + skin, built with a cell list (counting sort by cell;
cost linear in N), rebuilt when a body has moved by more than skin/2 since the last
build.  The list is sorted by (i, j), so the contact histories (eqs. 8-9) of pairs
that stay in the list are carried over by a merge of two sorted lists.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["build_pairs", "merge_history", "needs_rebuild"]


@numba.njit(cache=True)
def build_pairs(pos, radius, select, skin, pair_i, pair_j, first=0, stop=-1):
    """Verlet list of selected bodies i < j with |x_i - x_j| < R_i + R_j + skin, sorted
    by (i, j), via a cell list; only the pairs with a body in [first, stop) (stop < 0:
    every pair), the share of one rank.  Returns the number of pairs; if it exceeds the
    arrays' length nothing beyond it is written and the caller must grow them and call
    again."""
    n = pos.shape[0]
    cap = pair_i.shape[0]
    stop = n if stop < 0 else stop
    rmax = 0.0
    for b in range(n):
        if select[b]:
            rmax = max(rmax, radius[b])
    cell = 2.0 * rmax + skin
    # only the bodies within a pair's reach of the box of those in [first, stop) can be
    # in one of its pairs: a rank of a split bins and searches those alone (serially:
    # all selected bodies)
    near_lo = np.full(3, np.inf)
    near_hi = np.full(3, -np.inf)
    for b in range(first, stop):
        if select[b]:
            for a in range(3):
                near_lo[a] = min(near_lo[a], pos[b, a] - cell)
                near_hi[a] = max(near_hi[a], pos[b, a] + cell)
    binned = np.zeros(n, np.bool_)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    m = 0
    for b in range(n):
        if select[b] and (near_lo[0] <= pos[b, 0] <= near_hi[0] and near_lo[1] <= pos[b, 1] <= near_hi[1]
                          and near_lo[2] <= pos[b, 2] <= near_hi[2]):
            binned[b] = True
            m += 1
            for a in range(3):
                lo[a] = min(lo[a], pos[b, a])
                hi[a] = max(hi[a], pos[b, a])
    if m < 2:
        return 0
    dims = np.empty(3, np.int64)
    while True:
        total = 1
        for a in range(3):
            dims[a] = int((hi[a] - lo[a]) / cell) + 1
            total *= dims[a]
        if total <= 4 * m + 64:
            break
        cell *= 1.26
    head = np.zeros(total + 1, np.int64)
    cid = np.empty(n, np.int64)
    for b in range(n):
        if binned[b]:
            cx = min(int((pos[b, 0] - lo[0]) / cell), dims[0] - 1)
            cy = min(int((pos[b, 1] - lo[1]) / cell), dims[1] - 1)
            cz = min(int((pos[b, 2] - lo[2]) / cell), dims[2] - 1)
            c = (cx * dims[1] + cy) * dims[2] + cz
            cid[b] = c
            head[c + 1] += 1
    for c in range(total):
        head[c + 1] += head[c]
    order = np.empty(m, np.int64)
    fill = head[:-1].copy()
    for b in range(n):  # bodies in increasing index within each cell
        if binned[b]:
            order[fill[cid[b]]] = b
            fill[cid[b]] += 1
    count = 0
    for i in range(stop):
        if not binned[i]:
            continue
        c = cid[i]
        cz = c % dims[2]
        cy = (c // dims[2]) % dims[1]
        cx = c // (dims[1] * dims[2])
        start = count
        for dx in range(-1, 2):
            x = cx + dx
            if x < 0 or x >= dims[0]:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= dims[1]:
                    continue
                for dz in range(-1, 2):
                    z = cz + dz
                    if z < 0 or z >= dims[2]:
                        continue
                    cc = (x * dims[1] + y) * dims[2] + z
                    for k in range(head[cc], head[cc + 1]):
                        j = order[k]
                        if j <= i or (i < first and (j < first or j >= stop)):
                            continue
                        r = radius[i] + radius[j] + skin
                        d0 = pos[j, 0] - pos[i, 0]
                        d1 = pos[j, 1] - pos[i, 1]
                        d2 = pos[j, 2] - pos[i, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r * r:
                            if count < cap:
                                pair_i[count] = i
                                pair_j[count] = j
                            count += 1
        if count <= cap:  # insertion sort of this body's partners
            for a in range(start + 1, count):
                v = pair_j[a]
                b2 = a - 1
                while b2 >= start and pair_j[b2] > v:
                    pair_j[b2 + 1] = pair_j[b2]
                    b2 -= 1
                pair_j[b2 + 1] = v
    return count


@numba.njit(cache=True)
def merge_history(old_i, old_j, old_h, n_old, new_i, new_j, new_h, n_new):
    """Copy the history of pairs present in both (i, j)-sorted lists; zero the rest."""
    k = 0
    for p in range(n_new):
        i, j = new_i[p], new_j[p]
        while k < n_old and (old_i[k] < i or (old_i[k] == i and old_j[k] < j)):
            k += 1
        if k < n_old and old_i[k] == i and old_j[k] == j:
            for a in range(new_h.shape[1]):
                new_h[p, a] = old_h[k, a]
        else:
            for a in range(new_h.shape[1]):
                new_h[p, a] = 0.0


@numba.njit(cache=True)
def needs_rebuild(pos, ref_pos, select, skin):
    """True if a selected body has moved by more than skin/2 since the list was built
    at ``ref_pos`` (then a pair may have come closer than R_i + R_j)."""
    lim = (0.5 * skin) ** 2
    for b in range(pos.shape[0]):
        if select[b]:
            d = ((pos[b, 0] - ref_pos[b, 0]) ** 2 + (pos[b, 1] - ref_pos[b, 1]) ** 2
                 + (pos[b, 2] - ref_pos[b, 2]) ** 2)
            if d > lim:
                return True
    return False
