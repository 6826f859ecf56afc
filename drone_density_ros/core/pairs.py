"""The pairs of a swarm: required distances, pruning, separation normals, the seeded tie-break.

Every part of the controller speaks of pairs in one order, the upper triangle
``numpy.triu_indices(N, 1)``: back-ends get the pairs kept after pruning, the safety filter
the pairs that can fail, :func:`.safety.check_plan` a subset to check.
"""

from __future__ import annotations

import numpy as np

__all__ = ['PairGeometry']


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
        i, j = np.triu_indices(r.size, 1)
        self.index = np.stack([i, j], axis=1)
        self.need = r[i] + r[j]
        rng = np.random.default_rng(seed)
        w = rng.normal(size=(len(i), 3))
        self.tilt_dirs = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)

    def __len__(self) -> int:
        return len(self.index)

    def kept(self, states: np.ndarray, horizon: int, dt: float, u_max: float, margin_m: float = 0.0) -> np.ndarray:
        """Indices into all pairs that can come within r_k + r_l + ``margin_m`` during ``horizon`` steps of ``dt`` [s].

        Under ||u|| <= u_max a drone stays within u_max (h dt)^2 / 2 of its free flight
        p + h dt v at step h (Section 3.1: p(h) - p_free(h) = dt^2 sum_j (h - j - 1/2) u_j), so
        a pair whose free-flight distance exceeds r_k + r_l + u_max (h dt)^2 at every step
        h = 1..H cannot touch within the horizon and is left out: the QP's solution cannot
        violate its true constraint. This contains the coarser speed rule (distance >
        r_k + r_l + 2 H dt v_max); for the paper's numbers (H = 5) it keeps pairs within
        2.75 m instead of 4.5 m of each other.
        """
        x = np.asarray(states, float)
        i, j = self.index[:, 0], self.index[:, 1]
        hdt = dt * np.arange(1, horizon + 1)
        rel = x[i, None, :3] - x[j, None, :3] + hdt[None, :, None] * (x[i, None, 3:] - x[j, None, 3:])
        gap = np.linalg.norm(rel, axis=-1) - u_max * hdt[None, :] ** 2 - self.need[:, None] - margin_m
        return np.flatnonzero(gap.min(axis=1, initial=np.inf) <= 1e-9)

    def normals(self, plan_positions: np.ndarray, pair_idx: np.ndarray, symmetry_break: float,
                need: np.ndarray | None = None) -> np.ndarray:
        """Unit separation normals (P, H, 3) around planned positions (N, H, 3) [m], tilted for the symmetry break.

        n = (p_hat_k - p_hat_l) / ||.||, rotated toward the pair's fixed seeded direction
        e (made perpendicular to n) by alpha = min(symmetry_break, acos(d / ||dp_hat||)) [rad]
        (d: ``need`` (P,), the distance the pairs are planned at, default r_k + r_l),
        so the linearisation point stays feasible. Any unit normal keeps the half-space
        n . (p_k - p_l) >= d inside the true separation constraint ||p_k - p_l|| >= d
        (Cauchy-Schwarz).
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
            n = np.cos(alpha) * n + np.sin(alpha) * e
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return n
