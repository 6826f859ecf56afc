"""The uncertain world of the headless closed loop: wind gusts on the plant, noisy, late and lost odometry.

Every random draw is a function of (``uncertainty.seed``, stream, index) alone (a fresh
``numpy.random.default_rng([seed, stream, index])`` per control period or gust, drawing for all
drones), so any process that knows a drone's index and the period computes the same values in any
order: the disturbance of drone i over period k is ``GustProcess.at(k)[i]``.

- Disturbance (:class:`GustProcess`): piecewise-constant gusts; gust g covers the periods
  [g n, (g + 1) n) with n = ceil(gust_hold_s / dt); per drone a direction uniform on the sphere and a
  magnitude uniform in [0, W]. Held over whole periods, so a drone's motion stays a parabola per
  period and the continuous-time checks stay exact. ``disturbance: pulse``: W on one drone against its
  direction of travel over whole periods; ``none``: no wind.
- Odometry (:class:`OdometryProcess`): at tick k each drone's newest message describes its true
  state at k dt - a, a uniform in [0, L_o + L_c] (drawn in integer nanoseconds), with errors uniform
  in the balls of radius E_p and E_v; with probability ``drop_fraction`` the message is lost (at most
  ``max_consecutive_drops`` in a row: the next is delivered) and the previous one stays the newest.
- The estimate the controller gets (:class:`UncertainPlant.observe`) is the newest message
  propagated to the tick with the inputs the drone was commanded since
  (:func:`..prediction.propagate`), as the coordinator predicts each drone from its odometry stamp.
"""

from __future__ import annotations

import math

import numpy as np

from ..dynamics import DoubleIntegrator, clamp_norm, step
from ..prediction import NS_PER_S, propagate, seconds_to_ns
from .settings import UncertaintySettings

__all__ = ['GustProcess', 'OdometryProcess', 'UncertainPlant', 'uniform_in_ball']

_GUST, _NOISE, _AGE, _DROP = 1, 2, 3, 4


def uniform_in_ball(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """``n`` points uniform in the 3-D ball of ``radius`` [m or m/s], shape (n, 3)."""
    d = rng.standard_normal((n, 3))
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    return d * (radius * rng.random(n) ** (1.0 / 3.0))[:, None]


class GustProcess:
    """The wind of ``settings.disturbance``: the disturbance of every drone over a control period [m/s^2; world].

    ``travel`` (N, 3): each drone's goal minus its start (the ``pulse`` pushes against it).
    """

    def __init__(self, settings: UncertaintySettings, n: int, dt: float, travel: np.ndarray | None = None):
        self.w_max = float(settings.accel_disturbance_max)
        self.seed, self.n = int(settings.seed), int(n)
        self.kind = settings.disturbance
        self.hold_periods = max(1, math.ceil(settings.gust_hold_s / dt - 1e-9))
        self.pulse = np.zeros((self.n, 3))
        if self.kind == 'pulse' and settings.pulse_drone < self.n:
            d = np.zeros(3) if travel is None else np.asarray(travel, float)[settings.pulse_drone]
            norm = float(np.linalg.norm(d))
            self.pulse[settings.pulse_drone] = -self.w_max * d / norm if norm > 0 else 0.0
        self.pulse_periods = (round(settings.pulse_start_s / dt),
                              round(settings.pulse_start_s / dt) + max(1, math.ceil(settings.pulse_duration_s / dt - 1e-9)))

    def at(self, k: int) -> np.ndarray:
        """(N, 3): the disturbances over period k (||w|| <= W)."""
        if self.kind == 'pulse':
            return self.pulse.copy() if self.pulse_periods[0] <= k < self.pulse_periods[1] else np.zeros((self.n, 3))
        if self.w_max <= 0 or self.kind == 'none':
            return np.zeros((self.n, 3))
        rng = np.random.default_rng([self.seed, _GUST, int(k) // self.hold_periods])
        d = rng.standard_normal((self.n, 3))
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        return d * (self.w_max * rng.random(self.n))[:, None]


class OdometryProcess:
    """What each drone's odometry says at a tick: noise, age and loss (module docstring)."""

    def __init__(self, settings: UncertaintySettings, n: int, dt: float):
        self.settings, self.n = settings, int(n)
        self.seed = int(settings.seed)
        self.age_max_ns = seconds_to_ns(settings.odom_latency_max_s + settings.command_latency_max_s)

    def noise(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(position errors (N, 3) [m], velocity errors (N, 3) [m/s]) of the messages of tick k."""
        rng = np.random.default_rng([self.seed, _NOISE, int(k)])
        return (uniform_in_ball(rng, self.n, self.settings.position_noise_m),
                uniform_in_ball(rng, self.n, self.settings.velocity_noise_mps))

    def age_ns(self, k: int) -> np.ndarray:
        """(N,) int: how old the state described by tick k's messages is [ns], uniform in [0, L_o + L_c]."""
        if self.age_max_ns <= 0:
            return np.zeros(self.n, dtype=np.int64)
        return np.random.default_rng([self.seed, _AGE, int(k)]).integers(0, self.age_max_ns + 1, self.n)

    def dropped(self, k: int) -> np.ndarray:
        """(N,) bool: whether tick k's message of each drone is lost (before the consecutive cap)."""
        if self.settings.drop_fraction <= 0 or k == 0:
            return np.zeros(self.n, dtype=bool)
        return np.random.default_rng([self.seed, _DROP, int(k)]).random(self.n) < self.settings.drop_fraction


class UncertainPlant:
    """The plant of :class:`..engine.Engine` under an ``uncertainty:`` section: true states, gusts, estimates.

    ``travel`` (N, 3): goals minus starts (for ``disturbance: pulse``). The same interface as
    :class:`..engine.ExactPlant`: ``state`` (the true (N, 6) state), ``observe()``
    (what the controller is given), ``step(u)`` (one period), ``applied`` (the accelerations the drones
    had over every period, input plus disturbance: what the continuous-time checks integrate).
    """

    def __init__(self, state: np.ndarray, v_max: float, u_max: float, dt: float, settings: UncertaintySettings,
                 travel: np.ndarray | None = None):
        self.plant = DoubleIntegrator(v_max, u_max, dt)
        self.settings, self.dt = settings, float(dt)
        self.dt_ns = seconds_to_ns(dt)
        n = len(state)
        self.gusts = GustProcess(settings, n, dt, travel)
        self.odometry = OdometryProcess(settings, n, dt)
        self.state = np.array(state, dtype=float)
        self.k = 0
        self.history = [self.state.copy()]          # true states at the ticks
        self.applied: list[np.ndarray] = []          # input + disturbance per period
        self.commanded: list[np.ndarray] = []        # the inputs the drones were commanded (clamped)
        self.message = [None] * n                    # per drone: (stamp [ns], measured state (6,))
        self.drop_streak = np.zeros(n, dtype=int)
        self.estimate_error = np.zeros((0, n, 2))   # per tick: ||p_hat - p||, ||v_hat - v||

    def true_state_at(self, t_ns: int) -> np.ndarray:
        """(N, 6): the true states at ROS time ``t_ns`` [ns] (at rest at the starts before 0)."""
        if t_ns <= 0:
            return self.history[0].copy()
        k = min(t_ns // self.dt_ns, len(self.history) - 1)
        s = (t_ns - k * self.dt_ns) / NS_PER_S
        if k >= len(self.applied):
            return self.history[k].copy()
        return step(self.history[k], self.applied[k], s)

    def observe(self) -> np.ndarray:
        """(N, 6): the estimate of every drone's state at the tick (module docstring)."""
        t_ns = self.k * self.dt_ns
        dropped = self.odometry.dropped(self.k)
        age = self.odometry.age_ns(self.k)
        noise_p, noise_v = self.odometry.noise(self.k)
        out = np.empty_like(self.state)
        for i in range(len(self.state)):
            lose = bool(dropped[i]) and self.message[i] is not None \
                and self.drop_streak[i] < self.settings.max_consecutive_drops
            if lose:
                self.drop_streak[i] += 1
            else:
                self.drop_streak[i] = 0
                stamp = t_ns - int(age[i])
                true = self.true_state_at(stamp)[i]
                self.message[i] = (stamp, np.concatenate([true[:3] + noise_p[i], true[3:] + noise_v[i]]))
            stamp, measured = self.message[i]
            schedule = [(j * self.dt_ns, self.commanded[j][i][None, :], self.dt_ns)
                        for j in range(max(0, stamp // self.dt_ns), self.k)]
            out[i] = measured if stamp >= t_ns else propagate(measured, stamp, t_ns, schedule, self.dt_ns,
                                                              self.plant.u_max)
        err = np.stack([np.linalg.norm(out[:, :3] - self.state[:, :3], axis=1),
                        np.linalg.norm(out[:, 3:] - self.state[:, 3:], axis=1)], axis=1)
        self.estimate_error = np.concatenate([self.estimate_error, err[None]])
        return out

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply inputs (N, 3) [m/s^2] plus the period's gusts; returns the clamp flags (accel, speed)."""
        commanded, u_over = clamp_norm(u, self.plant.u_max * (1.0 + 1e-9))
        total = commanded + self.gusts.at(self.k)
        nxt = step(self.state, total, self.dt)
        v, v_over = clamp_norm(nxt[:, 3:], self.plant.v_max * (1.0 + 1e-9))
        nxt[:, 3:] = v
        self.commanded.append(commanded)
        self.applied.append(total)
        self.state = nxt
        self.history.append(nxt.copy())
        self.k += 1
        return u_over, v_over
