"""The ``fast`` back-end: sequential convex programming over the structured QP.

Each solve convexifies the separation of every kept pair around a plan: with the unit
normal n of :meth:`..pairs.PairGeometry.normals` (tilted by ``symmetry_break``),
``n . (p_k(h) - p_l(h)) >= r_k + r_l`` is a half-space inside the true constraint, so the
QP (:class:`..qp.StructuredQP`) is an inner approximation. The first solve linearises around
the warm start (the previous plan shifted by one step), each further one around the last
solution, up to ``max_sqp_iterations`` solves, stopping once the planned positions moved
less than ``sqp_tolerance_m`` [m] (the tangent half-spaces then change by
O(tolerance^2 / (r_k + r_l))) or the tick's deadline passed. Every solution is a candidate,
newest first; only the newest counts as solved exactly.
"""

from __future__ import annotations

import numpy as np

from ..prediction import rollout
from . import Proposal

__all__ = ['SQPBackend', 'convexified_rounds']


class SQPBackend:
    """Sequential convexification of the joint MPC (see the module docstring).

    Parameters
    ----------
    problem : MPCProblem
        The joint problem.
    settings : MPCSettings
        ``max_sqp_iterations``, ``sqp_tolerance_m``, ``symmetry_break``.
    pairs : PairGeometry
        All pairs (normals, tie-break).
    """

    def __init__(self, problem, settings, pairs):
        from ..qp import StructuredQP

        self.problem, self.settings, self.pairs = problem, settings, pairs
        self.qp = StructuredQP(problem)

    def reset(self) -> None:
        """Forget the QP's warm start."""
        self.qp.reset()

    def propose(self, tick, guess: np.ndarray) -> Proposal:
        """Up to ``max_sqp_iterations`` convexified solves (see the module docstring)."""
        need = tick.planning_need[tick.kept]
        frozen = tick.frozen if tick.any_frozen else None
        pairs = self.pairs.index[tick.kept]

        def solve(lin):
            normals = self.pairs.normals(lin, tick.kept, self.settings.symmetry_break, need, tick.goals)
            return self.qp.solve(tick.states, tick.goals, pairs, normals, need, frozen,
                                 airspace_radii=tick.planning_radii,
                                 input_reference=tick.input_reference)

        return convexified_rounds(tick, guess, self.settings, self.problem.dt, solve)


def convexified_rounds(tick, guess: np.ndarray, settings, dt: float, solve) -> Proposal:
    """The rounds of a sequential convexification: ``solve(lin)`` (a :class:`..qp.QPSolution`) around the planned
    positions ``lin`` (N, H, 3) [m], first those of ``guess`` (N, H, 3) [m/s^2], then those of the last solution,
    until ``settings.max_sqp_iterations`` solves, a move below ``settings.sqp_tolerance_m`` or the tick's deadline.
    Every solution is a candidate, newest first; only the newest counts as solved exactly.
    """
    x = tick.states
    lin = rollout(x, guess, dt)[:, 1:, :3]
    out = Proposal()
    for k in range(settings.max_sqp_iterations):
        if k and tick.past_deadline():
            break
        sol = solve(lin)
        out.solves += 1
        out.iterations += sol.iterations
        out.status = sol.status
        if sol.inputs is None:
            break
        out.candidates.insert(0, (sol.inputs, sol.status == 'Solved'))
        new_lin = rollout(x, sol.inputs, dt)[:, 1:, :3]
        moved = float(np.abs(new_lin - lin).max()) if new_lin.size else 0.0
        lin = new_lin
        if moved <= settings.sqp_tolerance_m:      # converged: linearising again would change the plan by O(moved^2)
            break
    out.candidates = [(u, ok and i == 0) for i, (u, ok) in enumerate(out.candidates)]
    return out
