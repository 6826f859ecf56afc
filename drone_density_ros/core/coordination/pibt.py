"""The configuration generator of :mod:`.lacam` compiled: the move rule's verdict, each drone's candidate vertices, and
PIBT's successor of a configuration under LaCAM's constraints.

This is the inner loop of the coordination layer's search: a successor asks the move rule (:mod:`.lacam`'s module
docstring) some N x 27 x N times, and in Python (numpy calls on a few entries each, a memo of verdicts) a failing
search of 16 drones took 20-40 ms a successor, 25 min a full budget (the capacity experiment's frontier). Compiled
with numba, the same verdicts and the same choices, in the same order, cost well under a millisecond a successor.

**The verdict** (:func:`move_valid`): drones a: a0 -> a1 and b: b0 -> b1 [m], flown straight in the same time,
keep min_t |d(t)| >= min(need, |d0|) - 1e-9 m (the closest point of the relative segment to the origin), and when
both move also (a first, then b: a's segment that far from b's start and b's segment from a's end) or (b first,
then a) or the two segments that far apart (Ericson, Real-Time Collision Detection 5.1.9). The arithmetic is
numpy's, operation for operation (:func:`..segments.origin_distance`, :func:`..segments.segment_distances`: sums
of three terms left to right, einsum's dot products as (x0 y0 + x2 y2) + x1 y1), so a verdict is the numpy
formula's bit for bit; the test suite checks it against that formula on random and on knife-edge pairs.

**The generator** (:func:`successor`) is :mod:`.lacam`'s PIBT for large agents: the constrained drones take their
vertices (each checked against those already assigned) and push the unassigned drones their move conflicts with;
then every unassigned drone in priority order runs PIBT: its candidates (shortest remaining path first, seeded
ties) that are valid against every assigned drone, tried in order; a candidate whose move conflicts with an
unassigned drone staying put makes that drone move first (priority inheritance, recursively), and on failure the
branch's assignments are undone. ``calls_per_successor`` PIBT calls bound a successor (the budget: no successor).

Arrays: points (V, 3) [m], neighbours in CSR form (``neighbour_start`` (V + 1,), ``neighbour_index``; sorted per
vertex), ``owner`` (V,) (-1: any drone), ``dist`` (N, V) path length to each drone's goal [m], ``tie`` (N, V) the
seeded tie-breaks, ``need`` (N, N) [m]. Plain numba on numpy arrays, no ROS.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ['MOVE_TOL_M', 'CandidateCache', 'move_valid', 'moves_valid', 'successor', 'candidates']

MOVE_TOL_M = 1e-9
"""Slack of the move rule [m]: a pair exactly at its required distance keeps it."""

_EPS = 1e-12        # segments.segment_distances' threshold of a degenerate (point) segment


@njit(cache=True, nogil=True)
def _clip01(s: float) -> float:
    return min(max(s, 0.0), 1.0)


@njit(cache=True, nogil=True)
def _origin_distance(px: float, py: float, pz: float, qx: float, qy: float, qz: float) -> float:
    """dist(0, segment [p, q]) [m] (:func:`..segments.origin_distance`, the same operations)."""
    ex, ey, ez = qx - px, qy - py, qz - pz
    ee = (ex * ex + ey * ey) + ez * ez
    s = _clip01(-((px * ex + py * ey) + pz * ez) / (ee if ee > 0 else 1.0))
    cx, cy, cz = px + s * ex, py + s * ey, pz + s * ez
    return math.sqrt((cx * cx + cy * cy) + cz * cz)


@njit(cache=True, nogil=True)
def _dot(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    """The three-term dot product as numpy's einsum sums it (two accumulators: x0 y0 + x2 y2, then + x1 y1)."""
    return (ax * bx + az * bz) + ay * by


@njit(cache=True, nogil=True)
def _segment_distance(a0, a1, b0, b1) -> float:
    """Minimum distance between segments [a0, a1] and [b0, b1] [m] (:func:`..segments.segment_distances`)."""
    d1x, d1y, d1z = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
    d2x, d2y, d2z = b1[0] - b0[0], b1[1] - b0[1], b1[2] - b0[2]
    rx, ry, rz = a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2]
    a = _dot(d1x, d1y, d1z, d1x, d1y, d1z)
    e = _dot(d2x, d2y, d2z, d2x, d2y, d2z)
    f = _dot(d2x, d2y, d2z, rx, ry, rz)
    c = _dot(d1x, d1y, d1z, rx, ry, rz)
    b = _dot(d1x, d1y, d1z, d2x, d2y, d2z)
    denom = a * e - b * b
    s = _clip01((b * f - c * e) / denom) if denom > _EPS else 0.0
    if e <= _EPS:
        s = _clip01(-c / (a if a > _EPS else 1.0))
    if a <= _EPS:
        s = 0.0
    t = (b * s + f) / e if e > _EPS else 0.0
    t_cl = _clip01(t)
    if t != t_cl:
        s = _clip01((t_cl * b - c) / a) if a > _EPS else 0.0
    cx = (rx + d1x * s) - d2x * t_cl
    cy = (ry + d1y * s) - d2y * t_cl
    cz = (rz + d1z * s) - d2z * t_cl
    return math.sqrt((cx * cx + cy * cy) + cz * cz)


@njit(cache=True, nogil=True)
def move_valid(a0, a1, b0, b1, need: float) -> bool:
    """The move rule (module docstring) for a: a0 -> a1, b: b0 -> b1 (3,) [m] at ``need`` [m]."""
    dx, dy, dz = a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2]
    start = math.sqrt((dx * dx + dy * dy) + dz * dz)
    nb = min(need, start) - MOVE_TOL_M
    qx = (dx + (a1[0] - a0[0])) - (b1[0] - b0[0])
    qy = (dy + (a1[1] - a0[1])) - (b1[1] - b0[1])
    qz = (dz + (a1[2] - a0[2])) - (b1[2] - b0[2])
    if not _origin_distance(dx, dy, dz, qx, qy, qz) >= nb:
        return False
    a_moves = a1[0] != a0[0] or a1[1] != a0[1] or a1[2] != a0[2]
    b_moves = b1[0] != b0[0] or b1[1] != b0[1] or b1[2] != b0[2]
    if not (a_moves and b_moves):
        return True
    # a first: a's segment clear of b at its start, then b's segment clear of a at its end (and b first alike);
    # the distance of point q to segment [p0, p1] is origin_distance(p0 - q, p1 - q)
    if _origin_distance(a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2],
                        a1[0] - b0[0], a1[1] - b0[1], a1[2] - b0[2]) >= nb and \
            _origin_distance(b0[0] - a1[0], b0[1] - a1[1], b0[2] - a1[2],
                             b1[0] - a1[0], b1[1] - a1[1], b1[2] - a1[2]) >= nb:
        return True
    if _origin_distance(b0[0] - a0[0], b0[1] - a0[1], b0[2] - a0[2],
                        b1[0] - a0[0], b1[1] - a0[1], b1[2] - a0[2]) >= nb and \
            _origin_distance(a0[0] - b1[0], a0[1] - b1[1], a0[2] - b1[2],
                             a1[0] - b1[0], a1[1] - b1[1], a1[2] - b1[2]) >= nb:
        return True
    return _segment_distance(a0, a1, b0, b1) >= nb


@njit(cache=True, nogil=True)
def moves_valid(a0, a1, b0, b1, need):
    """:func:`move_valid` of each row of (M, 3) arrays [m] at ``need`` (M,) [m]: bool (M,)."""
    out = np.empty(a0.shape[0], np.bool_)
    for m in range(a0.shape[0]):
        out[m] = move_valid(a0[m], a1[m], b0[m], b1[m], need[m])
    return out


class CandidateCache:
    """Each drone's candidate vertices from each vertex, computed when first asked (:func:`candidates`):
    ``order`` (N, V, max degree + 1) and ``count`` (N, V), -1 until computed.
    """

    def __init__(self, drones: int, vertices: int, max_degree: int):
        self.order = np.empty((drones, vertices, max_degree + 1), np.int64)
        self.count = np.full((drones, vertices), -1, np.int64)


@njit(cache=True, nogil=True)
def candidates(i, v, neighbour_start, neighbour_index, owner, dist, tie, order, count):
    """Vertices drone i may take from v (its usable neighbours and v itself), best first: shortest remaining path,
    seeded ties, a stable sort; only those from which its goal is reachable. Fills ``order[i, v]``, ``count[i, v]``
    on the first call; returns the array of them.
    """
    if count[i, v] < 0:
        lo, hi = neighbour_start[v], neighbour_start[v + 1]
        nb = np.empty(hi - lo + 1, np.int64)
        k = 0
        for p in range(lo, hi):
            u = neighbour_index[p]
            if owner[u] < 0 or owner[u] == i:
                nb[k] = u
                k += 1
        nb[k] = v
        k += 1
        nb = nb[:k]
        key = np.empty(k)
        for p in range(k):
            key[p] = dist[i, nb[p]] + tie[i, nb[p]]
        ranked = nb[np.argsort(key, kind='mergesort')]
        kept = 0
        for p in range(k):
            if np.isfinite(dist[i, ranked[p]]):
                order[i, v, kept] = ranked[p]
                kept += 1
        count[i, v] = kept
    return order[i, v, :count[i, v]]


@njit(cache=True, nogil=True)
def _pibt(i, frm, to, x, neighbour_start, neighbour_index, owner, dist, tie, need, order, count, budget):
    """PIBT for drone i (module docstring); ``budget`` = [calls so far, calls allowed, 1 once exceeded]."""
    budget[0] += 1
    if budget[0] > budget[1]:
        budget[2] = 1
        return False
    n = frm.shape[0]
    v = frm[i]
    cands = candidates(i, v, neighbour_start, neighbour_index, owner, dist, tie, order, count)
    free = np.empty(n, np.int64)            # unassigned drones but i, as at the call
    nfree = 0
    for j in range(n):
        if to[j] < 0 and j != i:
            free[nfree] = j
            nfree += 1
    saved = to.copy()
    for c in range(cands.shape[0]):
        u = cands[c]
        ok = True
        for j in range(n):                  # valid against every assigned drone's move
            if saved[j] >= 0 and not move_valid(x[v], x[u], x[frm[j]], x[saved[j]], need[i, j]):
                ok = False
                break
        if not ok:
            continue
        to[i] = u
        for f in range(nfree):              # push the unassigned drones this move conflicts with if they stay
            k = free[f]
            if move_valid(x[v], x[u], x[frm[k]], x[frm[k]], need[i, k]):
                continue
            if to[k] >= 0:                  # moved by an earlier push's recursion: still compatible?
                if not move_valid(x[v], x[u], x[frm[k]], x[to[k]], need[i, k]):
                    ok = False
                    break
            elif not _pibt(k, frm, to, x, neighbour_start, neighbour_index, owner, dist, tie, need, order, count,
                           budget):
                ok = False
                break
        if ok:
            return True
        if budget[2]:
            return False
        to[:] = saved
    return False


@njit(cache=True, nogil=True)
def successor(frm, priority, constrained, constrained_to, x, neighbour_start, neighbour_index, owner, dist, tie,
              need, order, count, calls_per_successor):
    """The next configuration (N,) from ``frm`` (N,) with drone ``constrained[k]`` sent to ``constrained_to[k]``,
    the others by PIBT in ``priority`` order (module docstring); (found, configuration).
    """
    n = frm.shape[0]
    to = np.full(n, -1, np.int64)
    budget = np.array([0, calls_per_successor, 0], np.int64)
    for k in range(constrained.shape[0]):
        i, u = constrained[k], constrained_to[k]
        for j in range(n):
            if to[j] >= 0 and not move_valid(x[frm[i]], x[u], x[frm[j]], x[to[j]], need[i, j]):
                return False, to
        to[i] = u
    # a constrained move pushes the unconstrained drones whose staying it conflicts with (as PIBT does)
    blocked = np.empty(n, np.int64)
    for k in range(constrained.shape[0]):
        i, u = constrained[k], constrained_to[k]
        v = frm[i]
        nblocked = 0
        for j in range(n):
            if to[j] < 0 and not move_valid(x[v], x[u], x[frm[j]], x[frm[j]], need[i, j]):
                blocked[nblocked] = j
                nblocked += 1
        for b in range(nblocked):
            j = blocked[b]
            if to[j] >= 0:
                if not move_valid(x[v], x[u], x[frm[j]], x[to[j]], need[i, j]):
                    return False, to
            elif not _pibt(j, frm, to, x, neighbour_start, neighbour_index, owner, dist, tie, need, order, count,
                           budget):
                return False, to
    for p in range(n):
        i = priority[p]
        if to[i] < 0 and not _pibt(i, frm, to, x, neighbour_start, neighbour_index, owner, dist, tie, need, order,
                                   count, budget):
            return False, to
    return True, to
