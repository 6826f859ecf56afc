"""The pairs of a swarm: required distances, pruning, separation normals, the seeded tie-break.

Every part of the controller speaks of pairs in one order, the upper triangle
``numpy.triu_indices(N, 1)``: back-ends get the pairs kept after pruning, the safety filter
the pairs that can fail, :func:`.safety.check_plan` a subset to check.

Many drones: with N above :data:`CANDIDATE_MIN_DRONES` nothing of shape (pairs, steps) is built
over all N (N - 1) / 2 pairs. :func:`candidate_pairs` finds, with a KD-tree on the drones'
positions, every pair whose centres are within r_k + r_l + R_k + R_l (+ an extra distance),
where R_k bounds how far drone k can move over the time considered: a pair farther apart can
never come within r_k + r_l (+ the extra) then, by the triangle inequality. Each user derives
its own R_k (:meth:`PairGeometry.kept`, :func:`.safety.plan_reach`) and runs its exact rule on
the candidates only: the same function on a subset that contains every pair it can flag.
"""

from __future__ import annotations

import numpy as np

__all__ = ['PairGeometry', 'CANDIDATE_MIN_DRONES', 'CANDIDATE_SLACK_M', 'candidate_pairs', 'pair_positions']

CANDIDATE_MIN_DRONES = 40
"""Above this many drones the pair computations that grow with the steps (pruning, the plan and step checks, the
closed-loop minima) go over the candidate pairs of :func:`candidate_pairs`; up to it over all pairs, as always
(small runs stay bit-identical). The two break even near N = 40: :func:`.safety.check_plan` of a random plan at
H = 5 took 1.9 ms over all pairs and 1.6 ms over candidates at N = 40, 20 and 2.6 ms at N = 100."""

CANDIDATE_SLACK_M = 1e-9
"""Distance [m] added to every candidate radius: covers the rounding of the tree's and numpy's distances
(coordinates within 10^6 m resolve 2e-10 m), so no pair at the bound is lost to it."""


def pair_positions(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """Positions of the pairs (i, j), i < j, in the order ``triu_indices(n, 1)``: i (2n - i - 1) / 2 + j - i - 1."""
    i = np.asarray(i, np.int64)
    return i * (2 * n - i - 1) // 2 + np.asarray(j, np.int64) - i - 1


def candidate_pairs(centres: np.ndarray, radii: np.ndarray, reach: np.ndarray, extra: float = 0.0) -> np.ndarray:
    """The pairs (M, 2), k < l, in ``triu_indices`` order, with ||c_k - c_l|| <= r_k + r_l + R_k + R_l + ``extra``.

    ``centres`` (N, 3) [m], ``radii`` r (N,) [m], ``reach`` R (N,) [m]: drone k stays within R_k of c_k.
    Then ||p_k - p_l|| >= ||c_k - c_l|| - R_k - R_l at every time, so every pair left out stays more
    than r_k + r_l + ``extra`` apart. A KD-tree (``scipy.spatial.cKDTree``) gives the pairs within the
    largest such radius, 2 max (r + R) + extra, and the exact rule keeps each pair's own; both with
    :data:`CANDIDATE_SLACK_M` to spare. O(N log N + M) time and memory, never the N (N - 1) / 2 pairs.
    Drones whose centre or reach is not finite have no bound and are in no pair (callers refuse
    non-finite plans on their own).
    """
    from scipy.spatial import cKDTree

    c = np.asarray(centres, float).reshape(-1, 3)
    bound = (np.asarray(radii, float) + np.asarray(reach, float)).reshape(-1)
    ok = np.flatnonzero(np.isfinite(bound) & np.all(np.isfinite(c), axis=1))
    if len(ok) < 2:
        return np.zeros((0, 2), np.int64)
    radius = 2.0 * float(bound[ok].max()) + float(extra) + CANDIDATE_SLACK_M
    found = cKDTree(c[ok]).query_pairs(radius * (1.0 + 1e-12), output_type='ndarray')
    if not len(found):
        return np.zeros((0, 2), np.int64)
    i, j = ok[found[:, 0]], ok[found[:, 1]]
    d = np.linalg.norm(c[i] - c[j], axis=1)
    keep = d <= bound[i] + bound[j] + float(extra) + CANDIDATE_SLACK_M
    i, j = i[keep], j[keep]
    order = np.argsort(pair_positions(i, j, len(c)), kind='stable')
    return np.stack([i[order], j[order]], axis=1)


class PairGeometry:
    """All pairs k < l of N drones with planning radii r [m] and a tie-break seed.

    Attributes
    ----------
    index : array (P, 2)
        The pairs (k, l), k < l, in ``triu_indices`` order; P = N (N - 1) / 2.
    need : array (P,)
        r_k + r_l [m].
    tilt_dirs : array (P, 3)
        A seeded random unit direction per pair (``numpy.random.default_rng(seed)``): the
        symmetry break of :meth:`normals` and the normal of coincident drones.
    """

    def __init__(self, radii: np.ndarray, seed: int):
        r = np.asarray(radii, float).reshape(-1)
        self.radii = r
        i, j = np.triu_indices(r.size, 1)
        self.index = np.stack([i, j], axis=1)
        self.need = r[i] + r[j]
        rng = np.random.default_rng(seed)
        w = rng.normal(size=(len(i), 3))
        self.tilt_dirs = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)

    def __len__(self) -> int:
        return len(self.index)

    def kept(self, states: np.ndarray, horizon: int, dt: float, u_max: float, margin_m: float = 0.0,
             extra_m: np.ndarray | None = None) -> np.ndarray:
        """Indices into all pairs that can come within r_k + r_l + ``margin_m`` (+ ``extra_m[k] + extra_m[l]``, an
        optional extra distance per drone [m], e.g. the stopping distances of :mod:`.speed_margin`) during
        ``horizon`` steps of ``dt`` [s].

        Under ||u|| <= u_max a drone stays within u_max (h dt)^2 / 2 of its free flight
        p + h dt v at step h (Section 3.1: p(h) - p_free(h) = dt^2 sum_j (h - j - 1/2) u_j), so
        a pair whose free-flight distance exceeds r_k + r_l + u_max (h dt)^2 at every step
        h = 1..H cannot touch within the horizon and is left out: the QP's solution cannot
        violate its true constraint. This contains the coarser speed rule (distance >
        r_k + r_l + 2 H dt v_max); for the paper's numbers (H = 5) it keeps pairs within
        2.75 m instead of 4.5 m of each other.

        With more than :data:`CANDIDATE_MIN_DRONES` drones the rule runs on candidates only
        (:func:`candidate_pairs`): ||free(h)|| >= ||c_k - c_l|| - h dt (||v_k|| + ||v_l||), so
        gap(h) >= ||c_k - c_l|| - rho_k - rho_l - r_k - r_l - margin with the reach
        rho_k = H dt ||v_k|| + u_max (H dt)^2 / 2 (h <= H; the acceleration term split between
        the two drones); a pair with ||c_k - c_l|| > r_k + r_l + rho_k + rho_l + margin + 1e-9
        has every gap above 1e-9 and is never kept. The same pairs, in the same order.
        """
        x = np.asarray(states, float)
        n = len(x)
        if n > CANDIDATE_MIN_DRONES:
            h_dt = dt * horizon
            rho = h_dt * np.linalg.norm(x[:, 3:], axis=1) + 0.5 * u_max * h_dt * h_dt
            if extra_m is not None:
                rho = rho + extra_m
            cand = candidate_pairs(x[:, :3], self.radii, rho, margin_m + 1e-9)
            pos = pair_positions(cand[:, 0], cand[:, 1], n)
            return pos[self._gaps(x, cand[:, 0], cand[:, 1], pos, horizon, dt, u_max, margin_m, extra_m) <= 1e-9]
        i, j = self.index[:, 0], self.index[:, 1]
        return np.flatnonzero(self._gaps(x, i, j, slice(None), horizon, dt, u_max, margin_m, extra_m) <= 1e-9)

    def _gaps(self, x, i, j, pos, horizon, dt, u_max, margin_m, extra_m=None):
        """Smallest gap over the horizon of the pairs (i, j) at positions ``pos`` (:meth:`kept`) [m]."""
        hdt = dt * np.arange(1, horizon + 1)
        rel = x[i, None, :3] - x[j, None, :3] + hdt[None, :, None] * (x[i, None, 3:] - x[j, None, 3:])
        gap = np.linalg.norm(rel, axis=-1) - u_max * hdt[None, :] ** 2 - self.need[pos, None] - margin_m
        if extra_m is not None:
            gap = gap - (extra_m[i] + extra_m[j])[:, None]
        return gap.min(axis=1, initial=np.inf)

    def normals(self, plan_positions: np.ndarray, pair_idx: np.ndarray, symmetry_break: float,
                need: np.ndarray | None = None, goals: np.ndarray | None = None) -> np.ndarray:
        """Unit separation normals (P, H, 3) around planned positions (N, H, 3) [m], tilted for the symmetry break.

        n = (p_hat_k - p_hat_l) / ||.||, rotated toward the pair's fixed seeded direction
        e (made perpendicular to n) by alpha = min(symmetry_break, acos(d / ||dp_hat||)) [rad]
        (d: ``need`` (P,), the distance the pairs are planned at, default r_k + r_l),
        so the linearisation point stays feasible. Any unit normal keeps the half-space
        n . (p_k - p_l) >= d inside the true separation constraint ||p_k - p_l|| >= d
        (Cauchy-Schwarz).

        With ``goals`` (N, 3) [m] the tilt never shuts the goals out where the untilted normal lets them in:
        with D = g_k - g_l, a = n . D >= d and b = e . D, the tilted normal's n(alpha) . D = a cos(alpha) +
        b sin(alpha) = R cos(alpha - phi) (R = ||(a, b)||, phi = atan2(b, a)) stays >= d for alpha <= phi +
        acos(d / R), which is >= 0 because alpha = 0 admits D. Without this cap a tilt of 0.6 rad held pairs of
        the default swap off their goals (n . D 1.75-2.00 m against d = 2.02 m at goals 2.21-2.40 m apart): the
        swarm stopped short and the run ended in deadlock. Where the untilted normal already excludes the goals
        (a swap, before the pair has passed) the tilt is left as it is: it is what breaks the symmetry there.
        """
        pr = self.index[pair_idx]
        dp = plan_positions[pr[:, 0]] - plan_positions[pr[:, 1]]            # (P, H, 3)
        dist = np.linalg.norm(dp, axis=-1, keepdims=True)
        w = np.broadcast_to(self.tilt_dirs[pair_idx][:, None, :], dp.shape)
        n = np.where(dist > 1e-9, dp / np.maximum(dist, 1e-12), w)
        if symmetry_break > 0:
            e = w - np.sum(w * n, axis=-1, keepdims=True) * n
            e_norm = np.linalg.norm(e, axis=-1, keepdims=True)
            e = np.where(e_norm > 1e-9, e / np.maximum(e_norm, 1e-12), 0.0)
            need = (self.need[pair_idx] if need is None else np.asarray(need, float))[:, None, None]
            alpha = np.minimum(symmetry_break, np.arccos(np.clip(need / np.maximum(dist, 1e-12), 0.0, 1.0)))
            if goals is not None:
                g = np.asarray(goals, float)
                dg = (g[pr[:, 0]] - g[pr[:, 1]])[:, None, :]                       # (P, 1, 3)
                a = np.sum(n * dg, axis=-1, keepdims=True)
                b = np.sum(e * dg, axis=-1, keepdims=True)
                big_r = np.hypot(a, b)
                cap = np.arctan2(b, a) + np.arccos(np.clip(need / np.maximum(big_r, 1e-12), -1.0, 1.0))
                alpha = np.where(a >= need, np.minimum(alpha, np.maximum(cap, 0.0)), alpha)
            n = np.cos(alpha) * n + np.sin(alpha) * e
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return n
