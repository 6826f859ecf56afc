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

from ..dynamics import DoubleIntegrator, step
from ..prediction import NS_PER_S, propagate, seconds_to_ns
from .settings import UncertaintySettings

__all__ = ['GustProcess', 'OdometryProcess', 'OdometryChannel', 'UncertainPlant', 'state_at', 'uniform_in_ball']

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


def state_at(history: list, applied: list, t_ns: int, dt_ns: int) -> np.ndarray:
    """The true state at ROS time ``t_ns`` [ns] from the states at the ticks (``history``, one per period start) and
    the accelerations applied over each period (``applied``): exact, the acceleration is constant over a period
    (at rest at the start before 0).
    """
    if t_ns <= 0:
        return np.array(history[0], dtype=float)
    k = min(t_ns // dt_ns, len(history) - 1)
    if k >= len(applied):
        return np.array(history[k], dtype=float)
    return step(history[k], applied[k], (t_ns - k * dt_ns) / NS_PER_S)


class OdometryChannel:
    """One drone's odometry as the controller sees it: the newest message kept, lost ones counted (module docstring)."""

    def __init__(self, max_consecutive_drops: int):
        self.max_drops = int(max_consecutive_drops)
        self.message = None                           # (stamp [ns], measured state (6,))
        self.streak = 0

    def estimate(self, t_ns: int, dt_ns: int, dropped: bool, age_ns: int, noise_p: np.ndarray, noise_v: np.ndarray,
                 true_at, command_at, u_max: float) -> np.ndarray:
        """The estimate (6,) at the tick ``t_ns`` [ns]: the new message (the true state ``true_at(stamp)`` at
        ``t_ns - age_ns`` with the errors added) unless it is lost (``dropped``, at most ``max_consecutive_drops`` in a
        row), then the newest message propagated to the tick with the input ``command_at(j)`` commanded over each
        period j since (:func:`..prediction.propagate`).
        """
        if dropped and self.message is not None and self.streak < self.max_drops:
            self.streak += 1
        else:
            self.streak = 0
            stamp = t_ns - int(age_ns)
            true = true_at(stamp)
            self.message = (stamp, np.concatenate([true[:3] + noise_p, true[3:] + noise_v]))
        stamp, measured = self.message
        if stamp >= t_ns:
            return measured.copy()
        schedule = [(j * dt_ns, np.asarray(command_at(j), float)[None, :], dt_ns)
                    for j in range(max(0, stamp // dt_ns), t_ns // dt_ns)]
        return propagate(measured, stamp, t_ns, schedule, dt_ns, u_max)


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
        self.channels = [OdometryChannel(settings.max_consecutive_drops) for _ in range(n)]
        self.estimate_error = np.zeros((0, n, 2))   # per tick: ||p_hat - p||, ||v_hat - v||

    def true_state_at(self, t_ns: int) -> np.ndarray:
        """(N, 6): the true states at ROS time ``t_ns`` [ns] (:func:`state_at`)."""
        return state_at(self.history, self.applied, t_ns, self.dt_ns)

    def observe(self) -> np.ndarray:
        """(N, 6): the estimate of every drone's state at the tick (:class:`OdometryChannel`)."""
        t_ns = self.k * self.dt_ns
        dropped, age = self.odometry.dropped(self.k), self.odometry.age_ns(self.k)
        noise_p, noise_v = self.odometry.noise(self.k)
        out = np.empty_like(self.state)
        for i, channel in enumerate(self.channels):
            out[i] = channel.estimate(t_ns, self.dt_ns, bool(dropped[i]), int(age[i]), noise_p[i], noise_v[i],
                                      lambda stamp, i=i: self.true_state_at(stamp)[i],
                                      lambda j, i=i: self.commanded[j][i], self.plant.u_max)
        err = np.stack([np.linalg.norm(out[:, :3] - self.state[:, :3], axis=1),
                        np.linalg.norm(out[:, 3:] - self.state[:, 3:], axis=1)], axis=1)
        self.estimate_error = np.concatenate([self.estimate_error, err[None]])
        return out

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply inputs (N, 3) [m/s^2] plus the period's gusts; returns the clamp flags (accel, speed)."""
        w = self.gusts.at(self.k)
        nxt, commanded, u_over, v_over = self.plant.step_in_wind(self.state, u, w)
        self.commanded.append(commanded)
        self.applied.append(commanded + w)
        self.state = nxt
        self.history.append(nxt.copy())
        self.k += 1
        return u_over, v_over
