"""The setpoint contract's tube (core/setpoint.py) against an independent simulation of a setpoint drone.

The simulator below is written from the contract alone (nothing of the package's prediction code):
the previous input until the command takes effect at t_e + eps, the command held for the failsafe
timeout T after that, then full braking u_max along the velocity until exactly at rest; 0.5 ms
steps, exact for constant acceleration. Over random and worst-case (adversarial) inputs and
offsets |eps| <= delta, every sampled position stays within e of the certificate's motion
(the command held n_h periods on the grid, then the grid's straight braking), and the worst
cases come close to e (the bound is not vacuous).
"""

import numpy as np
import pytest

from drone_density_ros.core.prediction import rollout
from drone_density_ros.core.domain import Box
from drone_density_ros.core.setpoint import (SetpointContract, airspace_margin_over_switch_times, early_tube_m,
                                             failsafe_backup, hold_steps, tube_radius_m)

V, U, DT = 2.5, 3.0, 0.1
STEP = 5e-4


def true_motion(x, u_prev, u0, eps, contract, t_end):
    """Positions (K, 3) of a setpoint drone at t = 0, STEP, ... (t = 0 at t_e), independent of the package."""
    p, v = np.array(x[:3], float), np.array(x[3:], float)
    t_fail = eps + contract.failsafe_timeout_s
    out = []
    t = -min(eps, 0.0)                       # an early switch: start at t_e + eps, under u0 already
    if eps < 0:                              # the state at t_e + eps under u_prev, back-integrated from x
        p = p + v * eps + 0.5 * u_prev * eps * eps
        v = v + u_prev * eps
        t = eps
    while t < t_end:
        if t >= 0:
            out.append((t, p.copy()))
        if t < eps:
            a = u_prev
        elif t < t_fail:
            a = u0
        else:
            s = np.linalg.norm(v)
            if s <= U * STEP:                 # stops exactly within this step
                p = p + 0.5 * v * (s / U) if s > 0 else p
                v = np.zeros(3)
                t += STEP
                continue
            a = -U * v / s
        p = p + v * STEP + 0.5 * a * STEP * STEP
        v = v + a * STEP
        t += STEP
    return out


def certificate_position(traj, u, t):
    """The certificate's position at time t [s] after t_e: its grid roll-out, exact within a step."""
    h = min(int(t / DT + 1e-12), u.shape[0] - 1)
    tau = t - h * DT
    p, v = traj[h, :3], traj[h, 3:]
    return p + v * tau + 0.5 * u[h] * tau * tau


def deviation(x, u_prev, u0, eps, contract):
    """(largest deviation over the motion [m], its largest per step, the certificate's speed at its failsafe)."""
    n_hold = hold_steps(contract, DT)
    u = failsafe_backup(x[None], u0[None], n_hold, 20, U, DT)[0]
    traj = rollout(x[None], u[None], DT)[0]
    dev, per_step = 0.0, np.zeros(u.shape[0])
    for t, p in true_motion(x, u_prev, u0, eps, contract, u.shape[0] * DT):
        d = float(np.linalg.norm(p - certificate_position(traj, u, t)))
        dev = max(dev, d)
        h = min(int(t / DT), u.shape[0] - 1)
        per_step[h] = max(per_step[h], d)
    return dev, per_step, float(np.linalg.norm(traj[n_hold, 3:]))


def limit(a, bound):
    n = np.linalg.norm(a)
    return a if n <= bound else a * bound / n


def cases(seed, n):
    """Random and worst-case (input along the velocity, reversed, the largest jump) states, inputs, offsets."""
    rng = np.random.default_rng(seed)
    c = SetpointContract()
    delta = c.switch_offset_max_s()
    for k in range(n):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        speed = rng.uniform(0.0, V) if k % 3 else V * rng.uniform(0.5, 0.9)
        x = np.concatenate([rng.uniform(-1, 1, 3), speed * e])
        kind = k % 4
        if kind == 0:      # accelerating along the motion, from the opposite input: the largest jumps
            u0, up = U * e, -U * e
        elif kind == 1:    # braking already, from full acceleration
            u0, up = -U * e, U * e
        elif kind == 2:    # cruising
            u0, up = np.zeros(3), limit(rng.normal(size=3), U)
        else:
            u0, up = limit(rng.normal(size=3) * U, U), limit(rng.normal(size=3) * U, U)
        # keep the held command within v_max (the certificate is refused otherwise)
        for _ in range(20):
            if np.linalg.norm(x[3:] + hold_steps(c, DT) * DT * u0) <= V:
                break
            u0 = 0.5 * u0
        eps = [-delta, delta, rng.uniform(-delta, delta)][k % 3]
        yield x, up, u0, eps, c


@pytest.mark.parametrize('seed', range(3))
def test_the_true_motion_stays_within_the_tube_for_every_offset_up_to_delta(seed):
    worst = 0.0
    for x, up, u0, eps, c in cases(seed, 60):
        dev, per_step, v_on = deviation(x, up, u0, eps, c)
        e = tube_radius_m(u0[None], up[None], np.array([v_on]), c, DT, V, U)[0]
        e_early = early_tube_m(u0[None], up[None], c, DT)[0]
        n_early = len(e_early)
        e_later = tube_radius_m(u0[None], up[None], np.array([v_on]), c, DT, V, U,
                                at_s=DT * np.arange(n_early + 1, len(per_step) + 1))[0]
        assert dev <= e + 1e-6, (dev, e, x.tolist(), up.tolist(), u0.tolist(), eps)
        assert np.all(per_step[:n_early] <= e_early + 1e-6), (per_step, e_early)     # the growing tube, step by step
        assert np.all(per_step[n_early:] <= e_later + 1e-6), (per_step, e_later)
        assert np.all(e_later <= e + 1e-12) and np.all(np.diff(e_later) >= -1e-12)
        worst = max(worst, dev / e)
    assert worst > 0.3                 # the bound is within a small factor of what happens


def test_worst_cases_come_close_to_the_bound_and_a_20_percent_smaller_tube_fails():
    """A cruise command after full acceleration along the motion, delta late: the drone keeps accelerating for
    delta, and its failsafe brakes delta late -- both errors lengthen the stop. Most of the tube is used;
    shrunk by 20 %, some case of the family leaves it."""
    c = SetpointContract()
    delta = c.switch_offset_max_s()
    ratios = []
    for speed in (1.5, 2.0, 2.25):
        for eps in (-delta, delta):
            x = np.array([0, 0, 0, speed, 0, 0.0])
            u0 = np.zeros(3)
            up = np.array([U, 0.0, 0.0])
            dev, _, v_on = deviation(x, up, u0, eps, c)
            e = tube_radius_m(u0[None], up[None], np.array([v_on]), c, DT, V, U)[0]
            ratios.append(dev / e)
    assert max(ratios) <= 1.0 + 1e-6
    assert max(ratios) > 0.8, ratios


def wall_cases(seed, n):
    """A drone by the floor of [0, 5]^3 (clearance 0-5 cm): moving along it, toward it, away from it; inputs
    along the wall, into it, out of it, and the largest jumps."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        p = np.concatenate([rng.uniform(1.5, 3.5, 2), [R + rng.uniform(0.0, 0.05)]])
        along = np.concatenate([rng.normal(size=2), [0.0]])
        along /= np.linalg.norm(along)
        v = rng.uniform(0.0, 2.0) * along + [0.0, 0.0, [0.0, -0.3, 0.4][k % 3]]
        u0 = [U * along, np.array([0, 0, -0.5]), np.array([0, 0, 1.0]), -U * along][k % 4]
        up = [-U * along, np.zeros(3), U * along, limit(rng.normal(size=3) * U, U)][(k // 4) % 4]
        for _ in range(20):                   # the held command within v_max
            if np.linalg.norm(v + 0.3 * u0) <= V:
                break
            u0 = 0.5 * u0
        yield np.concatenate([p, v]), up, u0


R = 1.0


def test_the_airspace_along_the_true_motion_is_a_lower_bound_for_every_switch_time():
    """airspace_margin_over_switch_times (the airspace of the setpoint certificate) against the independent
    simulation: for offsets across [-delta, delta] (the extremes and between the 5 ms samples), the true
    clearance never goes below the margin it reports; and it is tight (within 2 cm in most cases), so a
    drone by a wall that moves along it is not refused for an isotropic tube it does not need. (Without
    the delays modelled, the same cases go up to 18 cm below the margin.)"""
    c = SetpointContract()
    delta = c.switch_offset_max_s()
    box = Box((0.0, 0.0, 0.0), (5.0, 5.0, 5.0))
    gaps = []
    for x, up, u0 in wall_cases(0, 12):
        bound = airspace_margin_over_switch_times(box, x[None], up[None], u0[None], np.array([R]), c, DT, V, U)[0]
        true = min(float(np.min(np.minimum(q, 5.0 - q))) - R
                   for eps in np.r_[np.linspace(-delta, delta, 8), 0.0012, -0.0037]
                   for _, q in true_motion(x, up, u0, eps, c, 2.0))
        assert true >= bound - 1e-9, (true, bound, x.tolist(), up.tolist(), u0.tolist())
        gaps.append(true - bound)
    assert np.mean(np.array(gaps) < 0.02) > 0.5, gaps


def test_at_rest_without_a_command_the_tube_is_zero_and_the_contract_is_checked():
    c = SetpointContract()
    z = np.zeros((1, 3))
    assert tube_radius_m(z, z, np.zeros(1), c, DT, V, U)[0] == 0.0
    with pytest.raises(ValueError, match='latency_max_s'):
        SetpointContract(latency_max_s=float('nan'))
    with pytest.raises(ValueError, match='failsafe_timeout_s'):
        SetpointContract(failsafe_timeout_s=0.0)


def fleet_step(p, v, a, h):
    """Exact constant-acceleration step of every drone (the independent plant)."""
    return p + v * h + 0.5 * a * h * h, v + a * h


def closed_loop(die_at=None, seed=3, scenario='config/paper_cube5_n4.yaml', ticks=400):
    """The scenario's controller with the setpoint filter (what the coordinator runs for setpoint drones: its
    planning room, and the coordination layer when the scenario has one) drives independent setpoint drones
    (commands computed from a state measured one period before they are due, predicted along what was sent, then
    applied delta early, delta late or in between, at random per command); with ``die_at`` the coordinator sends
    nothing from that tick on and the drones hold the last command for the failsafe timeout, then brake at full
    deceleration to rest. Returns (least separation margin, least airspace clearance margin [m], reached), in
    0.5 ms steps."""
    from drone_density_ros.core.controller import make_controller
    from drone_density_ros.core.scenario import load_scenario
    from drone_density_ros.core.setpoint import setpoint_settings

    sc = load_scenario(scenario)
    c = SetpointContract()
    delta = c.switch_offset_max_s()
    mpc = make_controller(sc, **setpoint_settings(sc, c))
    mpc.safety_filter.configure(c)
    rng = np.random.default_rng(seed)
    n, r = sc.n, sc.radii
    p, v = sc.initial_state[:, :3].copy(), np.zeros((n, 3))
    i, j = np.triu_indices(n, 1)
    applied = np.zeros((n, 3))                   # the input the drones hold at t_k
    sent_prev = np.zeros((n, 3))                 # the command sent last tick, due at t_k
    eps_prev = 0.0                               # when it takes effect, relative to t_k [s]
    worst_sep, worst_air, reached = np.inf, np.inf, False
    sub = int(round(DT / STEP))
    for k in range(ticks):
        if die_at is not None and k >= die_at:
            break
        # measured at t_k: predict to t_e = t_k + dt under the last command sent, nominally switched at t_k
        x_meas = np.concatenate([p, v], axis=1)
        x_eff = rollout(x_meas, sent_prev[:, None, :], DT)[:, 1]
        jump = np.linalg.norm(sent_prev - applied, axis=1)        # that switch may still be ahead (late)
        mpc.safety_filter.set_context(sent_prev, jump * delta * (DT + 0.5 * delta), jump * delta)
        cmd = mpc.solve(x_eff, sc.goals).u0
        # this command takes effect at t_k + dt + eps: early ones within [t_k, t_k + dt], late ones in the next
        eps = float(rng.choice([-delta, delta, rng.uniform(-delta, delta)]))
        for s in range(sub):
            t = s * STEP
            if t >= max(eps_prev, 0.0):
                applied = sent_prev                  # the previous command is in force (late: from eps_prev)
            a = cmd if t >= DT + eps else applied    # an early switch of this one
            p, v = fleet_step(p, v, a, STEP)
            d = np.linalg.norm(p[i] - p[j], axis=1) - (r[i] + r[j])
            worst_sep = min(worst_sep, float(d.min()))
            worst_air = min(worst_air, float((sc.domain.clearance(p) - r).min()))
        applied = cmd if eps < 0 else sent_prev
        sent_prev, eps_prev = cmd, eps
        if np.all(np.linalg.norm(p - sc.goals, axis=1) <= sc.run.goal_tolerance_m) and np.abs(v).max() < 0.05:
            reached = True
            break
    if die_at is not None and not reached:
        # the last command (due at t_k, taking effect at eps_prev) is held until eps_prev + T, then the failsafe
        t, t_fail = 0.0, eps_prev + c.failsafe_timeout_s
        while t < 3.0:
            if t >= max(eps_prev, 0.0):
                applied = sent_prev
            if t < t_fail:
                a = applied
            else:
                speed = np.linalg.norm(v, axis=1, keepdims=True)
                stop = speed[:, 0] <= U * STEP
                a = -U * np.divide(v, speed, out=np.zeros_like(v), where=speed > 0)
                a[stop] = 0.0
                p[stop] += 0.5 * v[stop] * speed[stop] / U
                v[stop] = 0.0
            p, v = fleet_step(p, v, a, STEP)
            worst_sep = min(worst_sep, float((np.linalg.norm(p[i] - p[j], axis=1) - (r[i] + r[j])).min()))
            worst_air = min(worst_air, float((sc.domain.clearance(p) - r).min()))
            t += STEP
    return worst_sep, worst_air, reached


def test_closed_loop_with_setpoint_drones_late_or_early_by_up_to_delta_keeps_separation_and_arrives():
    worst_sep, worst_air, reached = closed_loop()
    assert worst_sep >= -1e-9 and worst_air >= -1e-9, (worst_sep, worst_air)
    assert reached


def test_the_default_swap_arrives_with_setpoint_drones_through_the_coordination_layer():
    """Issue 15's missed case: the default N = 6 swap, whose closest goals (2.206 m) are nearer than a setpoint plan
    keeps pairs (2.217 m), jammed under the MPC alone and every plan of the layer ran out of budget; with plans cut
    to the goals' distances the layer's plan brings the independent setpoint drones home within 60 s."""
    worst_sep, worst_air, reached = closed_loop(scenario='config/default.yaml', ticks=600, seed=5)
    assert worst_sep >= -1e-9 and worst_air >= -1e-9, (worst_sep, worst_air)
    assert reached


@pytest.mark.parametrize('die_at', [14, 40])
def test_a_coordinator_that_dies_leaves_setpoint_drones_to_their_failsafe_without_a_collision(die_at):
    worst_sep, worst_air, _ = closed_loop(die_at=die_at, seed=die_at)
    assert worst_sep >= -1e-9 and worst_air >= -1e-9, (worst_sep, worst_air)


@pytest.mark.parametrize('delay', [0.0, 0.013, 0.049, 0.08])
def test_the_delay_estimator_measures_the_true_delay_from_odometry(delay):
    """Commands every 0.1 s, applied ``delay`` after publication by an independent double integrator; odometry at
    20 Hz off the command grid: every measured delay is the true one (to 1e-6 s), and most switches are measured."""
    from drone_density_ros.core.setpoint import DelayEstimator

    rng = np.random.default_rng(int(delay * 1000))
    est = DelayEstimator(V)
    p, v = np.zeros(3), np.zeros(3)
    u_now, pending = np.zeros(3), []
    measured = []
    t = 0
    step = 1_000_000                                   # 1 ms [ns]
    for k in range(4000):
        t = k * step
        if k % 100 == 75:                              # a command published at t_k + 75 ms
            u_new = limit(rng.normal(size=3) * U, U)
            if np.linalg.norm(v + 0.3 * u_new) > 0.9 * V:
                u_new = -0.5 * v / max(np.linalg.norm(v), 1e-9) * U
            est.publish(t, pending[-1][1] if pending else u_now, u_new)
            pending.append((t + round(delay * 1e9), u_new))
        while pending and pending[0][0] <= t:
            u_now = pending.pop(0)[1]
        if k % 50 == 17:                               # odometry at 20 Hz, 17 ms off the grid
            d = est.odometry(t, v)
            if d is not None:
                measured.append(d)
        p, v = fleet_step(p, v, u_now, step * 1e-9)
    assert len(measured) >= 25, len(measured)
    assert np.allclose(measured, delay, atol=1e-6), (min(measured), max(measured))
    assert est.max_s == pytest.approx(delay, abs=1e-6)
