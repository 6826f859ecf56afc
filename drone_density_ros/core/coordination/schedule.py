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

from ..dynamics import DoubleIntegrator, clamp_norm
from ..segments import segment_distances

__all__ = ['LockstepSchedule', 'TRACK_KP', 'TRACK_KV', 'flight_time_s', 'longest_moves_m', 'plan_duration_s']

TRACK_KP = 4.0
"""Position gain of the tracking law [1/s^2] (:meth:`LockstepSchedule.tracking_inputs`)."""

TRACK_KV = 4.0
"""Velocity gain of the tracking law [1/s]."""


def longest_moves_m(positions: np.ndarray) -> np.ndarray:
    """The longest segment [m] of each step of the plan (T+1, N, 3) [m]: (T,), the pace of the plan clock."""
    x = np.asarray(positions, float)
    if len(x) < 2:
        return np.zeros(0)
    return np.linalg.norm(np.diff(x, axis=0), axis=-1).max(axis=1)


def plan_duration_s(positions: np.ndarray, speed_mps: float) -> float:
    """The time [s] the plan (T+1, N, 3) [m] takes on :class:`LockstepSchedule`'s clock when no drone lags: each step
    at the pace of its longest segment at ``speed_mps`` [m/s].
    """
    return float(longest_moves_m(positions).sum() / float(speed_mps))


class LockstepSchedule:
    """A plan flown on one clock (see the module docstring).

    The plan clock s [steps] runs on step k at ``speed_mps`` / (the longest segment of step k), one control
    period ``dt`` [s] per call. Each drone is sent ``lead_steps`` ahead of the clock, to P_i(s + lead) (P the
    linear interpolation between the configurations [m; world]): the MPC steers to a goal, and a goal ahead
    keeps the drone moving. The clock stands still while some drone is farther than ``tolerance_m`` [m] from
    the chord from P_i(s) to P_i(s + lead): the swarm stays within about one lead of one configuration of the
    lock-step motion, along which every pair keeps need_ij (:mod:`.lacam`); the rest is the MPC's (its safety
    filter certifies every input in any case). At the end each drone is sent to its final vertex, its goal.

    :attr:`velocity` is the reference's velocity after the last call, dP/dt = (P(k+1) - P(k)) rate_k / dt
    [m/s] on the step k the clock is on when it moved, 0 when it stood still or the plan is complete.
    :meth:`tracking_inputs` turns it into the acceleration that tracks the reference, a PD law with feed-forward
    velocity, u_ref = k_p (P(s) - p) + k_v (dP/dt - v) (clipped to u_max): the input the MPC's cost pulls toward
    (:attr:`..controller.Tick.input_reference`), so that a short horizon, whose cost otherwise barely moves the
    drones toward a goal one lattice step ahead, flies the plan at its speed. k_p = :data:`TRACK_KP`,
    k_v = :data:`TRACK_KV` (critically damped, 2 rad/s).
    """

    def __init__(self, positions: np.ndarray, tolerance_m: float, speed_mps: float, dt: float,
                 lead_steps: float = 1.0):
        self.positions = np.asarray(positions, float)
        self.n = self.positions.shape[1]
        self.steps = len(self.positions) - 1
        seg = longest_moves_m(self.positions)
        self.rate = np.where(seg > 0, float(speed_mps) * float(dt) / np.maximum(seg, 1e-12), 1.0)   # steps per tick
        self.tolerance_m = float(tolerance_m)
        self.lead_steps = float(lead_steps)
        self.clock = 0.0
        self.final = self.positions[-1]
        self.dt = float(dt)
        self.velocity = np.zeros((self.n, 3))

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
        self.velocity = np.zeros((self.n, 3))
        if self.clock >= self.steps:
            return self.final, 0
        ahead = self.at(self.clock + self.lead_steps)
        lag = segment_distances(self.at(self.clock), ahead, p, p)     # off the path piece from P(s) to its lead
        if np.all(lag <= self.tolerance_m):
            rate = float(self.rate[int(np.floor(self.clock))])
            self.clock = min(float(self.steps), self.clock + rate)
            ahead = self.at(self.clock + self.lead_steps)
            if self.clock < self.steps:
                k = int(np.floor(self.clock))
                self.velocity = (self.positions[k + 1] - self.positions[k]) * float(self.rate[k]) / self.dt
        return ahead, int(np.floor(self.clock)) - before

    def tracking_inputs(self, states: np.ndarray, u_max: float) -> np.ndarray:
        """u_ref (N, 3) [m/s^2] for states (N, 6) [m, m/s]: k_p (P(s) - p) + k_v (dP/dt - v), each clipped to
        ``u_max`` (class docstring; P(s) and dP/dt as the last :meth:`targets` call left them).
        """
        x = np.asarray(states, float)
        u = TRACK_KP * (self.at(self.clock) - x[:, :3]) + TRACK_KV * (self.velocity - x[:, 3:6])
        return clamp_norm(u, u_max)[0]


def flight_time_s(positions: np.ndarray, states: np.ndarray, plant: DoubleIntegrator, tolerance_m: float,
                  speed_mps: float, limit_s: float) -> float:
    """The time [s] the plan (T+1, N, 3) [m] takes to fly from ``states`` (N, 6) [m, m/s] when every drone follows
    :class:`LockstepSchedule`'s tracking law alone, inf when longer than ``limit_s`` [s].

    The model: each drone a double integrator of ``plant`` (its u_max and v_max, its dt per call) driven by
    :meth:`LockstepSchedule.tracking_inputs` toward the plan clock's reference, the clock standing still while a
    drone is off its path (``tolerance_m``, ``speed_mps`` as the schedule's); no other drone, no MPC. It counts
    what :func:`plan_duration_s` leaves out: a drone that must accelerate and turn at every vertex, with a small
    u_max, lags the reference and holds the clock. Measured against the MPC's own flights of the same plans (the
    capacity experiment's [0,9]^3 r = 1.5 m, U = 1 m/s^2, V = 2.5 m/s swaps of 11-13 drones, 4 plans that
    completed): the estimate 2.5-8 % longer than the flight (61.5 vs 56.7 s, 80.9 vs 78.9 s, 85.2 vs 81.8 s,
    65.5 vs 62.3 s: the time from the plan to the arrival at the goals), where plan_duration_s said 29.6-44.7 s.
    Cost: one call of the schedule per period, at most ``limit_s`` / dt of them (0.1-0.3 s for 12 drones, 90 s).
    """
    schedule = LockstepSchedule(positions, tolerance_m, speed_mps, plant.dt)
    x = np.array(states, float)
    for k in range(int(np.ceil(float(limit_s) / plant.dt)) + 1):
        schedule.targets(x[:, :3])
        if schedule.complete:
            return k * plant.dt
        x = plant.step(x, schedule.tracking_inputs(x, plant.u_max))[0]
    return float('inf')
