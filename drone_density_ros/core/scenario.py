"""Scenarios: the one YAML format every part of the package reads (nodes, MPC, experiments).

A scenario fixes the airspace, the drones (safety radius, start, goal), the limits, the
control period, the MPC settings and the run settings. Example (``config/default.yaml``)::

    name: cube5_antipodal_n6
    domain: {type: cube, side: 5.0}        # or {type: box, lower, upper} / {type: sphere, radius, centre}
    v_max: 2.5                             # [m/s], 2-norm
    u_max: 3.0                             # [m/s^2], 2-norm
    dt: 0.1                                # [s]
    drones:                                # generated ...
      count: 6
      radius: 1.0                          # [m] (or radii: [...], one per drone)
      generator: antipodal                 # antipodal | random | opposite_faces | crossing
      seed: 0
    # drones:                              # ... or listed
    #   - {radius: 1.0, start: [1, 1, 1], goal: [4, 4, 4]}
    mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
    run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}

Loading validates everything and either returns a complete :class:`Scenario` or raises
:class:`~.config_checks.ConfigError` naming the field and the problem; nothing is half-loaded.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bounds import DELTA3, ball_volume, packing_number
from .domain import Domain, domain_from_dict
from .problem import resolve_margins
from .registry import BACKENDS, SAFETY_FILTERS
from .speed_margin import SPEED_MARGINS
from .coordination.settings import COORDINATION_CHECKS, CoordinationSettings
from .uncertainty.settings import UNCERTAINTY_CHECKS, UncertaintySettings
from .config_checks import (ConfigError, clip, expect_choice, expect_int, expect_mapping,
                         expect_number, expect_str, expect_vector, reject_unknown)
from .limits import MAX_LENGTH_M, MAX_TIME_S, MAX_WEIGHT, check_braking, check_coupling, check_sizes, expect_horizon
from .yaml_safe import read_yaml_file

__all__ = ['DroneSpec', 'MPCSettings', 'RunSettings', 'Scenario', 'GENERATORS', 'load_scenario',
           'scenario_from_dict', 'generate_drones', 'validate_drones', 'TERMINALS']

GENERATORS = ('antipodal', 'random', 'opposite_faces', 'crossing')
TERMINALS = ('none', 'rest')


@dataclass(frozen=True)
class DroneSpec:
    """One drone: safety radius r_i [m], start and goal positions [m; world frame]."""

    radius: float
    start: tuple[float, float, float]
    goal: tuple[float, float, float]


@dataclass(frozen=True)
class MPCSettings:
    """The joint MPC of Section 3.2.

    Attributes
    ----------
    horizon : int
        Prediction horizon H [steps of dt].
    q_position, q_velocity, r_input : float
        Weights: Qp = q_position I, Qv = q_velocity I, R = r_input I (paper: 6, 1, 1).
    q_terminal : float
        Extra weight on ||p(H) - goal||^2 (0 = the paper's cost).
    terminal : str
        ``'none'`` (the paper) or ``'rest'``: v(H) = 0, which makes the receding-horizon
        problem recursively feasible (at the price of speed when H dt < v_max/u_max).
    solver : str
        The back-end that proposes the nominal plans, a name of
        :data:`.registry.BACKENDS`: ``'fast'`` (convexified QP, separation linearised around
        the previous plan) or ``'exact'`` (nonconvex problem through CasADi + IPOPT), or a
        plug-in (``'package.module:Factory'``, see :mod:`.registry`).
    max_sqp_iterations : int
        Re-linearisations per tick for the fast solver (at most).
    sqp_tolerance_m : float
        The fast solver stops re-linearising once the planned positions moved less than this
        [m] from the points the separation was linearised at (0 = always
        ``max_sqp_iterations``). The tangent half-spaces then differ from the converged ones
        by O(tolerance^2 / (r_k + r_l)); safety does not depend on it (every plan is checked
        against the true constraints).
    separation_margin_m : float or 'auto'
        Extra distance every planned pair keeps at the control steps [m]. The paper's
        constraints hold at the steps t = k dt only; between steps two drones can come closer.
        ``'auto'`` (default): the margin that makes the samples' separation hold in continuous
        time, sqrt((2 r_min + U dt^2/4)^2 + (V dt)^2) - 2 r_min (:mod:`.segments`; 2.3 cm for
        r = 1 m, V = 2.5 m/s, U = 3 m/s^2, dt = 0.1 s); 0 is the paper's problem. Whatever the
        margin, every applied plan is checked against the true constraints in continuous time
        (:func:`.safety.check_plan`): the margin decides how often a plan passes, not safety.
        Starts and goals must be this much farther apart than r_i + r_j.
    speed_margin : str
        ``'none'`` (default) or ``'braking'``: every pair is also planned c^2 / (4 u_max) farther apart,
        c its closing speed [m/s] at the tick (the distance it closes when both drones brake along
        their line of centres): fast closing pairs keep their braking room, slow ones pack as close as
        ``separation_margin_m`` allows (the paper's Section 6; :mod:`.speed_margin`). Changes plans,
        never the guarantee (the checks and the safety filter are the same).
    airspace_margin_m : float or 'auto'
        Extra clearance every planned safety ball keeps from the airspace boundary at the
        steps [m]. ``'auto'`` (default): U dt^2 / 8, which keeps the ball inside a convex
        airspace in continuous time (3.75 mm for U = 3 m/s^2, dt = 0.1 s); 0: the paper's
        problem. Starts and goals need a clearance of r + this margin.
    symmetry_break : float
        Breaks the saddle of symmetric swaps deterministically (the paper's code adds an
        unseeded random 0.05 m/s^2 nudge instead): the largest tilt [rad] of the linearised
        separation normals toward a seeded direction per pair (``fast``), and, times 5, the
        weight of the seeded per-pair tie-break term near contact in the cost (``exact``,
        see :mod:`.backends.exact_nlp`). 0 turns both off.
    seed : int
        Seed of the symmetry break.
    safety_filter : str
        What decides which plan is applied, a name of :data:`.registry.SAFETY_FILTERS`:
        ``'braking'`` (default) accepts a nominal plan only if, from the state its first
        input leads to, a verified plan to rest exists (straight braking, else a braking QP);
        it becomes the backup the controller falls back to. Keeps the loop out of states
        from which no safe input exists, which a short horizon without terminal condition
        otherwise reaches. ``'none'``: the paper's problem (a checked plan is its own backup).
        The booleans of earlier versions are read as ``true`` = ``'braking'``, ``false`` =
        ``'none'``. See :mod:`.safety_filter`.
    """

    horizon: int = 5
    q_position: float = 6.0
    q_velocity: float = 1.0
    r_input: float = 1.0
    q_terminal: float = 0.0
    terminal: str = 'none'
    solver: str = 'fast'
    max_sqp_iterations: int = 2
    sqp_tolerance_m: float = 0.05
    separation_margin_m: float | str = 'auto'
    speed_margin: str = 'none'
    airspace_margin_m: float | str = 'auto'
    symmetry_break: float = 0.1
    seed: int = 0
    safety_filter: str = 'braking'


@dataclass(frozen=True)
class RunSettings:
    """When a closed-loop run ends and how it is classified (see :mod:`.metrics`).

    Attributes
    ----------
    time_limit_s : float
        Simulated-time limit [s] (never wall-clock).
    goal_tolerance_m : float
        A drone has reached its goal within this distance [m] ...
    rest_speed_mps : float
        ... and below this speed [m/s].
    deadlock_window_s : float
        Window W [s] over which progress is measured.
    deadlock_progress_m : float
        Progress below this [m] over the window (sum over drones of the decrease of each
        drone's best distance to its goal so far) while not reached is a deadlock.
    """

    time_limit_s: float = 60.0
    goal_tolerance_m: float = 0.1
    rest_speed_mps: float = 0.1
    deadlock_window_s: float = 10.0
    deadlock_progress_m: float = 0.1


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario (see the module docstring for the YAML form)."""

    name: str
    domain: Domain
    drones: tuple[DroneSpec, ...]
    v_max: float
    u_max: float
    dt: float = 0.1
    mpc: MPCSettings = field(default_factory=MPCSettings)
    run: RunSettings = field(default_factory=RunSettings)
    description: str = ''
    coordination: CoordinationSettings = field(default_factory=CoordinationSettings)
    uncertainty: UncertaintySettings = field(default_factory=UncertaintySettings)

    @property
    def n(self) -> int:
        """Number of drones N."""
        return len(self.drones)

    @property
    def radii(self) -> np.ndarray:
        """Safety radii r_i [m], shape (N,)."""
        return np.array([d.radius for d in self.drones], dtype=float)

    @property
    def starts(self) -> np.ndarray:
        """Start positions [m], shape (N, 3)."""
        return np.array([d.start for d in self.drones], dtype=float).reshape(-1, 3)

    @property
    def goals(self) -> np.ndarray:
        """Goal positions [m], shape (N, 3)."""
        return np.array([d.goal for d in self.drones], dtype=float).reshape(-1, 3)

    @property
    def initial_state(self) -> np.ndarray:
        """(N, 6) states at rest at the starts."""
        return np.hstack([self.starts, np.zeros((self.n, 3))])

    def replace(self, **changes) -> Scenario:
        """A copy with fields changed. ``mpc`` and ``run`` may be given as dicts of changes, which are
        validated by the same field checks as the file (so ``ConfigError`` names e.g. ``mpc.horizon``).
        """
        for key, checks in (('mpc', _MPC_CHECKS), ('run', _RUN_CHECKS), ('coordination', COORDINATION_CHECKS),
                            ('uncertainty', UNCERTAINTY_CHECKS)):
            if isinstance(changes.get(key), Mapping):
                spec = changes[key]
                reject_unknown(spec, checks, key)
                changes[key] = dataclasses.replace(getattr(self, key),
                                                   **{k: checks[k](v, f'{key}.{k}') for k, v in spec.items()})
        out = dataclasses.replace(self, **changes)
        if out.mpc.horizon != self.mpc.horizon:
            check_coupling(out.n, float(out.radii.max()), out.domain, out.mpc.horizon, out.dt, out.v_max, out.u_max)
        return out

    def to_dict(self) -> dict[str, Any]:
        """YAML form with the drones listed explicitly (round-trips through :func:`scenario_from_dict`)."""
        return {
            'name': self.name, 'description': self.description, 'domain': self.domain.to_dict(),
            'v_max': self.v_max, 'u_max': self.u_max, 'dt': self.dt,
            'drones': [{'radius': float(d.radius), 'start': [float(v) for v in d.start], 'goal': [float(v) for v in d.goal]}
                       for d in self.drones],
            'mpc': dataclasses.asdict(self.mpc), 'run': dataclasses.asdict(self.run),
            **({'coordination': {**dataclasses.asdict(self.coordination),
                                 'lattice_divisions': list(self.coordination.lattice_divisions)}}
               if self.coordination.enabled else {}),
            **({'uncertainty': {**dataclasses.asdict(self.uncertainty),
                                'feedback_gains': (self.uncertainty.feedback_gains if self.uncertainty.feedback_gains == 'auto'
                                                   else list(self.uncertainty.feedback_gains))}}
               if self.uncertainty.enabled else {}),
        }


# ---------------------------------------------------------------------------------------
# Parsing


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file; errors name the file and the field.

    The file is read by :func:`.yaml_safe.read_yaml_file`: at most 1 MiB of UTF-8, no duplicate keys,
    bounded nesting, nodes and aliases (:data:`.yaml_safe.SCENARIO_LIMITS`).
    """
    p = Path(path)
    name = clip(str(p), 200)
    try:
        data = read_yaml_file(p, source=name)
    except OSError as exc:
        raise ConfigError(name, f'cannot read scenario file: {exc.strerror or exc}') from None
    if data is None:
        raise ConfigError(name, 'the scenario file is empty')
    try:
        return scenario_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f'{clip(p.name, 200)}: {exc.field}', exc.problem) from None


_TOP_KEYS = {'name', 'description', 'domain', 'drones', 'v_max', 'u_max', 'dt', 'mpc', 'run', 'coordination',
             'uncertainty'}


def _dataclass_from(spec: Any, cls, field_name: str, checks: dict):
    spec = expect_mapping(spec if spec is not None else {}, field_name)
    names = {f.name for f in dataclasses.fields(cls)}
    reject_unknown(spec, names, field_name)
    values = {}
    for name, value in spec.items():
        values[name] = checks[name](value, f'{field_name}.{name}')
    return cls(**values)


_MPC_CHECKS = {
    'horizon': expect_horizon,
    'q_position': lambda v, f: expect_number(v, f, nonnegative=True, maximum=MAX_WEIGHT),
    'q_velocity': lambda v, f: expect_number(v, f, nonnegative=True, maximum=MAX_WEIGHT),
    'r_input': lambda v, f: expect_number(v, f, positive=True, maximum=MAX_WEIGHT),
    'q_terminal': lambda v, f: expect_number(v, f, nonnegative=True, maximum=MAX_WEIGHT),
    'terminal': lambda v, f: expect_choice(v, f, TERMINALS),
    'solver': lambda v, f: BACKENDS.check(v, f),
    'max_sqp_iterations': lambda v, f: expect_int(v, f, minimum=1, maximum=50),
    'sqp_tolerance_m': lambda v, f: expect_number(v, f, nonnegative=True),
    'separation_margin_m': lambda v, f: v if v == 'auto' else expect_number(v, f, nonnegative=True, maximum=100.0),
    'airspace_margin_m': lambda v, f: v if v == 'auto' else expect_number(v, f, nonnegative=True, maximum=100.0),
    'speed_margin': lambda v, f: expect_choice(v, f, SPEED_MARGINS),
    'symmetry_break': lambda v, f: expect_number(v, f, nonnegative=True),
    'seed': lambda v, f: expect_int(v, f, minimum=0),
    'safety_filter': lambda v, f: SAFETY_FILTERS.check(_filter_name(v), f),
}

def _filter_name(value: Any) -> Any:
    """``mpc.safety_filter``: a name, or the boolean of earlier versions (true = braking, false = none)."""
    if isinstance(value, bool):
        return 'braking' if value else 'none'
    return value


_RUN_CHECKS = {
    'time_limit_s': lambda v, f: expect_number(v, f, positive=True, maximum=MAX_TIME_S),
    'goal_tolerance_m': lambda v, f: expect_number(v, f, positive=True),
    'rest_speed_mps': lambda v, f: expect_number(v, f, positive=True),
    'deadlock_window_s': lambda v, f: expect_number(v, f, positive=True, maximum=MAX_TIME_S),
    'deadlock_progress_m': lambda v, f: expect_number(v, f, nonnegative=True),
}


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a :class:`Scenario` from its YAML form (see module docstring)."""
    data = expect_mapping(data, 'scenario')
    reject_unknown(data, _TOP_KEYS, '')
    for key in ('domain', 'drones', 'v_max', 'u_max'):
        if key not in data:
            raise ConfigError(key, 'required field is missing')
    name = expect_str(data.get('name', 'scenario'), 'name')
    description = expect_str(data.get('description', ''), 'description')
    domain = domain_from_dict(data['domain'], 'domain')
    v_max = expect_number(data['v_max'], 'v_max', positive=True, maximum=MAX_LENGTH_M)
    u_max = expect_number(data['u_max'], 'u_max', positive=True, maximum=MAX_LENGTH_M)
    dt = expect_number(data.get('dt', 0.1), 'dt', positive=True, maximum=10.0)
    check_braking(v_max, u_max, dt)
    mpc = _dataclass_from(data.get('mpc'), MPCSettings, 'mpc', _MPC_CHECKS)
    run = _dataclass_from(data.get('run'), RunSettings, 'run', _RUN_CHECKS)
    coordination = _dataclass_from(data.get('coordination'), CoordinationSettings, 'coordination', COORDINATION_CHECKS)
    uncertainty = _dataclass_from(data.get('uncertainty'), UncertaintySettings, 'uncertainty', UNCERTAINTY_CHECKS)
    check_sizes(data['drones'], domain, dt, run.time_limit_s,   # before anything is allocated per drone or step
                horizon=mpc.horizon, v_max=v_max, u_max=u_max)

    tube = None
    if uncertainty.enabled and uncertainty.robust:      # the robust tube grows what starts and goals must keep
        from .uncertainty.robust import robust_margins, tube_of

        tube = tube_of(uncertainty, dt, v_max, u_max)

    def margins(radii) -> tuple[float, float]:          # what the controller keeps at the steps (MPCSettings)
        if tube is not None:
            return robust_margins(radii, v_max, u_max, dt, mpc, tube)
        return resolve_margins(radii, v_max, u_max, dt, mpc)

    # a generated population is pulled inward by the clearance margin after placing, which can take up to twice it
    # from a pair: under a robust tube (centimetres, not millimetres) placing leaves room for that
    drones = _parse_drones(data['drones'], domain, margins, pull_room=tube is not None)
    if uncertainty.disturbance == 'pulse' and uncertainty.pulse_drone >= len(drones):
        raise ConfigError('uncertainty.pulse_drone', f'must name one of the {len(drones)} drones (0 to {len(drones) - 1}), '
                                                     f'got {uncertainty.pulse_drone}')
    validate_drones(domain, drones, *margins([d.radius for d in drones]),
                    margins_from=None if tube is None else 'uncertainty: the robust tube, the nominal plan\'s margins and the '
                                                          'first estimate\'s error (core/uncertainty/robust.py)')
    return Scenario(name=name, domain=domain, drones=drones, v_max=v_max, u_max=u_max, dt=dt,
                    mpc=mpc, run=run, description=description, coordination=coordination, uncertainty=uncertainty)


_GEN_KEYS = {'count', 'radius', 'radii', 'generator', 'seed', 'margin_m', 'min_travel_m'}


def _parse_drones(spec: Any, domain: Domain, margins, pull_room: bool = False) -> tuple[DroneSpec, ...]:
    """The drones of ``spec`` (a list, or a generator's settings); ``margins(radii) -> (separation, clearance)``
    [m] are the controller's margins a generated population is placed with (``pull_room``: pairs placed twice the
    clearance margin farther apart, which the pull inward of :func:`generate_drones` may take).
    """
    if isinstance(spec, list):
        if not spec:
            raise ConfigError('drones', 'the list is empty: at least one drone is required')
        out = []
        for i, item in enumerate(spec):
            f = f'drones[{i}]'
            item = expect_mapping(item, f)
            reject_unknown(item, {'radius', 'start', 'goal', 'name'}, f)
            for key in ('radius', 'start', 'goal'):
                if key not in item:
                    raise ConfigError(f'{f}.{key}', 'required field is missing')
            out.append(DroneSpec(expect_number(item['radius'], f'{f}.radius', positive=True),
                                 tuple(expect_vector(item['start'], f'{f}.start')),
                                 tuple(expect_vector(item['goal'], f'{f}.goal'))))
        return tuple(out)
    spec = expect_mapping(spec, 'drones')
    reject_unknown(spec, _GEN_KEYS, 'drones')
    if 'count' not in spec:
        raise ConfigError('drones.count', 'required field is missing (or list the drones explicitly)')
    count = expect_int(spec['count'], 'drones.count', minimum=1)
    if 'radii' in spec:
        if 'radius' in spec:
            raise ConfigError('drones.radii', "give either 'radius' or 'radii', not both")
        if not isinstance(spec['radii'], list) or len(spec['radii']) != count:
            raise ConfigError('drones.radii', f'must be a list of {count} radii (one per drone)')
        radii = np.array([expect_number(r, f'drones.radii[{i}]', positive=True) for i, r in enumerate(spec['radii'])])
    else:
        if 'radius' not in spec:
            raise ConfigError('drones.radius', 'required field is missing')
        radii = np.full(count, expect_number(spec['radius'], 'drones.radius', positive=True))
    generator = expect_choice(spec.get('generator', 'antipodal'), 'drones.generator', GENERATORS)
    seed = expect_int(spec.get('seed', 0), 'drones.seed', minimum=0)
    margin = expect_number(spec.get('margin_m', 0.1), 'drones.margin_m', nonnegative=True)
    min_travel = expect_number(spec.get('min_travel_m', 1.0), 'drones.min_travel_m', nonnegative=True)
    check_packing_bound(domain, radii, 'drones.count')
    sep, clear = margins(radii)
    starts, goals = generate_drones(generator, domain, radii, seed, margin_m=max(margin, sep + (2 * clear if pull_room else 0.0)),
                                    min_travel_m=min_travel,
                                    clearance_margin_m=clear)
    return tuple(DroneSpec(float(r), tuple(map(float, s)), tuple(map(float, g))) for r, s, g in zip(radii, starts, goals))


def check_packing_bound(domain: Domain, radii: np.ndarray, field_name: str) -> None:
    """Refuse populations whose safety balls cannot fit: sum V(B_ri) > delta3 |Omega| (Thm 1)."""
    radii = np.asarray(radii, float)
    total = float(sum(ball_volume(r) for r in radii))
    if total > DELTA3 * domain.volume * (1 + 1e-12):
        r_max = float(radii.max())
        bound = packing_number(domain.volume, r_max)
        raise ConfigError(field_name, (
            f'{len(radii)} drones exceed the packing bound of Theorem 1: their safety balls total '
            f'{total:.1f} m^3 > delta3*|Omega| = {DELTA3 * domain.volume:.1f} m^3; with r = {r_max:g} m '
            f'at most N <= {math.floor(bound)} (delta3|Omega|/V(B_r) = {bound:.2f}) fit'))


def validate_drones(domain: Domain, drones: tuple[DroneSpec, ...], separation_margin_m: float = 0.0,
                    clearance_margin_m: float = 0.0, margins_from: str | None = None) -> None:
    """Every start and goal ball inside the domain with ``clearance_margin_m`` to spare, starts (and goals)
    pairwise >= r_i + r_j + ``separation_margin_m``: what the controller keeps at every step (its
    continuous-time margins, :class:`MPCSettings`), so it can plan from the first tick and stop at the goals.
    ``margins_from`` says where the margins come from when not from the ``mpc`` section (the robust tube).
    """
    if not drones:
        raise ConfigError('drones', 'at least one drone is required')
    radii = np.array([d.radius for d in drones])
    sep, extra = float(separation_margin_m), float(clearance_margin_m)
    for with_margin in (False, True):                  # the true constraints first, for both starts and goals
        for key in ('start', 'goal'):
            pts = np.array([getattr(d, key) for d in drones], float)
            _check_points(domain, key, pts, radii, sep if with_margin else 0.0, extra if with_margin else 0.0,
                          margins_from)
    check_packing_bound(domain, radii, 'drones')


def _check_points(domain: Domain, key: str, pts: np.ndarray, radii: np.ndarray, sep: float, extra: float,
                  margins_from: str | None = None) -> None:
    """Starts or goals (``key``): balls inside with ``extra`` [m] to spare, pairwise >= r_i + r_j + ``sep`` [m]."""
    def why(name: str, what: str, move: str) -> str:
        if margins_from:
            return f'({margins_from}): {move} or lower the uncertainty bounds'
        return f'(mpc.{name}, the margin that keeps {what} between the steps): {move} or set mpc.{name}: 0'

    clear = domain.clearance(pts)
    for i in np.flatnonzero(clear < radii + extra - 1e-9):
        if not extra or clear[i] < radii[i] - 1e-9:
            raise ConfigError(f'drones[{i}].{key}', (
                f'the safety ball of radius {radii[i]:g} m at {np.round(pts[i], 4).tolist()} leaves the domain '
                f'(boundary clearance {clear[i]:.3f} m < r = {radii[i]:g} m)'))
        raise ConfigError(f'drones[{i}].{key}', (
            f'{np.round(pts[i], 4).tolist()} has boundary clearance {clear[i]:.4f} m; the controller keeps '
            f'r + {extra:.4g} m = {radii[i] + extra:.4f} m at every step '
            + why('airspace_margin_m', 'the ball inside', 'move it inward')))
    if len(pts) < 2:
        return
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    need = radii[:, None] + radii[None, :]
    bad = np.argwhere(np.triu(d < need + sep - 1e-9, 1))
    if not len(bad):
        return
    i, j = bad[0]
    if not sep or d[i, j] < need[i, j] - 1e-9:
        raise ConfigError(f'drones[{i}].{key}', (
            f'{key}s of drones {i} and {j} are {d[i, j]:.3f} m apart, closer than r_{i} + r_{j} = {need[i, j]:g} m'))
    raise ConfigError(f'drones[{i}].{key}', (
        f'{key}s of drones {i} and {j} are {d[i, j]:.4f} m apart; the controller keeps pairs '
        f'r_{i} + r_{j} + {sep:.4g} m = {need[i, j] + sep:.4f} m apart at every step '
        + why('separation_margin_m', 'them separated', 'move them apart')))


# ---------------------------------------------------------------------------------------
# Generators


def generate_drones(kind: str, domain: Domain, radii: np.ndarray, seed: int, margin_m: float = 0.1,
                    min_travel_m: float = 1.0, attempts: int = 40,
                    clearance_margin_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Starts and goals for ``len(radii)`` drones, deterministic in ``seed``.

    * ``antipodal``: random separated starts; goal = point reflection of the start through
      the domain centre (as in the paper's code), so the goals are separated too.
    * ``random``: starts and goals each an independent random separated set.
    * ``opposite_faces``: starts in a slab at the low-x side (even drones) or high-x side
      (odd drones), goal = point reflection through the centre: two-way traffic across the
      mid-plane, the cut-set situation of Theorem 4.
    * ``crossing``: evenly spaced on a horizontal circle around the centre (or, when a
      circle is too small, a Fibonacci sphere), each drone to the opposite point.

    Separation used when placing: r_i + r_j + ``margin_m``; every drone travels at least
    ``min_travel_m``. Centres are drawn where a ball of the largest radius fits, then pulled
    inward until each ball has ``clearance_margin_m`` to spare (the controller's airspace
    margin; a move of at most that much, so pairs keep r_i + r_j + ``margin_m`` less twice
    it). Raises :class:`ConfigError` on ``drones.count`` when no placement is found in
    ``attempts`` restarts.
    """
    starts, goals = _place(kind, domain, radii, seed, margin_m, min_travel_m, attempts)
    if clearance_margin_m > 0:
        r = np.asarray(radii, float)
        starts, goals = (domain.project_inside(p, r + clearance_margin_m) for p in (starts, goals))
    return starts, goals


def _place(kind, domain, radii, seed, margin_m, min_travel_m, attempts):
    """The placement of :func:`generate_drones`, before the pull inward."""
    radii = np.asarray(radii, float)
    n = len(radii)
    rng = np.random.default_rng(seed)
    region = domain.admissible_centres(float(radii.max()))
    centre = domain.center
    if kind == 'crossing':
        return _crossing(domain, radii, rng, margin_m)
    for _ in range(attempts):
        if kind == 'antipodal':
            starts = _sequential(region, radii, rng, margin_m,
                                 accept=lambda p: 2 * np.linalg.norm(p - centre) >= min_travel_m)
            if starts is not None:
                return starts, 2 * centre - starts
        elif kind == 'random':
            starts = _sequential(region, radii, rng, margin_m)
            goals = _sequential(region, radii, rng, margin_m) if starts is not None else None
            if goals is not None and np.all(np.linalg.norm(goals - starts, axis=1) >= min_travel_m):
                return starts, goals
        elif kind == 'opposite_faces':
            lo, hi = region.bounding_box
            slab = max(0.25 * (hi[0] - lo[0]), 1e-6)
            side = np.where(np.arange(n) % 2 == 0, -1.0, 1.0)

            def in_slab(p, i, side=side, depth=0.5 * (hi[0] - lo[0]) - slab):
                return side[i] * (p[0] - centre[0]) >= depth and 2 * np.linalg.norm(p - centre) >= min_travel_m

            starts = _sequential(region, radii, rng, margin_m, accept_i=in_slab)
            if starts is not None:
                return starts, 2 * centre - starts
        else:
            raise ConfigError('drones.generator', f"must be one of {', '.join(GENERATORS)}, got {kind!r}")
    placed = _lattice_subset(kind, region, radii, rng, margin_m, min_travel_m, centre)
    if placed is None and kind == 'antipodal':
        placed = _antipodal_pairs(region, radii, rng, margin_m, min_travel_m, centre, attempts)
    if placed is not None:
        return placed
    raise ConfigError('drones.count', (
        f'could not place {n} drones ({kind}, seed {seed}) with pairwise separation r_i + r_j + '
        f'{margin_m:g} m in {attempts} attempts; lower the count or the radius'))


def _lattice_subset(kind, region, radii, rng, margin, min_travel, centre):
    """Dense fallback when random addition gets stuck: a random subset of the best lattice
    with spacing 2 r_max + margin (antipodal and random kinds only).
    """
    from .packing import best_lattice_points

    if kind not in ('antipodal', 'random'):
        return None
    n = len(radii)
    pts, _ = best_lattice_points(region, 2 * float(radii.max()) + margin)
    if kind == 'antipodal':
        pts = pts[2 * np.linalg.norm(pts - centre, axis=1) >= min_travel]
        if len(pts) < n:
            return None
        starts = pts[rng.permutation(len(pts))[:n]]
        return starts, 2 * centre - starts
    if len(pts) < n:
        return None
    for _ in range(200):
        starts = pts[rng.permutation(len(pts))[:n]]
        goals = pts[rng.permutation(len(pts))[:n]]
        if np.all(np.linalg.norm(goals - starts, axis=1) >= min_travel):
            return starts, goals
    return None


def _antipodal_pairs(region, radii, rng, margin, min_travel, centre, attempts, tries_per_pair: int = 4000):
    """Last resort of ``antipodal`` in tight domains: starts in point-symmetric pairs p, 2c - p,
    so each pair swaps places (the paper's symmetric swap). With an odd count one drone is
    placed alone. Finds e.g. the only placement of two r = 1.5 m drones in [0,5]^3 (opposite
    corners of the admissible cube), which independent random starts almost never hit.
    """
    n = len(radii)
    for _ in range(attempts):
        pts = np.zeros((0, 3))
        for i in range(0, n, 2):
            pair = i + 1 < n
            r_a = radii[i]
            r_b = radii[i + 1] if pair else 0.0
            cand = region.sample_uniform(rng, tries_per_pair)
            twin = 2 * centre - cand
            ok = 2 * np.linalg.norm(cand - centre, axis=1) >= max(min_travel, (r_a + r_b + margin) if pair else 0.0)
            if len(pts):
                placed_r = radii[:len(pts)]
                ok &= np.all(np.linalg.norm(cand[:, None] - pts[None], axis=-1) >= placed_r + r_a + margin, axis=1)
                if pair:
                    ok &= np.all(np.linalg.norm(twin[:, None] - pts[None], axis=-1) >= placed_r + r_b + margin, axis=1)
            idx = np.flatnonzero(ok)
            if not len(idx):
                break
            k = idx[0]
            pts = np.vstack([pts, cand[k:k + 1]] + ([twin[k:k + 1]] if pair else []))
        if len(pts) == n:
            return pts, 2 * centre - pts
    return None


PLACEMENT_CHUNK = 128
"""Candidates :func:`_sequential` tests against the placed drones at once: the first acceptable one of the
4000 drawn is found after a chunk or two while the domain is not full (1000 drones: seconds, not minutes)."""


def _sequential(region: Domain, radii: np.ndarray, rng: np.random.Generator, margin: float,
                accept=None, accept_i=None, tries_per_drone: int = 4000) -> np.ndarray | None:
    """Random sequential addition of separated points in ``region`` (None when stuck): each drone takes the
    first of ``tries_per_drone`` uniform candidates that keeps r_i + r_j + ``margin`` from every placed drone
    and passes ``accept`` / ``accept_i``, tested :data:`PLACEMENT_CHUNK` candidates at a time.
    """
    pts = np.zeros((len(radii), 3))
    for i, r in enumerate(radii):
        cand = region.sample_uniform(rng, tries_per_drone)
        chosen = None
        for start in range(0, len(cand), PLACEMENT_CHUNK):
            block = cand[start:start + PLACEMENT_CHUNK]
            ok = np.ones(len(block), bool)
            if i:
                d = np.linalg.norm(block[:, None, :] - pts[None, :i, :], axis=-1)
                ok &= np.all(d >= radii[None, :i] + r + margin, axis=1)
            for k in np.flatnonzero(ok):
                p = block[k]
                if (accept is None or accept(p)) and (accept_i is None or accept_i(p, i)):
                    chosen = p
                    break
            if chosen is not None:
                break
        if chosen is None:
            return None
        pts[i] = chosen
    return pts


def _crossing(domain: Domain, radii: np.ndarray, rng: np.random.Generator, margin: float):
    n = len(radii)
    region = domain.admissible_centres(float(radii.max()))
    centre = domain.center
    lo, hi = region.bounding_box
    ring = float(np.min(hi - lo) / 2.0) if domain.kind != 'sphere' else float(region.radius)
    need = 2 * float(radii.max()) + margin
    phase = rng.uniform(0, 2 * math.pi)
    ang = phase + 2 * math.pi * np.arange(n) / n
    starts = centre + ring * np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    if n > 1 and 2 * ring * math.sin(math.pi / n) < need:
        k = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * k / n)
        theta = math.pi * (1 + 5 ** 0.5) * k + phase
        starts = centre + ring * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
        d = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + np.eye(n) * 1e9
        if d.min() < need:
            raise ConfigError('drones.count', (
                f'{n} drones do not fit on a crossing circle or sphere of radius {ring:.2f} m with separation '
                f'{need:g} m; lower the count or the radius'))
    return starts, 2 * centre - starts

