"""Horizon predictions of the double integrator: condensed matrices and exact roll-outs.

For one drone and one axis, with inputs u(0..H-1) held for dt each (Section 3.1),

    p(h) = p0 + h dt v0 + sum_{j<h} dt^2 (h - j - 1/2) u(j),    v(h) = v0 + dt sum_{j<h} u(j),

for h = 1..H. :func:`condensed_matrices` returns the H x H lower-triangular maps ``Sp`` and
``Sv`` of the inputs onto p(1..H) and v(1..H); the same maps serve every drone and axis,
which makes the MPC's cost block-diagonal per drone. :func:`rollout` integrates the exact
step instead, and is what every plan is checked with.
"""

from __future__ import annotations

import numpy as np

from .dynamics import step

__all__ = ['condensed_matrices', 'free_response', 'rollout', 'braking_inputs', 'braking_plan', 'shift_plan',
           'brake_straight', 'command_in_force', 'propagate', 'NS_PER_S', 'seconds_to_ns']


def condensed_matrices(horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Sp, Sv), each H x H: p(1..H) = p_free + Sp u, v(1..H) = v0 + Sv u (per axis)."""
    h = np.arange(1, horizon + 1)[:, None]
    j = np.arange(horizon)[None, :]
    mask = j < h
    sp = np.where(mask, dt * dt * (h - j - 0.5), 0.0)
    sv = np.where(mask, dt, 0.0)
    return sp, sv


def free_response(states: np.ndarray, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, H, 3) and velocities (N, H, 3) at h = 1..H with zero input."""
    x = np.asarray(states, float).reshape(-1, 6)
    h = np.arange(1, horizon + 1)[None, :, None] * dt
    pf = x[:, None, :3] + h * x[:, None, 3:]
    vf = np.repeat(x[:, None, 3:], horizon, axis=1)
    return pf, vf


def rollout(states: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """Exact trajectory (N, H+1, 6) from states (N, 6) under inputs (N, H, 3)."""
    x = np.asarray(states, float).reshape(-1, 6)
    u = np.asarray(inputs, float)
    out = np.empty((x.shape[0], u.shape[1] + 1, 6))
    out[:, 0] = x
    half = 0.5 * dt * dt
    for h in range(u.shape[1]):                  # :func:`.dynamics.step` in place, the same arithmetic
        p, v, a = out[:, h, :3], out[:, h, 3:], u[:, h]
        out[:, h + 1, :3] = p + dt * v + half * a
        out[:, h + 1, 3:] = v + dt * a
    return out


def braking_inputs(velocities: np.ndarray, u_max: float, dt: float) -> np.ndarray:
    """Inputs (N, 3) that decelerate each drone along its velocity, never reversing it.

    u = -min(u_max, ||v|| / dt) v / ||v||: full braking, or exactly to rest within the step.
    """
    v = np.asarray(velocities, float).reshape(-1, 3)
    speed = np.linalg.norm(v, axis=1, keepdims=True)
    mag = np.minimum(u_max, speed / dt)
    return -np.divide(v, speed, out=np.zeros_like(v), where=speed > 0) * mag


def braking_plan(states: np.ndarray, steps: int, u_max: float, dt: float) -> np.ndarray:
    """Inputs (N, steps, 3) braking every drone straight along its velocity until rest."""
    x = np.asarray(states, float).reshape(-1, 6).copy()
    out = np.zeros((x.shape[0], steps, 3))
    for h in range(steps):
        out[:, h] = braking_inputs(x[:, 3:], u_max, dt)
        x = step(x, out[:, h], dt)
    return out


def shift_plan(states: np.ndarray, inputs: np.ndarray, steps: int, horizon: int, u_max: float, dt: float) -> np.ndarray:
    """Drop the first ``steps`` inputs of a plan and pad it to ``horizon`` with braking.

    The padding brakes from the state the shortened plan reaches (computed from ``states``),
    so a plan that ended at rest is padded with zero input.
    """
    u = np.asarray(inputs, float)[:, steps:]
    out = np.zeros((u.shape[0], horizon, 3))
    keep = min(u.shape[1], horizon)
    out[:, :keep] = u[:, :keep]
    x = rollout(states, out[:, :keep], dt)[:, -1] if keep else np.asarray(states, float).reshape(-1, 6).copy()
    for h in range(keep, horizon):
        out[:, h] = braking_inputs(x[:, 3:], u_max, dt)
        x = step(x, out[:, h], dt)
    return out


def brake_straight(state: np.ndarray, duration: float, u_max: float) -> np.ndarray:
    """State (6,) after braking straight at full deceleration u_max for ``duration`` [s], in
    continuous time: u = -u_max v / ||v|| until rest (at ||v|| / u_max), then at rest.

    What a drone does when no input is in force. Exact for any split of the duration into
    steps (up to rounding), so a simulator with any physics step and a controller predicting
    it agree.
    """
    x = np.array(state, dtype=float, copy=True).reshape(6)
    v = x[3:]
    speed = float(np.linalg.norm(v))
    if speed == 0.0 or duration <= 0.0:
        return x
    t_stop = speed / u_max
    h = min(float(duration), t_stop)
    a = -u_max * v / speed
    x[:3] += v * h + 0.5 * a * h * h
    x[3:] = 0.0 if h >= t_stop else v + a * h
    return x


NS_PER_S = 1_000_000_000


def seconds_to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds, rounded to the nearest (as ROS stamps are made)."""
    return int(round(float(t) * NS_PER_S))


def command_in_force(schedule: list, t_ns: int):
    """The input of ``schedule`` in force at ROS time ``t_ns`` [ns], or None (then the drone brakes straight).

    ``schedule`` is a list of commands sorted by effective time, each ``(t_effective_ns, inputs
    (K, 3) [m/s^2], step_ns)``: input k is in force over [t_effective + k step, t_effective +
    (k+1) step). The newest command that has taken effect rules; once its K inputs are used up,
    none is in force. A single acceleration command is K = 1 with step = its validity; a
    certified plan (the MPC's first input followed by its verified stop) is K > 1 with step =
    dt, which lets every drone carry on along the joint backup when newer commands do not arrive.

    Times are integers [ns]: ROS times near the wall-clock epoch (1.8e9 s) resolve only about
    240 ns as float seconds, less than a grid comparison needs (a float lookup there returned
    the previous input in half of the cases).
    """
    due = None
    for c in schedule:
        if c[0] <= t_ns:
            due = c
        else:
            break
    if due is None:
        return None
    t0, inputs, step_ns = due
    k = (int(t_ns) - int(t0)) // int(step_ns)
    return inputs[k] if k < len(inputs) else None


def propagate(state: np.ndarray, t_from_ns: int, t_to_ns: int, schedule: list, dt_ns: int, u_max: float) -> np.ndarray:
    """State of one drone at ``t_to_ns`` from ``state`` at ``t_from_ns`` under a command schedule (times [ns]).

    Commands take effect on the control grid t = k dt (``dt_ns`` [ns]), so the span is cut at
    the grid points (and at ``t_to_ns``): each piece is integrated exactly with the input in
    force at its start (:func:`command_in_force`), or with :func:`brake_straight` when none is.
    This is what the simulator does for any physics step that divides ``dt`` (e.g. odometry at
    50 Hz with a 10 Hz controller, where ``t_from_ns`` lies between grid points), so a
    controller can predict where a drone will be when its next command takes effect.
    """
    x = np.asarray(state, float).copy()
    t, t_to, dt_ns = int(t_from_ns), int(t_to_ns), int(dt_ns)
    while t < t_to:
        nxt = min(t_to, (t // dt_ns + 1) * dt_ns)
        h = (nxt - t) / NS_PER_S
        u = command_in_force(schedule, t)
        x = brake_straight(x, h, u_max) if u is None else step(x, np.asarray(u, float), h)
        t = nxt
    return x
