"""The joint MPC problem of Section 3.2 as one frozen value: what every back-end is built from.

Every solver of the package (the structured QP, its Clarabel reference, the exact NLP, the
braking QP of the safety filter) solves an instance of the same problem: N drones with
safety radii r_k in an airspace, the double integrator with period dt, the limits, a
horizon and the cost weights. :class:`MPCProblem` holds exactly those numbers, validated
once, so a solver's constructor takes ``(problem, **its own options)`` instead of the eleven
positional arguments they used to repeat; :meth:`MPCProblem.replace` derives a related
problem (the braking QP: another horizon, other weights, terminal rest, a subset of drones).

Cost (Section 3.2): sum_k [ sum_{h=1..H} q_position ||p_k(h) - g_k||^2 + q_velocity ||v_k(h)||^2
+ sum_{h=0..H-1} r_input ||u_k(h)||^2 ] + q_terminal ||p_k(H) - g_k||^2.
Constraints: ||p_k(h) - p_l(h)|| >= r_k + r_l + m_sep, ||u|| <= u_max, ||v|| <= v_max (2-norms),
the ball of radius r_k + m_air around p_k(h) inside the airspace, and optionally v_k(H) = 0. The
margins m_sep and m_air are what the samples need so that the true constraints (m = 0) hold
in continuous time between them (:mod:`.segments`); the plans are checked against the true
constraints (:func:`.safety.check_plan`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .domain import Domain
from .segments import airspace_margin_m, separation_margin_m
from .speed_margin import SPEED_MARGINS

__all__ = ['MPCProblem', 'resolve_margins']


def resolve_margins(radii, v_max: float, u_max: float, dt: float, settings) -> tuple[float, float]:
    """(separation margin, airspace margin) [m] of :class:`~.scenario.MPCSettings`: its numbers, or for
    ``'auto'`` the continuous-time margins of :mod:`.segments` (separation for the smallest pair distance
    2 min r_k, airspace U dt^2 / 8): the planned samples then keep the true constraints between steps.
    """
    r = np.asarray(radii, dtype=float).reshape(-1)
    sep, air = settings.separation_margin_m, settings.airspace_margin_m
    if sep == 'auto':
        sep = separation_margin_m(2.0 * float(r.min()), v_max, u_max, dt) if r.size else 0.0
    if air == 'auto':
        air = airspace_margin_m(u_max, dt)
    for name, value in (('mpc.separation_margin_m', sep), ('mpc.airspace_margin_m', air)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: must be 'auto' or a non-negative number, got {value!r}")
    return float(sep), float(air)


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """One instance of the joint MPC problem (see the module docstring).

    Attributes
    ----------
    radii : array (N,)
        Safety radii r_k [m] (read-only): what the true constraints and the checks use.
    domain : Domain
        The airspace [m; world frame].
    horizon : int
        H [steps of dt].
    dt : float
        Control period [s].
    v_max, u_max : float
        Speed [m/s] and acceleration [m/s^2] limits (2-norms).
    q_position, q_velocity, r_input, q_terminal : float
        Weights: Qp = q_position I, Qv = q_velocity I, R = r_input I, and the extra terminal
        position weight (paper: 6, 1, 1, 0).
    terminal_rest : bool
        Add v_k(H) = 0 (recursive feasibility).
    separation_margin_m, airspace_margin_m : float
        What the solvers add at the samples [m]: pairs r_k + r_l + separation margin, balls of
        radius r_k + airspace margin (:func:`resolve_margins`; 0 = the paper's problem).
    speed_margin : str
        ``'none'`` or ``'braking'``: pairs are also planned c^2 / (4 u_max) farther apart, c their
        closing speed at the tick (:mod:`.speed_margin`; applied in :meth:`.mpc.JointMPC.tick_for`).
    """

    radii: np.ndarray
    domain: Domain
    horizon: int
    dt: float
    v_max: float
    u_max: float
    q_position: float = 6.0
    q_velocity: float = 1.0
    r_input: float = 1.0
    q_terminal: float = 0.0
    terminal_rest: bool = False
    separation_margin_m: float = 0.0
    airspace_margin_m: float = 0.0
    speed_margin: str = 'none'

    def __post_init__(self):
        radii = np.array(self.radii, dtype=float).reshape(-1)
        if radii.size == 0:
            raise ValueError('drones: the MPC needs at least one drone (N = 0)')
        if not np.all(np.isfinite(radii)) or np.any(radii <= 0):
            raise ValueError('radii: every safety radius must be a positive finite number')
        radii.setflags(write=False)
        object.__setattr__(self, 'radii', radii)
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f'mpc.horizon: must be an integer >= 1, got {self.horizon}')
        object.__setattr__(self, 'horizon', int(self.horizon))
        for name in ('dt', 'v_max', 'u_max'):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name}: must be a positive finite number, got {value}')
            object.__setattr__(self, name, value)
        for name in ('q_position', 'q_velocity', 'q_terminal', 'r_input', 'separation_margin_m', 'airspace_margin_m'):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'mpc.{name}: must be a non-negative finite number, got {value}')
            object.__setattr__(self, name, value)
        object.__setattr__(self, 'terminal_rest', bool(self.terminal_rest))
        if self.speed_margin not in SPEED_MARGINS:
            raise ValueError(f'mpc.speed_margin: must be one of {", ".join(SPEED_MARGINS)}, got {self.speed_margin!r}')

    @property
    def n(self) -> int:
        """Number of drones N."""
        return int(self.radii.size)

    @property
    def planning_radii(self) -> np.ndarray:
        """r_k + airspace margin [m]: the radii of the solvers' airspace rows."""
        return self.radii + self.airspace_margin_m

    def pair_need(self, pairs: np.ndarray) -> np.ndarray:
        """r_k + r_l + separation margin [m] of pairs (P, 2): the solvers' default separation rows."""
        pairs = np.asarray(pairs, int).reshape(-1, 2)
        return self.radii[pairs[:, 0]] + self.radii[pairs[:, 1]] + self.separation_margin_m

    @property
    def weights(self) -> tuple[float, float, float, float]:
        """(q_position, q_velocity, r_input, q_terminal)."""
        return self.q_position, self.q_velocity, self.r_input, self.q_terminal

    def replace(self, **changes) -> MPCProblem:
        """A copy with fields changed (e.g. ``radii=`` a subset, ``horizon=``, weights, ``terminal_rest=``)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_scenario(cls, scenario, **mpc_changes) -> MPCProblem:
        """The problem of a :class:`~.scenario.Scenario` (``mpc_changes`` override its MPC settings)."""
        sc = scenario if not mpc_changes else scenario.replace(mpc=mpc_changes)
        return cls.from_settings(sc.radii, sc.domain, sc.v_max, sc.u_max, sc.dt, sc.mpc)

    @classmethod
    def from_settings(cls, radii, domain: Domain, v_max: float, u_max: float, dt: float, settings) -> MPCProblem:
        """The problem for safety radii [m], an airspace, limits, dt [s] and :class:`~.scenario.MPCSettings`
        (margins resolved by :func:`resolve_margins`).
        """
        r = np.asarray(radii, dtype=float).reshape(-1)
        if r.size and not (np.all(np.isfinite(r)) and np.all(r > 0)):
            raise ValueError('radii: every safety radius must be a positive finite number')
        sep, air = resolve_margins(r, v_max, u_max, dt, settings)
        return cls(radii=r, domain=domain, horizon=settings.horizon, dt=dt,
                   v_max=v_max, u_max=u_max, q_position=settings.q_position, q_velocity=settings.q_velocity,
                   r_input=settings.r_input, q_terminal=settings.q_terminal,
                   terminal_rest=settings.terminal == 'rest', separation_margin_m=sep, airspace_margin_m=air,
                   speed_margin=settings.speed_margin)
