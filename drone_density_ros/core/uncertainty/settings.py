"""The scenario's ``uncertainty:`` section (validated like every other field; default: none, today's behaviour bit for bit)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..config_checks import ConfigError, expect_bool, expect_choice, expect_int, expect_number, shown

__all__ = ['UncertaintySettings', 'UNCERTAINTY_CHECKS', 'DISTURBANCES']

DISTURBANCES = ('gusts', 'pulse', 'none')


@dataclass(frozen=True)
class UncertaintySettings:
    """Bounded uncertainty of the closed loop (:mod:`drone_density_ros.core.uncertainty`).

    Every bound is a Euclidean norm bound on a 3-vector, in the ``world`` frame. All zero (the default,
    and a scenario without the section) is the paper's idealisation: exact states, no wind.

    Attributes
    ----------
    accel_disturbance_max : float
        W [m/s^2]: ||w(t)|| <= W for the acceleration disturbance added to every drone's input (wind
        gusts). The simulated process (:mod:`.world`): piecewise-constant gusts, each held for
        ``gust_hold_s``, direction uniform on the sphere, magnitude uniform in [0, W].
    gust_hold_s : float
        How long one gust lasts [s], rounded up to whole control periods.
    disturbance : str
        What the simulated wind does within the bound W: ``gusts`` (default, above); ``pulse``: only drone
        ``pulse_drone`` is hit, at full strength W against its direction of travel (start to goal) from
        ``pulse_start_s`` for ``pulse_duration_s`` (whole periods): how one drone's perturbation spreads
        through the swarm; ``none``: no wind at all, the bounds still declared (the robust controller's
        margins without their use: the undisturbed reference of the same controller).
    pulse_drone : int
        The drone a ``pulse`` hits (index in scenario order).
    pulse_start_s, pulse_duration_s : float
        When the pulse begins and how long it lasts [s].
    position_noise_m, velocity_noise_mps : float
        E_p [m], E_v [m/s]: the odometry's position and velocity errors (uniform in the ball of that
        radius, independent per message).
    odom_latency_max_s : float
        L_o [s]: an odometry message describes the state up to this long before the tick that uses it
        (uniform in [0, L_o]; its stamp says when, and the estimate is propagated to the tick with the
        inputs commanded since).
    command_latency_max_s : float
        L_c [s]: how long before it takes effect a command is computed (the coordinator's command lead
        in real time; the drones take commands at their stamps). The command for time t uses odometry
        at most L_o + L_c old; the headless engine draws that extra age uniformly in [0, L_c].
    drop_fraction : float
        Fraction of odometry messages lost, in [0, 1); a lost message leaves the previous one, one
        period older, as the newest.
    max_consecutive_drops : int
        S: at most this many messages of a drone are lost in a row (the simulation delivers the next
        one); the guarantee assumes it. The information a command uses is then at most
        A = L_o + L_c + S dt old.
    seed : int
        Seed of the disturbance, noise, latency and drop processes.
    robust : bool
        ``true`` (default): the robust controller of :mod:`.robust` (a nominal plan with tightened
        constraints plus feedback on the estimated deviation; separation guaranteed for every
        realisation within the bounds). ``false``: the scenario's controller applied to the estimates
        as if they were exact (no guarantee: what the robustness is needed for).
    feedback_gains : 'auto' or (float, float)
        (k_p [1/s^2], k_v [1/s]) of the deviation feedback; ``auto`` picks the gains that give the
        smallest position tube while the correction stays within ``feedback_accel_fraction`` u_max
        (:func:`.tube.choose_gains`).
    feedback_accel_fraction : float
        The share of u_max the automatic gains may spend on corrections (the nominal plan gets the rest).
    """

    accel_disturbance_max: float = 0.0
    gust_hold_s: float = 1.0
    disturbance: str = 'gusts'
    pulse_drone: int = 0
    pulse_start_s: float = 1.0
    pulse_duration_s: float = 1.0
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    odom_latency_max_s: float = 0.0
    command_latency_max_s: float = 0.0
    drop_fraction: float = 0.0
    max_consecutive_drops: int = 2
    seed: int = 0
    robust: bool = True
    feedback_gains: Any = 'auto'
    feedback_accel_fraction: float = 0.5

    @property
    def enabled(self) -> bool:
        """Whether any uncertainty is declared (else the closed loop is today's, bit for bit)."""
        return any(getattr(self, name) > 0 for name in (
            'accel_disturbance_max', 'position_noise_m', 'velocity_noise_mps', 'odom_latency_max_s',
            'command_latency_max_s', 'drop_fraction'))

    def max_age_s(self, dt: float) -> float:
        """A [s]: the oldest information a command may rest on, L_o + L_c + S dt (S = 0 without drops)."""
        drops = self.max_consecutive_drops if self.drop_fraction > 0 else 0
        return self.odom_latency_max_s + self.command_latency_max_s + drops * dt


def _gains(value: Any, field: str):
    if value == 'auto':
        return 'auto'
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(field, f"must be 'auto' or a list [k_p, k_v] of two positive numbers, got {shown(value)}")
    return tuple(expect_number(v, f'{field}[{k}]', positive=True, maximum=1e4) for k, v in enumerate(value))


UNCERTAINTY_CHECKS = {
    'accel_disturbance_max': lambda v, f: expect_number(v, f, nonnegative=True, maximum=100.0),
    'gust_hold_s': lambda v, f: expect_number(v, f, positive=True, maximum=1e4),
    'disturbance': lambda v, f: expect_choice(v, f, DISTURBANCES),
    'pulse_drone': lambda v, f: expect_int(v, f, minimum=0),
    'pulse_start_s': lambda v, f: expect_number(v, f, nonnegative=True, maximum=1e4),
    'pulse_duration_s': lambda v, f: expect_number(v, f, positive=True, maximum=1e4),
    'position_noise_m': lambda v, f: expect_number(v, f, nonnegative=True, maximum=100.0),
    'velocity_noise_mps': lambda v, f: expect_number(v, f, nonnegative=True, maximum=100.0),
    'odom_latency_max_s': lambda v, f: expect_number(v, f, nonnegative=True, maximum=10.0),
    'command_latency_max_s': lambda v, f: expect_number(v, f, nonnegative=True, maximum=10.0),
    'drop_fraction': lambda v, f: expect_number(v, f, nonnegative=True, maximum=0.99),
    'max_consecutive_drops': lambda v, f: expect_int(v, f, minimum=1, maximum=100),
    'seed': lambda v, f: expect_int(v, f, minimum=0),
    'robust': expect_bool,
    'feedback_gains': _gains,
    'feedback_accel_fraction': lambda v, f: expect_number(v, f, positive=True, maximum=0.95),
}
"""Field checks of the ``uncertainty:`` section (one line naming the field on bad input)."""
