"""The ``distributed`` back-end: every drone plans against its neighbours' last plans (the paper's "distributed
but information-equivalent MPC").

Each drone k solves its own QP over its own inputs only: the cost of Section 3.2 for drone k,
its limits and the airspace, and, for every neighbour l (a kept pair, :meth:`..pairs.PairGeometry.kept`),
a half-space computed from the *last* plans of both, p_hat: in the first round the previous tick's
certified motion shifted by one step (:meth:`..controller.Tick.shifted_backup`: its first input,
then its verified stop; what each drone broadcast and is committed to), else the warm start. With the unit normal n(h) of
p_hat_k(h) - p_hat_l(h) (tilted by ``symmetry_break``, as the ``fast`` back-end does) and the
midpoint m(h) = (p_hat_k(h) + p_hat_l(h)) / 2, drone k keeps to its side of the plane through
m(h), half the pair's distance d_kl away,

    n(h) . p_k(h) >= n(h) . m(h) + e(h) / 2,        and drone l:   -n(h) . p_l(h) >= -n(h) . m(h) + e(h) / 2,

with e(h) = min(d_kl, n(h) . (p_hat_k(h) - p_hat_l(h))): the pair's distance, or what the last
plans keep along n where that is less (after a fallback), so that each drone's last plan meets
its planes and no drone's problem is infeasible for them alone. Both together give
n(h) . (p_k(h) - p_l(h)) >= e(h), hence ||p_k(h) - p_l(h)|| >= d_kl wherever the last plans had it: the
plans the drones choose *independently* are jointly separated at the samples, the same inner
approximation the joint convexified QP uses, with no exchange during the solve. Where the last plans
keep every pair at r_k + r_l at every step, e(h) >= r_k + r_l and the combined plan passes the check
at every sample: the certified motion does (verified at r_k + r_l, and the drones flew its first
input), the nominal plan shifted does not: its appended step is braking nobody checked, and there the
planes admitted pairs closer than r_k + r_l, so the combined plan failed the check and the filter fell
back in every other tick (15 of 40 ticks at N = 25, random; 0 with the certified motion, measured
2026-12-24). The second round's last plans are the first round's combined plan, separated so too (Jacobi order:
every drone uses the others' plans of the previous round; the separating planes are a
buffered Voronoi partition of the last plans). A second round (``max_sqp_iterations``)
re-linearises around the combined new plans, as the SQP does.

The N problems are independent, so their QP is block-diagonal; it is solved as one batched
interior point (:class:`..qp.StructuredQP` with one-drone rows only; the Newton matrix is
factored per drone, :class:`..qp.linalg.BlockCholesky`): running them on N computers would
give the same plans. The joint safety filter certifies the combined plan exactly as for
every back-end (check in continuous time, verified stop), so safety is that of the package.
"""

from __future__ import annotations

import numpy as np

from . import Proposal
from .sqp import convexified_rounds

__all__ = ['DistributedBackend', 'PLANE_SLACK_M']

PLANE_SLACK_M = 2e-5
"""Each plane is moved this much [m] toward its drone, so that a last plan on it lies strictly inside even with the
QP's own 1e-5 m safety margin on every row (a problem without interior, e.g. drones at rest pressed together, is
reported infeasible by the interior point); the pair's planned distance (centimetres above r_k + r_l) is 4e-5 m less,
the checks keep r_k + r_l."""


class DistributedBackend:
    """Per-drone QPs against the neighbours' last plans (see the module docstring)."""

    def __init__(self, problem, settings, pairs):
        from ..qp import StructuredQP

        self.problem, self.settings, self.pairs = problem, settings, pairs
        self.qp = StructuredQP(problem)

    def reset(self) -> None:
        """Forget the QP's warm start."""
        self.qp.reset()

    def planes(self, lin: np.ndarray, kept: np.ndarray, need: np.ndarray, goals: np.ndarray | None = None):
        """One-drone rows (drone, normal (H, 3), bound (H,)) of the kept pairs around the plans ``lin`` (N, H, 3) [m]:
        two rows per pair, each drone on its side of the plane through the midpoint (module docstring).
        """
        pr = self.pairs.index[kept]
        n = self.pairs.normals(lin, kept, self.settings.symmetry_break, need, goals)   # (P, H, 3), from l to k
        mid = 0.5 * (lin[pr[:, 0]] + lin[pr[:, 1]])
        nm = np.sum(n * mid, axis=-1)                                                    # (P, H)
        # half the pair's distance, or half what the last plans keep along n where that is less: each drone's
        # last plan then satisfies its planes, so no drone's problem is infeasible for the planes alone
        gap = np.sum(n * (lin[pr[:, 0]] - lin[pr[:, 1]]), axis=-1)
        half = 0.5 * np.minimum(need[:, None], np.maximum(gap, 0.0)) - PLANE_SLACK_M
        drones = np.concatenate([pr[:, 0], pr[:, 1]])
        normals = np.concatenate([n, -n])
        bounds = np.concatenate([nm + half, -nm + half])
        return drones, normals, bounds

    def propose(self, tick, guess: np.ndarray) -> Proposal:
        """Up to ``max_sqp_iterations`` rounds of the N per-drone QPs (module docstring)."""
        need = tick.planning_need[tick.kept]
        frozen = tick.frozen if tick.any_frozen else None
        no_pairs, no_normals = np.zeros((0, 2), int), np.zeros((0, self.problem.horizon, 3))

        def solve(lin):
            return self.qp.solve(tick.states, tick.goals, no_pairs, no_normals, None, frozen,
                                 obstacles=self.planes(lin, tick.kept, need, tick.goals), airspace_radii=tick.planning_radii,
                                 input_reference=tick.input_reference)

        certified = tick.shifted_backup()
        return convexified_rounds(tick, guess if certified is None else certified, self.settings, self.problem.dt, solve)
