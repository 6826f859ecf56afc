"""Flying a joint discrete plan with the MPC: one plan clock for all drones, so the swarm moves as the plan was checked.

A plan of :mod:`.lacam` is a sequence of configurations whose moves are valid when flown in lock-step (all
drones along their segments in the same time). :class:`LockstepSchedule` turns it into the goals the MPC
steers to: a reference P(s) that interpolates the configurations, a plan clock s that runs at a
reference speed and stands still while some drone has fallen off its path, and, for each drone, a goal a
little ahead of the clock along its own path.

(An asynchronous execution, each drone on its own with a move waiting for the earlier conflicting moves
of others, as in Hönig et al., RA-L 2019, was tried and dropped: with drones larger than the lattice step,
moves of one step that must happen together, such as three drones rotating, order each other in a cycle,
and in the closed loop the joint MPC moves waiting drones aside, so they block the next mover.)

Plain numpy.
"""

from __future__ import annotations

import numpy as np

from ..segments import segment_distances

__all__ = ['LockstepSchedule']


class LockstepSchedule:
    """A plan flown on one clock (see the module docstring).

    The plan clock s [steps] runs on step k at ``speed_mps`` / (the longest segment of step k), one control
    period ``dt`` [s] per call. Each drone is sent ``lead_steps`` ahead of the clock, to P_i(s + lead) (P the
    linear interpolation between the configurations [m; world]): the MPC steers to a goal, and a goal ahead
    keeps the drone moving. The clock stands still while some drone is farther than ``tolerance_m`` [m] from
    the chord from P_i(s) to P_i(s + lead): the swarm stays within about one lead of one configuration of the
    lock-step motion, along which every pair keeps need_ij (:mod:`.lacam`); the rest is the MPC's (its safety
    filter certifies every input in any case). At the end each drone is sent to its final vertex, its goal.
    """

    def __init__(self, positions: np.ndarray, tolerance_m: float, speed_mps: float, dt: float,
                 lead_steps: float = 1.0):
        self.positions = np.asarray(positions, float)
        self.n = self.positions.shape[1]
        self.steps = len(self.positions) - 1
        seg = np.linalg.norm(np.diff(self.positions, axis=0), axis=-1).max(axis=1) if self.steps else np.zeros(0)
        self.rate = np.where(seg > 0, float(speed_mps) * float(dt) / np.maximum(seg, 1e-12), 1.0)   # steps per tick
        self.tolerance_m = float(tolerance_m)
        self.lead_steps = float(lead_steps)
        self.clock = 0.0
        self.final = self.positions[-1]

    def at(self, s: float) -> np.ndarray:
        """The lock-step reference P(s) (N, 3) [m] at plan clock ``s`` [steps]."""
        if s >= self.steps:
            return self.final
        k = int(np.floor(s))
        f = s - k
        return (1.0 - f) * self.positions[k] + f * self.positions[k + 1]

    @property
    def complete(self) -> bool:
        """Whether the clock has reached the end of the plan."""
        return self.clock >= self.steps

    def targets(self, positions: np.ndarray) -> tuple[np.ndarray, int]:
        """Where each drone is sent from ``positions`` (N, 3) [m], and how many steps the clock passed in this call."""
        p = np.asarray(positions, float)
        before = int(np.floor(self.clock))
        if self.clock >= self.steps:
            return self.final, 0
        ahead = self.at(self.clock + self.lead_steps)
        lag = segment_distances(self.at(self.clock), ahead, p, p)     # off the path piece from P(s) to its lead
        if np.all(lag <= self.tolerance_m):
            rate = float(self.rate[int(np.floor(self.clock))])
            self.clock = min(float(self.steps), self.clock + rate)
            ahead = self.at(self.clock + self.lead_steps)
        return ahead, int(np.floor(self.clock)) - before
