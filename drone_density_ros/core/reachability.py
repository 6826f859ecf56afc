"""Geometric reachability of a swap: pairs of drones that no controller can bring to their goals.

Two drones k, l with safety radii r_k, r_l in a box airspace have centres in the boxes
C_k = [lo + r_k, hi - r_k] and C_l (per axis), and must keep |p_k - p_l| >= rho = r_k + r_l.
Their joint configurations {(p_k, p_l)} project onto the difference d = p_k - p_l, which lives in

    D = C_k - C_l minus the open ball B(0, rho),   C_k - C_l = prod_a [-w_a, w_a],
    w_a = (hi_a - lo_a) - r_k - r_l   (the Minkowski difference of the two boxes, symmetric).

The fibre over each d, {p_l in C_l : p_l + d in C_k}, is a box (convex, non-empty exactly for
d in C_k - C_l) that moves continuously with d, so a path of the pair lifts from any path of d and
projects to one: **the pair can go from its start to its goal iff d_start and d_goal lie in the same
path component of D** (necessary for the whole swarm: a motion of all drones moves every pair).

Components of D. Each closed octant of the box, O_s = D ∩ {s_a d_a >= 0} (signs s in {+1, -1}^3),
is star-shaped about its corner c_s = (s_a w_a): moving from a point of O_s toward c_s increases
every |d_a|, so |d| never decreases and the segment stays outside the ball. So O_s is connected,
and non-empty iff |w| >= rho (then D is non-empty). Two octants that differ in the sign of axis a
meet on the plane d_a = 0, inside D where sum_{b != a} d_b^2 >= rho^2 with |d_b| <= w_b: somewhere
iff sum_{b != a} w_b^2 >= rho^2. Octants that differ in two or three signs meet only through such
planes or the axes (a subset). So the components of D are those of the cube graph on the 8 octants
with the edges of the axes a where sum_{b != a} w_b^2 >= rho^2: all 8 connected when two or more
axes pass, 2, 4 or 8 classes otherwise (e.g. two r = 1.5 m drones in [0, 5]^3: w = 2 m per axis,
rho = 3 m, 2^2 + 2^2 = 8 < 9: no axis passes, 8 disconnected corners, and an antipodal swap, which
needs every sign of d to flip, is impossible). Two octants are thus in one component iff they differ
only in the signs of passing axes: a point's class is its sign vector on the other axes. (No point of
D has d_a = 0 on an axis that does not pass: that point would make it pass.)

A sphere airspace (centres in a ball of radius R - r_k): C_k - C_l is a ball of radius
2R - r_k - r_l, and D a spherical shell, connected whenever non-empty: no pair is unreachable.
"""

from __future__ import annotations

import numpy as np

from .domain import Box, Domain

__all__ = ['unreachable_pairs', 'unreachable_reason']


def _classes(width: np.ndarray, rho: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Class labels (P,) of the differences d (P, 3) [m] in D for boxes of half-widths ``width`` (P, 3) [m] and
    distances ``rho`` (P,) [m] (module docstring): the sign vector with the signs of passing axes dropped.
    """
    passing = (np.sum(width * width, axis=1, keepdims=True) - width * width) >= rho[:, None] ** 2   # (P, 3)
    signs = np.where(d >= 0.0, 1, 0)
    signs = np.where(passing, 0, signs)                     # a passing axis joins its two octants
    return signs @ np.array([1, 2, 4])


def unreachable_pairs(domain: Domain, radii: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> list[tuple[int, int]]:
    """Pairs (k, l), k < l, that cannot go from ``starts`` (N, 3) to ``goals`` (N, 3) [m; world] in any motion that
    keeps them r_k + r_l apart with their balls inside ``domain`` (module docstring). Only boxes have such pairs.

    Cheap for any N: only pairs of drones whose box of differences has an axis that does not pass are looked at,
    and with equal radii that is decided once for all pairs.
    """
    if not isinstance(domain, Box):
        return []
    r = np.asarray(radii, float).reshape(-1)
    x0 = np.asarray(starts, float).reshape(-1, 3)
    x1 = np.asarray(goals, float).reshape(-1, 3)
    sides = np.asarray(domain.sides, float)
    # an axis can fail only where two of the sides less r_k + r_l fall short of r_k + r_l: rho^2 > w_b^2 + w_c^2
    rho_max = 2.0 * float(r.max()) if r.size else 0.0
    w_min = np.sort(sides - rho_max)[:2]
    if r.size < 2 or (np.all(w_min > 0) and float(np.sum(w_min ** 2)) >= rho_max ** 2):
        return []
    i, j = np.triu_indices(len(r), 1)
    rho = r[i] + r[j]
    width = np.maximum(sides[None, :] - rho[:, None], 0.0)
    diff0, diff1 = x0[i] - x0[j], x1[i] - x1[j]
    bad = _classes(width, rho, diff0) != _classes(width, rho, diff1)
    return [(int(a), int(b)) for a, b in zip(i[bad], j[bad])]


def unreachable_reason(domain: Domain, radii: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> str | None:
    """One line saying why the goals cannot be reached from the starts, or None when geometry does not forbid it."""
    bad = unreachable_pairs(domain, radii, starts, goals)
    if not bad:
        return None
    k, l = bad[0]
    r = np.asarray(radii, float).reshape(-1)
    rho = r[k] + r[l]
    w = np.asarray(domain.sides, float) - rho
    more = f' (and {len(bad) - 1} more pairs)' if len(bad) > 1 else ''
    return (f'drones {k} and {l} (r = {r[k]:g} m, {r[l]:g} m) cannot exchange places in this airspace: their centres\' '
            f'difference lives in a box of half-widths {np.round(w, 3).tolist()} m outside a ball of radius {rho:g} m, '
            f'which splits into disconnected regions, and start and goal are in different ones{more}')
