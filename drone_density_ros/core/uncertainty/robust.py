"""The robust controller: a nominal swarm planned with tightened constraints, and feedback on the deviation.

:class:`RobustController` wraps any controller (the scenario's MPC, with or without the coordination
layer) built for the *nominal scenario* (:func:`nominal_scenario`): every radius grown by the tube's
z_p, v_max reduced by z_v, u_max by c_max. It keeps a nominal state x_nom, a double integrator without
disturbance, started at the first estimate; each tick the inner controller plans from x_nom (so every
guarantee of a plan holds for the nominal swarm exactly), and every drone is commanded

    u = u_nom + c,   c = -k_p (p_hat - p_nom) - k_v (v_hat - v_nom),

after which x_nom advances along u_nom. Why the true drones then keep r_i + r_j apart and their balls
inside the airspace in continuous time, for every disturbance and estimate error within the declared
bounds, is derived in :mod:`.tube`.

A deviation of the estimate from the nominal state larger than the bounds allow (z + eps) means the
bounds were exceeded (stronger wind, worse odometry): the tick still runs, the event is counted
(``tube_exceeded``) and said in the result's message, since the guarantee no longer holds.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config_checks import ConfigError
from ..controller import ControllerWrapper
from ..dynamics import step
from .tube import Tube, choose_gains, describe, tube_bounds

__all__ = ['RobustController', 'tube_for', 'tube_of', 'nominal_scenario', 'robust_margins', 'judged_run']


def tube_for(scenario) -> Tube:
    """The tube of ``scenario``'s ``uncertainty:`` section (:func:`tube_of`)."""
    return tube_of(scenario.uncertainty, scenario.dt, scenario.v_max, scenario.u_max)


def tube_of(u, dt: float, v_max: float, u_max: float) -> Tube:
    """The tube of the uncertainty settings ``u`` for a control period ``dt`` [s] and limits ``v_max`` [m/s],
    ``u_max`` [m/s^2]: its gains, or the automatic choice (:func:`.tube.choose_gains`). Raises
    :class:`ConfigError` naming the field when the bounds leave no room (no stable gains, or the tube takes the
    whole speed or input limit).
    """
    age = u.max_age_s(dt)
    args = (dt, u.accel_disturbance_max, u.position_noise_m, u.velocity_noise_mps, age)
    if u.feedback_gains == 'auto':
        tube = choose_gains(*args, u.feedback_accel_fraction * u_max, 0.5 * v_max)
        if tube is None:
            raise ConfigError('uncertainty', f'no feedback gains keep the correction within feedback_accel_fraction '
                              f'{u.feedback_accel_fraction:g} x u_max = {u.feedback_accel_fraction * u_max:g} m/s^2 '
                              f'and the velocity deviation within v_max / 2 for these bounds (information up to '
                              f'{age:g} s old): lower the bounds or raise feedback_accel_fraction')
        return tube
    tube = tube_bounds(*u.feedback_gains, *args)
    if tube is None:
        raise ConfigError('uncertainty.feedback_gains', f'{list(u.feedback_gains)} do not make the deviation decay '
                          f'fast enough to bound (spectral radius of the period map above 0.99)')
    for what, value, limit, name in (('correction', tube.c_max, u_max, 'u_max'),
                                     ('velocity deviation', tube.z_v, v_max, 'v_max')):
        if value >= limit:
            raise ConfigError('uncertainty.feedback_gains', f'{list(u.feedback_gains)}: the {what} bound {value:.4g} '
                              f'is not below {name} = {limit:g}: nothing is left for the nominal plan')
    return tube


def nominal_scenario(scenario, tube: Tube):
    """The scenario the nominal swarm is planned in: radii r_i + z_p, v_max - z_v, u_max - c_max, no
    uncertainty. Raises :class:`ConfigError` (field ``uncertainty``) when its starts or goals do not keep the
    grown radii apart and inside the airspace, with the loader's reason.
    """
    from ..problem import resolve_margins
    from ..scenario import validate_drones

    drones = tuple(dataclasses.replace(d, radius=d.radius + tube.z_p) for d in scenario.drones)
    nominal = dataclasses.replace(scenario, drones=drones, v_max=scenario.v_max - tube.z_v,
                                  u_max=scenario.u_max - tube.c_max,
                                  uncertainty=dataclasses.replace(scenario.uncertainty, accel_disturbance_max=0.0,
                                                                  position_noise_m=0.0, velocity_noise_mps=0.0,
                                                                  odom_latency_max_s=0.0, command_latency_max_s=0.0,
                                                                  drop_fraction=0.0))
    try:
        validate_drones(nominal.domain, drones, *resolve_margins(nominal.radii, nominal.v_max, nominal.u_max,
                                                                  nominal.dt, nominal.mpc))
    except ConfigError as exc:
        raise ConfigError('uncertainty', f'the robust tube ({describe(tube)}) grows every radius by {tube.z_p:.4f} m, '
                          f'and then {exc.field}: {exc.problem}') from None
    return nominal


def judged_run(scenario):
    """The run settings a closed loop of ``scenario`` is judged by (:func:`..metrics.classify`). Without
    uncertainty, or for the robust controller, its own: the robust run is judged on the nominal swarm
    (:attr:`RobustController.judged_states`; the true drones are within the tube of it, z_p and z_v). The
    scenario's controller flown on estimates (``robust: false``) is judged on the true states with the goal
    tolerance grown by the estimate error bound eps_p and the rest speed by eps_v (it cannot tell closer).
    """
    u = scenario.uncertainty
    if not u.enabled or u.robust:
        return scenario.run
    from .tube import estimate_error_bounds

    eps_p, eps_v = estimate_error_bounds(u.accel_disturbance_max, u.position_noise_m, u.velocity_noise_mps,
                                         u.max_age_s(scenario.dt))
    return dataclasses.replace(scenario.run, goal_tolerance_m=scenario.run.goal_tolerance_m + eps_p,
                               rest_speed_mps=scenario.run.rest_speed_mps + eps_v)


def robust_margins(radii, v_max: float, u_max: float, dt: float, mpc, tube: Tube) -> tuple[float, float]:
    """(separation, clearance) margins [m] beyond r_i + r_j and r_i that starts and goals need under the tube: the
    nominal scenario's own margins (:func:`..problem.resolve_margins` with grown radii and reduced limits) plus
    2 (z_p + eps_p) and z_p + eps_p (what the loader places and validates drones with): the nominal swarm
    starts at the first estimate, up to eps_p from where the drones are, and must keep its own margins there.
    """
    from ..problem import resolve_margins

    sep, air = resolve_margins(np.asarray(radii, float) + tube.z_p, v_max - tube.z_v, u_max - tube.c_max, dt, mpc)
    return sep + 2.0 * (tube.z_p + tube.eps_p), air + tube.z_p + tube.eps_p


class RobustController(ControllerWrapper):
    """The robust controller of the module docstring (the :class:`..controller.Controller` interface; counters, with
    ``tube_exceeded`` the ticks whose estimates left the bounds, and the safety filter, certifying the nominal plans,
    are the inner controller's).
    """

    def __init__(self, inner, tube: Tube, dt: float):
        self.inner, self.tube, self.dt = inner, tube, float(dt)
        self.gains = np.array([tube.k_p, tube.k_v])
        self.nominal: np.ndarray | None = None

    @property
    def judged_states(self) -> np.ndarray | None:
        """(N, 6): the nominal swarm's state now (after the last tick's period), which the run is judged on
        (:func:`judged_run`); None before the first tick.
        """
        return self.nominal

    def reset(self) -> None:
        """Forget the nominal swarm, the inner controller's plan and its counters."""
        self.inner.reset()
        self.nominal = None

    def solve(self, states, goals, frozen=None, deadline_s=None):
        """One tick from the estimates ``states`` (N, 6) [m, m/s] toward ``goals`` (N, 3) [m]: the inner
        controller's plan for the nominal swarm, its first input plus the deviation feedback.
        """
        estimate = np.asarray(states, dtype=float)
        if self.nominal is None:
            self.nominal = estimate.copy()
        res = self.inner.solve(self.nominal, goals, frozen, deadline_s)
        deviation = estimate - self.nominal
        dev_p, dev_v = np.linalg.norm(deviation[:, :3], axis=1), np.linalg.norm(deviation[:, 3:], axis=1)
        t = self.tube
        beyond = (dev_p > t.z_p + t.eps_p + 1e-9) | (dev_v > t.z_v + t.eps_v + 1e-9)
        correction = -(self.gains[0] * deviation[:, :3] + self.gains[1] * deviation[:, 3:])
        u_nominal = res.u0
        self.nominal = step(self.nominal, u_nominal, self.dt)
        u0 = u_nominal + correction
        backup = None if res.backup_inputs is None else np.concatenate([u0[:, None], res.backup_inputs[:, 1:]], axis=1)
        res = dataclasses.replace(res, u0=u0, backup_inputs=backup)
        if beyond.any():
            self.counters['tube_exceeded'] += 1
            res.message = (f'{res.message}; estimates of drones {np.flatnonzero(beyond).tolist()} are farther from the '
                           f'nominal plan than the uncertainty bounds allow: the robust guarantee does not hold').lstrip('; ')
        return res
