"""The setpoint-drone contract: a drone that applies each acceleration command on receipt, late by up to a bound.

What autopilots do (PX4 offboard acceleration setpoints, the Crazyflie commander): the drone
applies the latest ``cmd_accel`` when it arrives, after a delay in [0, L] from its publication
(L = :attr:`SetpointContract.latency_max_s`, default 50 ms), holds it until a newer one arrives,
and when none arrived for T = :attr:`SetpointContract.failsafe_timeout_s` (default 0.3 s) it
brakes at full deceleration u_max along its velocity until rest (its failsafe). Its odometry
is stamped with the time of the state it reports (it may arrive up to L late; the stamp is
what matters). The coordinator cannot schedule when a command takes effect; it controls when
it publishes, and knows what it published.

**Timing.** The coordinator publishes the commands of a tick whose inputs are planned from the
grid time t_e (the effective time, a whole number of periods after the tick) at t_e - L / 2
(waiting when the solve was quicker; a tick that cannot be published by t_e - L / 2 + J,
J = :attr:`SetpointContract.publish_jitter_s`, is withheld). Each command then takes effect at
t_e + eps with |eps| <= delta = L / 2 + J (:meth:`SetpointContract.switch_offset_max_s`).

**The certificate** (:class:`SetpointFilter`): the motion a drone makes if this command is the
last it gets: the command u_0 held for n_h = ceil(T / dt) periods from t_e, then straight braking
to rest (:func:`failsafe_backup`). The true motion differs from it only by when things happen:
the switch from the previous input u_p to u_0 (offset eps), the start of the failsafe (offset
eps + (T - n_h dt)), and the switches of earlier commands after the odometry's stamp, which the
coordinator's prediction of the state at t_e placed on the grid.

**Derivation of the tube** (:func:`tube_radius_m`). A switch from input a to input b planned at
s_0 and happening at s_0 + eps changes the input signal only on an interval of length |eps|, by
at most |b - a|. After it, the velocity differs by at most |b - a| |eps| and the position at
time t by at most |b - a| |eps| (t - s_0 + |eps| / 2) (the integral of the velocity error). For
several switches the errors add (triangle inequality). The failsafe start is such a switch
from u_0 to the braking input, |u_0 - u_brake| <= |u_0| + u_max, over at most delta_f =
delta + |T - n_h dt|. From t_1 = t_e + n_h dt + delta_f on, both motions brake straight along their
own velocity: that flow is Lipschitz in the state with constant 1 in position and v_max / u_max
in velocity (the braking displacement f(v, tau) = v tau - u_max v/|v| tau^2 / 2, then
v |v| / (2 u_max) at rest, has |df/dv| <= min(tau, |v| / u_max) <= v_max / u_max on the
ball |v| <= v_max). So, with dP and dV the position and velocity bounds at t_1 (sums over all
switches j: dV = sum |du_j| delta_j, dP = sum |du_j| delta_j (t_1 - s_j + delta_j / 2)), every
point of the true motion lies within

    e = dP + (v_max / u_max) dV + u_max dt^2 / 8

of the certificate's motion at the same time: dP bounds it up to t_1 (every term grows with t),
the Lipschitz step after; u_max dt^2 / 8 is the difference between the grid's last braking
step (a reduced input over a whole period) and the true stop at full deceleration (largest
when the speed left is u_max dt / 2). The certificate's pairs are checked at r_k + r_l + e_k + e_l
(:func:`.safety.check_plan`, continuous time); true centres within e_k of the checked ones then keep
r_k + r_l. The airspace is checked on the true motion itself, which for one drone is a curve in the
single offset eps, followed at offsets 5 ms apart with the same bound over the 2.5 ms between them
(:func:`airspace_margin_over_switch_times`): the isotropic e_k would push a drone that moves along a
wall into it, so a drone that starts at the wall could not be certified at all.

With the defaults (L = 50 ms, J = 10 ms, delta = 35 ms, T = 0.3 s = 3 dt), V = 2.5 m/s, U = 3 m/s^2
and a gentle cruise (|u_0| = 1 m/s^2, the inputs changing by 0.5 m/s^2 per period) e is about 0.15
m; a full-power input (|u_0| = U, changed by 2 U) about 0.35 m.

Where the guarantee ends: a delay above L, a publication later than J (withheld: the drone holds the
previous certified command, whose certificate holds), a drone that does not brake within its
failsafe (more than ``failsafe_slop_s`` after T from the last command's receipt), odometry whose
stamp is not the time of its state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .domain import Box
from .prediction import braking_plan, command_in_force, rollout
from .problem import resolve_margins
from .safety import SEPARATION_TOL_M, check_plan
from .safety_filter import SafetyFilter

__all__ = ['SetpointContract', 'hold_steps', 'failsafe_backup', 'switch_bounds', 'tube_radius_m', 'early_tube_m',
           'airspace_margin_over_switch_times', 'SWITCH_SAMPLE_SPACING_S',
           'cruise_tube_m', 'SetpointFilter', 'setpoint_settings', 'schedule_errors', 'DelayEstimator', 'SetpointReceiver']


@dataclass(frozen=True)
class SetpointContract:
    """What a setpoint drone declares (module docstring); times [s]."""

    latency_max_s: float = 0.05
    """Largest delay from a command's publication to its application [s]."""
    failsafe_timeout_s: float = 0.3
    """The drone brakes to rest after this long without a command [s]."""
    publish_jitter_s: float = 0.01
    """The coordinator's own bound on publishing late [s] (a later tick is withheld)."""
    failsafe_slop_s: float = 0.002
    """How much later than T after the last command's receipt the failsafe may begin [s] (the drone's loop
    period: a 500 Hz loop checks its timeout every 2 ms)."""

    def __post_init__(self):
        for name in ('latency_max_s', 'failsafe_timeout_s', 'publish_jitter_s', 'failsafe_slop_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f'{name}: must be a finite number >= 0 [s], got {value!r}')
        if self.failsafe_timeout_s <= 0:
            raise ValueError(f'failsafe_timeout_s: must be positive [s], got {self.failsafe_timeout_s!r}')

    def switch_offset_max_s(self) -> float:
        """Delta = L / 2 + J [s]: how far from its grid time a command may take effect."""
        return 0.5 * self.latency_max_s + self.publish_jitter_s

    def publish_lead_s(self) -> float:
        """How long before its effective time a tick's commands are published: L / 2 [s]."""
        return 0.5 * self.latency_max_s


def hold_steps(contract: SetpointContract, dt: float) -> int:
    """n_h = ceil(T / dt): the periods a last command is held before the failsafe (at least 1)."""
    return max(1, math.ceil(contract.failsafe_timeout_s / dt - 1e-9))


def failsafe_backup(states: np.ndarray, first_inputs: np.ndarray, n_hold: int, max_brake_steps: int, u_max: float,
                    dt: float) -> np.ndarray:
    """Inputs (N, n_hold + max_brake_steps, 3): ``first_inputs`` (N, 3) [m/s^2] held ``n_hold`` periods from
    ``states`` (N, 6) [m, m/s; world], then straight braking to rest (:func:`.prediction.braking_plan`).
    """
    u0 = np.asarray(first_inputs, float).reshape(-1, 3)
    hold = np.repeat(u0[:, None, :], n_hold, axis=1)
    end = rollout(states, hold, dt)[:, -1]
    return np.concatenate([hold, braking_plan(end, max_brake_steps, u_max, dt)], axis=1)


def switch_bounds(du: np.ndarray, delta_s: np.ndarray, since_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dP [m], dV [m/s]) per drone from switches of input jump ``du`` [m/s^2] (norms), offset at most
    ``delta_s`` [s] and planned ``since_s`` [s] before the time the bounds are for (arrays (N, M); the
    module docstring's sums over j).
    """
    du, delta, since = (np.asarray(a, float) for a in (du, delta_s, since_s))
    dv = (du * delta).sum(axis=-1)
    dp = (du * delta * (np.maximum(since, 0.0) + 0.5 * delta)).sum(axis=-1)
    return dp, dv


def _offsets(contract: SetpointContract, dt: float) -> tuple[int, float, float]:
    """(n_h, delta [s], delta_f [s]): the hold, the switch offset bound, and the failsafe start's offset bound
    delta + |T - n_h dt|.
    """
    n_hold = hold_steps(contract, dt)
    delta = contract.switch_offset_max_s()
    return n_hold, delta, delta + abs(contract.failsafe_timeout_s - n_hold * dt)


def _switch(first_inputs, previous_inputs, state_error):
    """(u_0 (N, 3), |u_0 - u_p| (N,), dP0 (N,), dV0 (N,)) of a tube's arguments (no state error: zeros)."""
    u0 = np.asarray(first_inputs, float).reshape(-1, 3)
    own = np.linalg.norm(u0 - np.asarray(previous_inputs, float).reshape(-1, 3), axis=1)
    if state_error is None:
        return u0, own, np.zeros(len(u0)), np.zeros(len(u0))
    dp0, dv0 = (np.asarray(a, float).reshape(-1) for a in state_error)
    return u0, own, dp0, dv0


def cruise_tube_m(contract: SetpointContract, dt: float, v_max: float, u_max: float) -> float:
    """The tube [m] of a cruise at v_max with no input and no state error: the room a plan should leave."""
    z = np.zeros((1, 3))
    return float(tube_radius_m(z, z, np.array([v_max]), contract, dt, v_max, u_max)[0])


def tube_radius_m(first_inputs: np.ndarray, previous_inputs: np.ndarray, onset_speed_mps: np.ndarray,
                  contract: SetpointContract, dt: float, v_max: float, u_max: float,
                  state_error: tuple[np.ndarray, np.ndarray] | None = None, at_s: np.ndarray | None = None) -> np.ndarray:
    """e_k [m] per drone (module docstring): how far a setpoint drone's true motion can be from the certificate
    built on ``first_inputs`` (N, 3), the previous input in force being ``previous_inputs`` (N, 3) [m/s^2] and
    the certificate's speed when its failsafe starts ``onset_speed_mps`` (N,); with ``at_s`` (M,) [s after
    t_e, each at or after the failsafe's earliest start] the bound at those times, (N, M), growing to e_k.

    ``state_error`` (dP0 [m], dV0 [m/s]) per drone bounds the prediction error of the state at the
    effective time (the earlier switches since the odometry stamp, :func:`switch_bounds` at t_e); it
    grows to dP0 + dV0 (t_1 - t_e) by t_1. The failsafe's switch jumps by |u_0| + u_max only where a
    motion can be braking (certificate moving, or a velocity error), else by |u_0|; the braking flow's
    Lipschitz constant is the largest speed it brakes from over u_max, min(v_max, |v_on| + dV) / u_max.
    """
    n_hold, delta, delta_f = _offsets(contract, dt)
    dp, dv, lipschitz, braking = _deviation(first_inputs, previous_inputs, onset_speed_mps, state_error,
                                            n_hold * dt, delta, delta_f, v_max, u_max)
    grid = np.where(braking, u_max * dt * dt / 8.0, 0.0)
    if at_s is None:
        return dp + lipschitz * dv + grid
    # From the failsafe's earliest start t_b = n_h dt - delta_f on, the deviation at t is at most
    # dP(t_1) + min(t - t_b, Lipschitz) dV: the position error when both motions brake (at most dP(t_1), by t_1 at
    # the latest) plus the braking flow's velocity sensitivity min(tau, |v| / u_max) after tau of braking.
    since = np.maximum(np.asarray(at_s, float) - (n_hold * dt - delta_f), 0.0)
    return dp[:, None] + np.minimum(since[None, :], lipschitz[:, None]) * dv[:, None] + grid[:, None]


def _deviation(first_inputs, previous_inputs, onset_speed_mps, state_error, hold_s: float, delta: float,
               delta_f: float, v_max: float, u_max: float):
    """(dP [m], dV [m/s] at t_1, the braking flow's Lipschitz constant [s], braking (N,) bool) of two motions whose
    switch to ``first_inputs`` differs by at most ``delta`` [s] and whose failsafe starts (``hold_s`` after the
    switch) by at most ``delta_f`` [s] (the derivation of the module docstring; t_1 = hold_s + delta_f).
    """
    u0, own, dp0, dv0 = _switch(first_inputs, previous_inputs, state_error)
    v_on = np.asarray(onset_speed_mps, float).reshape(-1)
    t1 = hold_s + delta_f                                   # [s] after t_e
    dv_on = dv0 + own * delta                               # velocity error when the failsafe may start
    braking = (v_on > 0) | (dv_on > 0)
    onset = np.linalg.norm(u0, axis=1) + np.where(braking, u_max, 0.0)
    dp, dv = switch_bounds(np.stack([own, onset], axis=1), np.array([delta, delta_f]), np.array([t1, delta_f]))
    dp, dv = dp + dp0 + dv0 * t1, dv + dv0
    return dp, dv, np.minimum(v_max, v_on + dv) / u_max, braking


SWITCH_SAMPLE_SPACING_S = 0.005
"""Spacing [s] of the switch offsets at which :func:`airspace_margin_over_switch_times` follows the true motion."""


def airspace_margin_over_switch_times(domain, states: np.ndarray, previous_inputs: np.ndarray,
                                      first_inputs: np.ndarray, radii: np.ndarray, contract: SetpointContract,
                                      dt: float, v_max: float, u_max: float,
                                      state_error: tuple[np.ndarray, np.ndarray] | None = None,
                                      spacing_s: float = SWITCH_SAMPLE_SPACING_S) -> np.ndarray:
    """Least clearance margin [m] (N,) of a setpoint drone's true motion, over every switch time, to rest.

    The drone is at ``states`` (N, 6) [m, m/s; world] at t_e holding ``previous_inputs`` (N, 3); the
    command ``first_inputs`` (N, 3) [m/s^2] takes effect at t_e + eps, |eps| <= delta, and is the last:
    held for T (the failsafe timeout, which runs from the command's receipt), then full braking u_max
    along the velocity until exactly at rest. The motion is one curve per eps; it is followed exactly
    (continuous time: constant acceleration on each piece, :meth:`.domain.Domain.clearance_over_step`)
    for K offsets eps_j spaced 2 delta / K <= ``spacing_s`` apart (the midpoints of K equal intervals), so
    every eps is within h = delta / K of one. Between them the bound of the module docstring applies with
    delta replaced by h (the switch and the failsafe start move with eps; the failsafe may begin up to
    ``failsafe_slop_s`` later still): that, and the state error, :func:`_deviation` with (h, h + slop), is
    added to the radii. Unlike the isotropic tube this keeps the
    direction of the uncertainty: a drone by a wall moving along it is not pushed into it by a delay.
    Frozen or resting drones with no command change have no uncertainty, and get their plain clearance.
    """
    x = np.asarray(states, float).reshape(-1, 6)
    up = np.asarray(previous_inputs, float).reshape(-1, 3)
    u0 = np.asarray(first_inputs, float).reshape(-1, 3)
    hold = contract.failsafe_timeout_s
    delta = contract.switch_offset_max_s()
    k = max(1, math.ceil(2.0 * delta / spacing_s - 1e-9))
    h = delta / k
    eps = (-delta + (2.0 * np.arange(k) + 1.0) * h if delta > 0 else np.zeros(1))[:, None, None]   # (K, 1, 1) [s]
    onset = np.linalg.norm(x[:, 3:] + hold * u0, axis=1)
    dp, dv, lipschitz, _ = _deviation(u0, up, onset, state_error, hold, h, h + contract.failsafe_slop_s, v_max, u_max)
    room = np.asarray(radii, float).reshape(-1) + dp + lipschitz * dv
    # every piece as p0 + v0 s + a s^2 / 2 over s in [0, 1] (time scaled by its duration), all offsets at once
    late = np.maximum(eps, 0.0)                          # u_p until a late switch
    p, v = x[:, :3], x[:, 3:]
    first = domain.clearance_over_step(np.broadcast_to(p, (len(eps),) + p.shape), v * late, up * late * late, 1.0)
    p = p + v * eps + 0.5 * up * eps * eps               # the state at the switch, t_e + eps (before t_e if early)
    v = v + up * eps
    held = domain.clearance_over_step(p, v, np.broadcast_to(u0, p.shape), hold)
    p, v = p + v * hold + 0.5 * u0 * hold * hold, v + u0 * hold
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    stop = speed / u_max                                 # [s] to rest, straight along v at u_max
    brake = domain.clearance_over_step(p, v * stop, -u_max * v / np.maximum(speed, 1e-300) * stop * stop, 1.0)
    return (np.minimum(np.minimum(first, held), brake) - room).min(axis=0)


def early_tube_m(first_inputs: np.ndarray, previous_inputs: np.ndarray, contract: SetpointContract, dt: float,
                 state_error: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """e_k(h dt) [m] (N, n_early) for the steps h = 1..n_early that end before the failsafe can start
    (h dt <= n_h dt - delta_f): there only the own switch and the state error act, so the deviation is at
    most |u_0 - u_p| delta (t + delta / 2) + dP0 + dV0 t at t = h dt (the bound at the step's end holds
    over the whole step: it grows with t). A drone still at the wall or beside another at the start of a
    tick needs only this much more room during those steps.
    """
    _, own, dp0, dv0 = _switch(first_inputs, previous_inputs, state_error)
    n_hold, delta, delta_f = _offsets(contract, dt)
    n_early = max(0, math.floor((n_hold * dt - delta_f) / dt + 1e-9))
    t = dt * np.arange(1, n_early + 1)
    return own[:, None] * delta * (t[None, :] + 0.5 * delta) + dp0[:, None] + dv0[:, None] * t[None, :]


_UNBOUNDED = Box((-1e9, -1e9, -1e9), (1e9, 1e9, 1e9))
"""No airspace: the tube's stages check separation only (the airspace: :func:`airspace_margin_over_switch_times`)."""


class SetpointFilter(SafetyFilter):
    """The ``setpoint`` filter: every applied command is certified for setpoint drones (module docstring).

    A nominal candidate is certified when its first input held n_h periods then straight braking
    (:func:`failsafe_backup`) keeps its pairs apart with radii r_k + e_k (:func:`tube_radius_m`,
    :func:`.safety.check_plan`) and its true motion keeps the airspace for every switch time
    (:func:`airspace_margin_over_switch_times`); if it does not, the same with the candidate's first input stripped of its
    acceleration along the velocity (a hold that would pass v_max), then that scaled by 1/2 and 1/4 (a smaller input,
    a smaller tube). The fallback chain: the previous
    command again (no switch at all: the smallest tube), an input that brings the drone to rest by
    the end of the hold, and straight braking (applied even unverified, reported so).

    :meth:`configure` sets the contract; :meth:`set_context` what the coordinator knows of this tick (the
    inputs in force, the error bounds of its predicted states; by default the last certified command and no
    error: the headless engine, whose states are exact and whose commands all take effect).
    """

    def __init__(self, problem, settings, pairs):
        super().__init__(problem, settings, pairs)
        self.contract = SetpointContract()
        self.state_error: tuple[np.ndarray, np.ndarray] | None = None
        self.previous: np.ndarray = np.zeros((problem.n, 3))   # the input in force before this tick's [m/s^2]
        self.tube_m: np.ndarray = np.zeros(problem.n)           # e_k of the last certificate [m]

    def configure(self, contract: SetpointContract) -> None:
        """Use ``contract`` from now on."""
        self.contract = contract

    def set_context(self, in_force: np.ndarray, position_error_m: np.ndarray, velocity_error_mps: np.ndarray) -> None:
        """What the coordinator knows before a solve (taken by the next solve only): the input (N, 3) [m/s^2]
        each drone holds until this tick's command takes effect (what was really sent: a withheld tick
        sent nothing), and bounds (N,) on the errors of the predicted states [m], [m/s].
        """
        self.previous = np.asarray(in_force, float).reshape(-1, 3).copy()
        self.state_error = (np.asarray(position_error_m, float), np.asarray(velocity_error_mps, float))

    def reset(self) -> None:
        """Forget the backup, the input in force and the state error."""
        super().reset()
        self.previous = np.zeros((self.problem.n, 3))
        self.state_error = None

    def planning_tube_m(self) -> float:
        """The tube [m] of a cruise at v_max with no input (no state error): the room a plan should leave."""
        p = self.problem
        return cruise_tube_m(self.contract, p.dt, p.v_max, p.u_max)

    def _certificate(self, first_inputs: np.ndarray, tick):
        """(backup, tube, check) of holding ``first_inputs`` (N, 3) then braking, from the tick's states.

        The check is :func:`.safety.check_plan` of the backup with the true radii (its trajectory and
        minima, what is reported), ``ok`` only when the growing tube holds too for the separation (the
        steps before the failsafe can start with radii r_k + e_k(h dt), :func:`early_tube_m`, the rest with
        the bound at each step's end, growing to r_k + e_k) and the true motion keeps the airspace for
        every switch time (:func:`airspace_margin_over_switch_times`).
        """
        p = self.problem
        u0 = tick.freeze(np.asarray(first_inputs, float)[:, None, :])[:, 0]
        n_hold = hold_steps(self.contract, p.dt)
        backup = tick.freeze(failsafe_backup(tick.states, u0, n_hold, self.brake.max_steps, p.u_max, p.dt))
        onset = np.linalg.norm(tick.states[:, 3:] + n_hold * p.dt * u0, axis=1)
        tube = tube_radius_m(u0, self.previous, onset, self.contract, p.dt, p.v_max, p.u_max, self.state_error)
        early = early_tube_m(u0, self.previous, self.contract, p.dt, self.state_error)
        tube[tick.frozen] = 0.0
        early[tick.frozen] = 0.0
        base = check_plan(tick.states, backup, p.radii, p.domain, p.v_max, p.u_max, p.dt, need=tick.relaxed_need)
        traj = base.trajectory
        ok = base.ok
        n_early = early.shape[1]
        k = backup.shape[1]
        # after the early steps: the bound at each step's end (it grows), one check once it has reached e_k
        later = tube_radius_m(u0, self.previous, onset, self.contract, p.dt, p.v_max, p.u_max, self.state_error,
                              at_s=p.dt * np.arange(n_early + 1, k + 1))
        later[tick.frozen] = 0.0
        full = next((h for h in range(later.shape[1]) if np.all(later[:, h] >= tube - 1e-12)), later.shape[1] - 1)
        stages = ([(h, h + 1, early[:, h]) for h in range(n_early)]
                  + [(n_early + h, n_early + h + 1, later[:, h]) for h in range(full)] + [(n_early + full, k, tube)])
        for start, end, e in stages:
            if not ok:
                break
            need = None if tick.relaxed_need is None else tick.relaxed_need + self._pair_sum(e)
            ok = check_plan(traj[:, start], backup[:, start:end], p.radii + e, _UNBOUNDED, p.v_max, p.u_max, p.dt,
                            need=need).ok
        if ok:
            clear = airspace_margin_over_switch_times(p.domain, tick.states, self.previous, u0, p.radii, self.contract,
                                                      p.dt, p.v_max, p.u_max, self.state_error)
            clear[tick.frozen] = np.inf                    # not commanded: held where they are (the base check)
            ok = float(clear.min(initial=np.inf)) >= -SEPARATION_TOL_M
        return backup, tube, dataclasses.replace(base, ok=ok)

    def _pair_sum(self, tube: np.ndarray) -> np.ndarray:
        i, j = self.pairs.index[:, 0], self.pairs.index[:, 1]
        return tube[i] + tube[j]

    def _done(self, backup, tube) -> np.ndarray:
        self.tube_m = tube
        self.previous = backup[:, 0].copy()
        self.state_error = None
        return backup

    def certify(self, inputs: np.ndarray, chk, tick) -> np.ndarray | None:
        """The failsafe certificate of the candidate's first input (or of it without acceleration along the
        velocity), or None.
        """
        u0 = inputs[:, 0]
        v = tick.states[:, 3:]
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        along = np.sum(u0 * v, axis=1, keepdims=True) / np.maximum(speed, 1e-12) ** 2
        gentle = u0 - np.maximum(along, 0.0) * v
        for first in (u0, gentle, 0.5 * gentle, 0.25 * gentle):
            backup, tube, check = self._certificate(first, tick)
            if check.ok:
                tick.counters['certified_setpoint'] += 1
                return self._done(backup, tube)
        return None

    def accept(self, backup: np.ndarray) -> None:
        """A nominal plan was applied with this certificate."""
        self.backup = backup

    def fallback(self, tick, raw_status: str):
        """The previous command again, a stop within the hold, straight braking (class docstring)."""
        p = self.problem
        failed = 'infeasible' if 'Infeasible' in raw_status else 'solver_error'
        v = tick.states[:, 3:]
        n_hold = hold_steps(self.contract, p.dt)
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        stop = -v / (n_hold * p.dt) * np.minimum(1.0, p.u_max * n_hold * p.dt / np.maximum(speed, 1e-300))
        candidates = [('shifted_plan', self.previous), ('brake_plan', stop)]
        last = None
        for kind, first in candidates:
            backup, tube, chk = self._certificate(first, tick)
            last = (backup, tube, chk)
            if chk.ok:
                self.backup = self._done(backup, tube)
                return (backup, chk, kind), 'fallback'
        backup, tube, _ = last
        chk = tick.check(tick.states, backup)
        self.backup = None
        self._done(backup, tube)
        return (backup, chk, 'brake'), failed

    def sequence_to_rest(self, tick, applied: np.ndarray) -> np.ndarray:
        """The certificate itself: what a setpoint drone does without newer commands."""
        return (self.backup if self.backup is not None else applied).copy()


PLANNING_ROOM_PAIR = 2.0
"""Cruise tubes (:func:`cruise_tube_m`) a plan keeps between two drones beyond r_k + r_l and the continuous-time
margin: e_k + e_l, what the certificates of a pair at full speed need. Measured over DDS (bench_graph --only
interop, delays in [0, 50] ms): paper_cube5_n4 arrives in 10 of 10 runs with two (median 17.0 s) and with one
(median about 30 s, more fallbacks); the default N = 6 swap arrives in 0 of 3 runs with two and 1 of 6 with one
(60 s each, all separated): the short horizon jams there under either (issue 17's coordination is the cure)."""

PLANNING_ROOM_AIRSPACE = 1.0
"""Cruise tubes a plan keeps from the airspace's boundary beyond the continuous-time margin. The airspace is
certified on the true motion (:func:`airspace_margin_over_switch_times`), which along a wall needs little room
headless; over DDS the prediction's state errors need it: paper_cube5_n4 with one tube 0-1 fallbacks per run,
arrival 17-21 s; with a tenth 30-175 fallbacks and 23-42 s (bench_graph --only interop, 2026-12-18)."""


def setpoint_settings(scenario, contract: SetpointContract) -> dict:
    """MPC settings (for :func:`.controller.make_controller`) that drive setpoint drones: the ``setpoint`` filter,
    and the planning margins grown by :data:`PLANNING_ROOM_PAIR` and :data:`PLANNING_ROOM_AIRSPACE` cruise tubes
    (:func:`cruise_tube_m`), so that plans leave room for their certificates.
    """
    sep, air = resolve_margins(scenario.radii, scenario.v_max, scenario.u_max, scenario.dt, scenario.mpc)
    room = cruise_tube_m(contract, scenario.dt, scenario.v_max, scenario.u_max)
    return {'safety_filter': 'setpoint', 'separation_margin_m': sep + PLANNING_ROOM_PAIR * room,
            'airspace_margin_m': air + PLANNING_ROOM_AIRSPACE * room}


def schedule_errors(schedule: list, odom_ns: int, effective_ns: int, dt_ns: int, delta_ns: int,
                    u_max: float) -> tuple[np.ndarray | None, float, float]:
    """What a setpoint drone's prediction does not know, from the commands sent to it.

    ``schedule`` is the drone's sent commands ((t_effective [ns], inputs (K, 3), step [ns]), sorted, as
    :func:`.prediction.command_in_force` reads them), its odometry is stamped ``odom_ns`` and the state is
    predicted to ``effective_ns``. Every change of the scheduled input at a grid time g with
    ``odom_ns - delta_ns < g < effective_ns`` may have happened up to ``delta_ns`` earlier or later than the
    prediction placed it (a command's own steps too: they run on the drone's timer from its receipt), so it
    adds |du| delta to the velocity bound and |du| delta (t_e - g + delta / 2) to the position bound
    (:func:`switch_bounds`); a change to or from braking (no input in force) counts |u| + u_max.

    Returns (the input in force just before ``effective_ns`` or None when the drone would be braking,
    dP0 [m], dV0 [m/s]).
    """
    delta = delta_ns * 1e-9
    dp = dv = 0.0
    g = ((odom_ns - delta_ns) // dt_ns + 1) * dt_ns
    while g < effective_ns:
        before, after = command_in_force(schedule, g - 1), command_in_force(schedule, g)
        if before is None and after is None:
            jump = 0.0
        elif before is None or after is None:
            jump = float(np.linalg.norm(after if before is None else before)) + u_max
        else:
            jump = float(np.linalg.norm(np.asarray(after) - np.asarray(before)))
        dv += jump * delta
        dp += jump * delta * ((effective_ns - g) * 1e-9 + 0.5 * delta)
        g += dt_ns
    return command_in_force(schedule, effective_ns - 1), dp, dv


class DelayEstimator:
    """The delays a setpoint drone really has, measured from its odometry (what ``latency_max_s`` assumes).

    A command published at t_p with input u_new, replacing u_old, takes effect at some s; between two
    odometry samples (t_1, v_1), (t_2, v_2) around it with no other change, the double integrator gives
    v_2 - v_1 = u_old (s - t_1) + u_new (t_2 - s), so s = t_1 + (v_2 - v_1 - u_new (t_2 - t_1)) . d / |d|^2
    with d = u_old - u_new (least squares over the three axes). Measured only where |d| >= ``min_jump``
    [m/s^2] (a small jump says little about s) and where the samples' speeds stay below the speed limit
    (no clamp). The delay is s - t_p [s]; :attr:`max_s` is the largest measured, :attr:`count` how many.
    An estimate, not a bound: it tells a user whose drones are slower than declared, it certifies nothing.
    """

    def __init__(self, v_max: float, min_jump: float = 0.5, history: int = 8):
        self.v_max, self.min_jump, self.history = float(v_max), float(min_jump), int(history)
        self.published: list[tuple[int, np.ndarray, np.ndarray]] = []   # (t_p [ns], u_old, u_new), newest last
        self.last: tuple[int, np.ndarray] | None = None                 # the previous odometry (t [ns], v)
        self.max_s = 0.0
        self.count = 0

    def publish(self, t_ns: int, u_old: np.ndarray | None, u_new: np.ndarray) -> None:
        """A command with input ``u_new`` (replacing ``u_old``; None: unknown, e.g. braking, then nothing pending is
        measured) [m/s^2] published at ROS time ``t_ns``.
        """
        if u_old is None:
            self.published = []
            return
        self.published = (self.published + [(int(t_ns), np.asarray(u_old, float), np.asarray(u_new, float))])[
            -self.history:]

    def odometry(self, t_ns: int, velocity: np.ndarray) -> float | None:
        """Take an odometry sample; returns the delay [s] it measured, or None."""
        v = np.asarray(velocity, float)
        prev, self.last = self.last, (int(t_ns), v)
        if prev is None or t_ns <= prev[0]:
            return None
        t1, v1 = prev
        pending = [c for c in self.published if c[0] < t_ns]                 # published before this sample
        if len(pending) != 1:            # more than one may have switched in between: no measure, keep the newest
            self.published = self.published[max(len(pending) - 1, 0):]
            return None
        if max(np.linalg.norm(v1), np.linalg.norm(v)) >= 0.999 * self.v_max:
            return None
        t_p, u_old, u_new = pending[0]
        d = u_old - u_new
        jump = float(np.linalg.norm(d))
        if jump < self.min_jump:
            return None
        span = (t_ns - t1) * 1e-9
        s = t1 * 1e-9 + float(np.dot(v - v1 - u_new * span, d)) / (jump * jump)
        if s > t_ns * 1e-9 - 1e-6:
            return None                                                        # not switched yet: wait
        self.published = [c for c in self.published if c[0] > t_p]
        if s < t1 * 1e-9 + 1e-6:
            return None                                                        # switched before t_1: not measured
        delay = s - t_p * 1e-9
        self.max_s = max(self.max_s, delay)
        self.count += 1
        return delay


class SetpointReceiver:
    """What a setpoint drone does with its commands (the contract of the module docstring), for simulators.

    :meth:`receive` takes a command when it is applied (its receipt plus any delay) [ns]; :meth:`input_at`
    says what the drone does at a time: the latest applied input, held until ``failsafe_timeout_ns`` after
    it was applied, then None (the failsafe: full braking along the velocity until rest). Before its first
    command the drone is in its failsafe too (at rest it stays there). Times are integer nanoseconds.
    :meth:`pieces` cuts a physics step at every such change, so that a simulator applies each command at its
    own time, not at the next step of its physics grid (which, with a 0.1 s step, would make commands up to
    0.1 s later than the contract's ``latency_max_s``).
    """

    def __init__(self, failsafe_timeout_ns: int):
        self.failsafe_timeout_ns = int(failsafe_timeout_ns)
        self.pending: list[tuple[int, np.ndarray]] = []     # (applied at [ns], input), in order of application
        self.held: np.ndarray | None = None
        self.since_ns: int | None = None                    # when the held input was applied [ns]
        self.failsafes = 0

    def receive(self, apply_ns: int, inputs: np.ndarray) -> None:
        """A command (3,) [m/s^2] that takes effect at ``apply_ns`` [ns] (its receipt, plus the drone's delay)."""
        self.pending.append((int(apply_ns), np.asarray(inputs, float).reshape(3).copy()))
        self.pending.sort(key=lambda c: c[0])

    def input_at(self, t_ns: int) -> np.ndarray | None:
        """The input [m/s^2] the drone holds at ``t_ns`` [ns], or None when it brakes (failsafe, or never commanded)."""
        while self.pending and self.pending[0][0] <= t_ns:
            self.since_ns, self.held = self.pending.pop(0)
        if self.held is None:
            return None
        if t_ns - self.since_ns >= self.failsafe_timeout_ns:
            self.held = None
            self.failsafes += 1
            return None
        return self.held

    def pieces(self, t0_ns: int, t1_ns: int) -> list[tuple[int, np.ndarray | None]]:
        """The drone's inputs over [t0_ns, t1_ns) [ns] in order: (duration [ns], input [m/s^2] or None = failsafe
        braking), cut at each pending command's application and at the failsafe's start (the input does not change
        within a piece). Consumes what it passes, as :meth:`input_at` does; calls must follow each other in time.
        """
        out: list[tuple[int, np.ndarray | None]] = []
        t = int(t0_ns)
        while t < t1_ns:
            u = self.input_at(t)
            ends = [int(t1_ns)]
            if self.pending:
                ends.append(self.pending[0][0])
            if self.held is not None:
                ends.append(self.since_ns + self.failsafe_timeout_ns)
            end = max(t + 1, min(ends))
            if out and out[-1][1] is u:
                out[-1] = (out[-1][0] + end - t, u)
            else:
                out.append((end - t, u))
            t = end
        return out
