"""Goals changed while running: the one check a new goal passes before it is in force.

The coordinator and the monitor both take goals on ``drone_<i>/goal`` while the swarm flies, and
both keep the goals in force in a :class:`GoalsInForce`, so that they accept and refuse the same
goals for the same reasons (the monitor judges the run by the goals the controller steers to).
A new goal for drone i is accepted when it is

* in the ``world`` frame and finite;
* far enough inside the airspace: its safety ball of radius r_i plus the controller's airspace
  margin (``mpc.airspace_margin_m``) inside, i.e. boundary clearance >= r_i + margin;
* far enough from every other drone's goal in force: at least r_i + r_j + the controller's
  separation margin (``mpc.separation_margin_m``) from goal j.

These are the conditions the scenario loader puts on the scenario's goals, with the margins the
controller keeps at every step (:func:`.problem.resolve_margins`): a goal closer to the boundary
cannot be reached, and two goals closer than that can never both be, so the run would sit until
its time limit. A goal equal to the one in force changes nothing. Plain Python, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import resolve_margins

__all__ = ['GOAL_FRAME', 'GoalDecision', 'GoalsInForce']

GOAL_FRAME = 'world'
"""The only frame a goal may be given in."""

_TOL_M = 1e-9


@dataclass(frozen=True)
class GoalDecision:
    """What :meth:`GoalsInForce.offer` did with a goal."""

    status: str
    """``accepted`` (now in force), ``unchanged`` (the goal in force already) or ``refused``."""
    reason: str = ''
    """Why it was refused (empty otherwise)."""


class GoalsInForce:
    """Each drone's goal in force, and the check of a new one (see the module docstring).

    Parameters
    ----------
    goals : array (N, 3)
        The initial goals [m; world] (the scenario's, which its loader checked).
    radii : array (N,)
        Safety radii [m].
    domain : Domain
        The airspace.
    separation_margin_m, airspace_margin_m : float
        The controller's margins [m] (:func:`.problem.resolve_margins`).
    """

    def __init__(self, goals, radii, domain, separation_margin_m: float, airspace_margin_m: float):
        self.goals = np.array(goals, dtype=float).reshape(-1, 3)
        """The goals in force [m; world], (N, 3)."""
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.domain = domain
        self.separation_margin_m = float(separation_margin_m)
        self.airspace_margin_m = float(airspace_margin_m)

    @classmethod
    def for_scenario(cls, sc) -> GoalsInForce:
        """The scenario's goals with the margins of its controller (``mpc.*_margin_m``)."""
        sep, air = resolve_margins(sc.radii, sc.v_max, sc.u_max, sc.dt, sc.mpc)
        return cls(sc.goals, sc.radii, sc.domain, sep, air)

    def refusal(self, i: int, goal, frame: str = GOAL_FRAME) -> str | None:
        """Why drone i may not have ``goal`` [m] given in ``frame``, or None when it may."""
        g = np.asarray(goal, dtype=float)
        if frame != GOAL_FRAME:
            return f"frame '{frame}' (goals are in '{GOAL_FRAME}')"
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            return f'not a finite position: {g.tolist()}'
        r = self.radii[i]
        need = r + self.airspace_margin_m
        clear = float(self.domain.clearance(g))
        if clear < need - _TOL_M:
            return (f'outside the airspace: boundary clearance {clear:.4f} m < r_{i} + airspace margin = {need:.4f} m '
                    '(mpc.airspace_margin_m)')
        d = np.linalg.norm(self.goals - g, axis=1)
        need_pair = r + self.radii + self.separation_margin_m
        close = [j for j in np.flatnonzero(d < need_pair - _TOL_M) if j != i]
        if close:
            j = int(close[0])
            return (f'{d[j]:.4f} m from the goal of drone {j} in force, closer than r_{i} + r_{j} + separation margin = '
                    f'{need_pair[j]:.4f} m (mpc.separation_margin_m): both could never be reached')
        return None

    def offer(self, i: int, goal, frame: str = GOAL_FRAME) -> GoalDecision:
        """Take ``goal`` [m] in ``frame`` for drone i when :meth:`refusal` finds nothing against it."""
        if frame == GOAL_FRAME and np.array_equal(np.asarray(goal, dtype=float), self.goals[i]):
            return GoalDecision('unchanged')
        why = self.refusal(i, goal, frame)
        if why is not None:
            return GoalDecision('refused', why)
        self.goals[i] = np.asarray(goal, dtype=float)
        return GoalDecision('accepted')
