"""Domains (volume, area, containment, admissible centres) and the double integrator."""

import math

import numpy as np
import pytest

from drone_density_ros.core.domain import Box, Sphere, cube, domain_from_dict
from drone_density_ros.core.dynamics import DoubleIntegrator, clamp_norm, step, transition_matrices
from drone_density_ros.core.config_checks import ConfigError


def test_cube_and_box_geometry():
    c = cube(5.0)
    assert c.volume == 125.0 and c.surface_area == 150.0
    assert np.allclose(c.center, 2.5)
    b = Box((0, 0, 0), (2, 3, 4))
    assert b.volume == 24 and b.surface_area == 2 * (6 + 12 + 8)
    assert c.contains_ball(np.array([1.0, 1.0, 1.0]), 1.0)
    assert not c.contains_ball(np.array([0.99, 2.5, 2.5]), 1.0)
    assert c.clearance(np.array([[2.5, 2.5, 2.5], [-1.0, 2.5, 2.5]])).tolist() == [2.5, -1.0]
    inner = c.admissible_centres(1.0)
    assert inner.lower == (1.0, 1.0, 1.0) and inner.upper == (4.0, 4.0, 4.0)
    with pytest.raises(ValueError, match='does not fit'):
        c.admissible_centres(2.5)


def test_sphere_geometry():
    s = Sphere((1.0, 2.0, 3.0), 3.1)
    assert s.volume == pytest.approx(4 / 3 * math.pi * 3.1 ** 3)
    assert s.surface_area == pytest.approx(4 * math.pi * 3.1 ** 2)
    assert s.contains_ball(np.array([1.0, 2.0, 5.1]), 1.0)
    assert not s.contains_ball(np.array([1.0, 2.0, 5.2]), 1.0)
    assert s.admissible_centres(1.0).radius == pytest.approx(2.1)


@pytest.mark.parametrize('domain', [cube(4.0), Sphere((0, 0, 0), 2.0), Box((-1, 0, 2), (3, 1, 5))])
def test_uniform_samples_lie_inside(domain):
    pts = domain.sample_uniform(np.random.default_rng(0), 500)
    assert np.all(domain.clearance(pts) >= 0)
    assert domain_from_dict(domain.to_dict()) == domain


@pytest.mark.parametrize('spec,msg', [
    ({'type': 'cube', 'side': -1}, 'domain.side: must be positive'),
    ({'type': 'cube', 'side': 'five'}, 'domain.side: must be a number'),
    ({'type': 'sphere', 'radius': 3, 'centre': [0, 0]}, 'domain.centre: must have 3 components'),
    ({'type': 'torus'}, "domain.type: must be one of"),
    ({'type': 'cube', 'side': 5, 'sides': 4}, 'domain.sides: unknown key'),
    ({'type': 'box', 'lower': [0, 0, 0], 'upper': [1, 0, 1]}, 'upper'),
])
def test_domain_errors_name_the_field(spec, msg):
    with pytest.raises(ConfigError, match=msg):
        domain_from_dict(spec)


def test_matrices_are_the_papers():
    a, b = transition_matrices(0.1)
    assert np.allclose(a[:3, 3:], 0.1 * np.eye(3)) and np.allclose(a[3:, :3], 0)
    assert np.allclose(b[:3], 0.005 * np.eye(3)) and np.allclose(b[3:], 0.1 * np.eye(3))
    x = np.arange(6.0)
    u = np.array([0.3, -0.2, 1.0])
    assert np.allclose(step(x, u, 0.1), a @ x + b @ u)


@pytest.mark.parametrize('k', [1, 7, 40])
def test_constant_acceleration_matches_closed_form(k):
    dt = 0.1
    x = np.array([1.0, -2.0, 0.5, 0.3, 0.0, -0.4])
    u = np.array([0.5, 1.0, -0.25])
    for _ in range(k):
        x = step(x, u, dt)
    t = k * dt
    p0, v0 = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.0, -0.4])
    assert np.allclose(x[:3], p0 + v0 * t + 0.5 * u * t * t, atol=1e-12)
    assert np.allclose(x[3:], v0 + u * t, atol=1e-12)


def test_plant_enforces_two_norm_limits():
    plant = DoubleIntegrator(v_max=2.5, u_max=3.0)
    x = np.zeros((2, 6))
    x[1, 3:] = [2.4, 0, 0]
    nxt, u_clamped, v_clamped = plant.step(x, np.array([[2.0, 2.0, 2.0], [3.0, 0, 0]]))
    assert u_clamped.tolist() == [True, False]      # ||(2,2,2)|| = 3.46 > 3 (per-axis bounds would pass)
    assert v_clamped.tolist() == [False, True]      # 2.4 + 0.3 > 2.5
    assert np.linalg.norm(nxt[0, 3:]) == pytest.approx(0.3)
    assert np.linalg.norm(nxt[1, 3:]) == pytest.approx(2.5)
    assert plant.within_limits(nxt)
    assert plant.stopping_time == pytest.approx(2.5 / 3) and plant.stopping_distance == pytest.approx(6.25 / 6)
    with pytest.raises(ValueError, match='u_max'):
        DoubleIntegrator(v_max=1.0, u_max=0.0)
    w, over = clamp_norm(np.array([[3.0, 4.0, 0.0]]), 1.0)
    assert over.tolist() == [True] and np.allclose(w, [[0.6, 0.8, 0.0]])


EPOCH_NS = 1_800_000_000 * 10**9 + 7 * 10**8           # a wall-clock ROS time (about 2027), on the 0.1 s grid


@pytest.mark.parametrize('origin_ns', [0, 3600 * 10**9, EPOCH_NS], ids=['t0', 'hour', 'epoch'])
@pytest.mark.parametrize('physics_dt, t_from', [(0.1, 0.3), (0.1, 0.4), (0.05, 0.35), (0.05, 0.4), (0.02, 0.34),
                                                 (0.02, 0.36), (0.02, 0.4), (0.01, 0.31), (0.01, 0.37)])
def test_propagate_predicts_the_simulator_for_any_physics_step(physics_dt, t_from, origin_ns):
    """The coordinator's prediction equals what drone_sim integrates, also when odometry comes between grid points,
    at sim time near 0 and at wall-clock epochs (integer nanoseconds: float seconds at 1.8e9 s resolve 240 ns).

    (With 50 Hz odometry and whole 0.1 s steps from a stamp like 0.34 s the prediction overshot to 0.54 s, and the
    real-time graph lost separation.) Stamps lie on the simulator's physics grid, as drone_sim snaps them.
    """
    from drone_density_ros.core.prediction import brake_straight, command_in_force, propagate

    ns = 10**9
    rng = np.random.default_rng(int(t_from * 100) + int(1 / physics_dt))
    dt_ns, u_max, validity_ns = ns // 10, 3.0, ns // 10          # commands take effect on the control grid
    x0 = np.concatenate([rng.uniform(0, 5, 3), rng.uniform(-2, 2, 3)])
    schedule = [(origin_ns + k * dt_ns, rng.uniform(-1.5, 1.5, (1, 3)), validity_ns) for k in range(4, 9) if k != 6]
    schedule.append((origin_ns + ns, rng.uniform(-1.5, 1.5, (3, 3)), dt_ns))     # a plan: three inputs, then brake
    step_ns = int(round(physics_dt * ns))
    t_to = origin_ns + 15 * dt_ns
    t = origin_ns + int(round(t_from * ns))
    sim, t0 = x0.copy(), t
    while t < t_to:                               # drone_sim: each physics step with the command in force at its start
        u = command_in_force(schedule, t)
        sim = brake_straight(sim, physics_dt, u_max) if u is None else step(sim, u, physics_dt)
        t += step_ns
    pred = propagate(x0, t0, t_to, schedule, dt_ns, u_max)
    assert np.allclose(pred, sim, atol=1e-9)
    # the same run in relative time gives the same state (what float seconds got wrong by up to 1 m at the epoch)
    rel = [(c[0] - origin_ns, c[1], c[2]) for c in schedule]
    assert np.array_equal(propagate(x0, t0 - origin_ns, t_to - origin_ns, rel, dt_ns, u_max), pred)


def test_command_lookup_at_grid_points_is_exact_at_the_epoch_and_across_a_clock_jump():
    from drone_density_ros.core.prediction import command_in_force

    dt_ns = 10**8
    inputs = np.arange(30, dtype=float).reshape(10, 3)
    for origin in (0, EPOCH_NS):
        sched = [(origin, inputs, dt_ns)]
        for k in range(10):
            assert np.array_equal(command_in_force(sched, origin + k * dt_ns), inputs[k])      # at the grid point
            assert np.array_equal(command_in_force(sched, origin + k * dt_ns + dt_ns - 1), inputs[k])   # 1 ns before
        assert command_in_force(sched, origin - 1) is None and command_in_force(sched, origin + 10 * dt_ns) is None
    # a clock that jumps back (a replayed or restarted /clock): commands of the future are not in force
    assert command_in_force([(EPOCH_NS, inputs, dt_ns)], 5 * dt_ns) is None


def test_brake_straight_stops_at_full_deceleration_for_any_split():
    from drone_density_ros.core.prediction import brake_straight

    x0 = np.array([1.0, 2.0, 3.0, 1.2, -1.6, 0.0])                    # speed 2 m/s
    x = brake_straight(x0, 5.0, 3.0)
    assert np.array_equal(x[3:], np.zeros(3))
    assert np.linalg.norm(x[:3] - x0[:3]) == pytest.approx(2.0 ** 2 / (2 * 3.0))   # v^2 / (2 u)
    y = x0.copy()
    for h in (0.02, 0.3, 0.07, 0.2, 0.11, 4.3):
        y = brake_straight(y, h, 3.0)
    assert np.allclose(y, x, atol=1e-12)
    half = brake_straight(x0, 1.0 / 3.0, 3.0)                        # half the stopping time: half the speed
    assert np.linalg.norm(half[3:]) == pytest.approx(1.0)
