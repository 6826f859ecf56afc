"""How large a scenario may be: every size a run's memory or time grows with, bounded before anything is allocated.

Measured on the 2-core reference machine with ``simulate`` (r = 1 m, V = 2.5 m/s, U = 3 m/s^2, N <= 8
in [0,5]^3, larger N in cubes of the density of [0,8]^3 with 25 drones), the first ticks, peak RSS
(``/usr/bin/time -v``, ``getrusage``), against a budget of 4 GiB:

* drones N (H = 5), memory: above 40 drones every pair computation that grows with the steps runs
  on KD-tree candidates (:mod:`.pairs`), so what grows as N^2 is a few vectors of N (N - 1) / 2
  numbers (4 MB each at N = 1000) and the scenario's N x N validation (8 MB). ``simulate`` on
  random drones at the density of 25 in [0,8]^3 (N = 1000: [0, 27.4]^3), first 30 ticks: 189 MiB
  at N = 100, 1.8 GiB at N = 1000 (3.6 GiB with all pairs checked, before), rising from 0.4 GiB
  at the first tick as the traffic builds up; the numpy arrays of a tick peak below 150 MiB, the
  rest is the sparse Cholesky factors of the QPs. :data:`MAX_DRONES` = 1000 keeps that under
  4 GiB. Time is not bounded by it: a tick at N = 1000 takes 5-80 s (median 12 s), at N = 100
  about 0.3 s (p95 1.2 s), almost all of it the convexified QP's factorisations.
* horizon H (N = 25 in [0,8]^3, 10 random ticks), memory: 1.1 GiB at H = 40, growing as about
  H^3 (the QP's blocks are (3 H)^2 per drone and per coupled pair); a tick then takes 29 s (median;
  67 s p95; measured earlier: 0.5 s at H = 12, 1.7 s at H = 20). :data:`MAX_HORIZON` = 40 keeps that
  under 4 GiB at N = 25.
* both: the limits above are measured one at a time, and a long horizon couples more pairs (all
  within about r_k + r_l + u_max (H dt)^2 + 2 v_max H dt), each with blocks of (3 H)^2: N = 100 at
  H = 12 peaked at 1.0 GiB (5 ticks, kept pairs rising to 2258 of 4950), at H = 40 it needed more than
  8 GiB in the first tick. :func:`check_coupling` bounds the estimated pairs times H^2 by
  :data:`MAX_COUPLING` (N = 100: H <= 12; N = 1000 at the density above: H <= 5; N = 25: H <= 40).
* steps (time_limit_s / dt) and drone-steps (N times steps): every step keeps each drone's state
  and input (about 160 bytes per drone and 500 per step with the arrays built from them):
  :data:`MAX_STEPS` = 100,000 (10^4 s at dt = 0.1 s, several minutes of computing even at N = 2) and
  :data:`MAX_DRONE_STEPS` = 2,000,000 (about 0.35 GB of trajectory, a 150 MB ``trajectory.npz``).

Braking: a stop from full speed takes v_max / (u_max dt) control periods, planned every tick step by
step for every drone: at most :data:`MAX_BRAKING_STEPS` = 1000 (9 for the paper's V = 2.5, U = 3,
dt = 0.1; 50 for the validation's V = 5, U = 1; V = 10^4, U = 10^-3 needed 10^8 and hung).

Lengths: every coordinate within :data:`MAX_LENGTH_M` = 10^6 m of the origin (there double precision
resolves 10^-10 m, below the 10^-9 m tolerances of the separation checks; at 10^7 m it no longer
does) and every size (domain extent, radius) at least :data:`MIN_LENGTH_M` = 10^-6 m (a ball
volume that does not underflow); v_max and u_max at most 10^6 (m/s, m/s^2: 10^300 ran into NaN)
and the MPC weights at most :data:`MAX_WEIGHT` = 10^6.

Each check raises :class:`~.config_checks.ConfigError` naming the field, the value and the limit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .config_checks import ConfigError, expect_int, shown

__all__ = ['MAX_HORIZON', 'MAX_DRONES', 'MAX_STEPS', 'MAX_DRONE_STEPS', 'MAX_TIME_S', 'MAX_LENGTH_M', 'MIN_LENGTH_M',
           'MAX_BRAKING_STEPS', 'MAX_WEIGHT', 'expect_horizon', 'check_drone_count', 'check_run_size', 'check_lengths',
           'check_braking', 'check_sizes', 'MAX_FINITE_PACKING', 'MAX_COUPLING', 'coupled_pairs', 'check_coupling']

MAX_HORIZON = 40
"""Largest MPC horizon [steps] (memory, measured at N = 25: see the module docstring; many drones allow less,
:func:`check_coupling`)."""

MAX_DRONES = 1000
"""Largest number of drones (memory, measured at H = 5: see the module docstring)."""

MAX_COUPLING = 750_000
"""Largest coupling of a tick, the pairs its horizon can couple (:func:`coupled_pairs`) times H^2: N = 100 at H = 12
(713,000) peaked at 1.0 GiB, N = 25 at H = 40 (480,000) at 1.1 GiB, N = 1000 at H = 5 (368,000) at 1.8 GiB; N = 100
at H = 40 (7.9 million) needed more than 8 GiB in its first tick."""

MAX_STEPS = 100_000
"""Largest number of control steps of a run (``run.time_limit_s / dt``)."""

MAX_DRONE_STEPS = 2_000_000
"""Largest number of drones times steps (the trajectory arrays: about 160 bytes each)."""

MAX_TIME_S = 1e6
"""Largest simulated duration of any run setting [s] (a time limit or window beyond it means "never")."""

MAX_LENGTH_M = 1e6
"""Largest distance of any coordinate from the origin, and largest radius [m]."""

MIN_LENGTH_M = 1e-6
"""Smallest extent of the domain and smallest radius [m]."""

MAX_WEIGHT = 1e6
"""Largest MPC cost weight (q_terminal = 1e300 made the QP's matrix singular; 1e6 against r_input = 1e-6 solves)."""

MAX_FINITE_PACKING = 200
"""Largest packing number N_pack for which the constructive finite-domain packing is computed (the monitor does at
start): N_pack = 22 takes 0.5 s, 177 2.4 s and 160 MiB, 345 4.6 s and 0.7 GiB, 724 17 s and 3.2 GiB, 1414 68 s and
13 GiB (a radius of 0.25 m in [0,5]^3)."""

MAX_BRAKING_STEPS = 1000
"""Most control periods a stop from full speed may take, v_max / (u_max dt): every tick plans such stops (an array
of that many inputs per drone, built step by step); the shipped scenarios need 9 to 50."""


def expect_horizon(value: Any, field: str) -> int:
    """An MPC horizon: an integer in [1, :data:`MAX_HORIZON`], the limit explained when exceeded."""
    h = expect_int(value, field, minimum=1)
    if h > MAX_HORIZON:
        raise ConfigError(field, f'must be <= {MAX_HORIZON}, got {shown(h)} (a tick\'s memory grows as about H^3: '
                                 f'1.1 GiB at N = 25, H = 40, where a tick takes about 30 s)')
    return h


def coupled_pairs(n: int, radius: float, volume: float, horizon: int, dt: float, v_max: float, u_max: float) -> float:
    """How many pairs of ``n`` drones of radius <= ``radius`` [m] spread evenly over ``volume`` [m^3] a horizon of
    ``horizon`` steps of ``dt`` [s] couples: those within the pruning reach 2 r + u_max (H dt)^2 + 2 v_max H dt
    (:meth:`.pairs.PairGeometry.kept`), at most all n (n - 1) / 2. An estimate, not a bound (traffic crowds).
    """
    t = horizon * dt
    reach = 2.0 * radius + u_max * t * t + 2.0 * v_max * t
    share = min(1.0, 4.0 / 3.0 * math.pi * reach ** 3 / volume) if volume > 0 else 1.0
    return min(n * (n - 1) / 2.0, n * (n - 1) * share / 2.0)


def check_coupling(n: int, radius: float, domain, horizon: int, dt: float, v_max: float, u_max: float,
                   field: str = 'mpc.horizon') -> None:
    """Refuse a horizon whose coupling, :func:`coupled_pairs` x H^2 (the QP's pair blocks are (3 H)^2), exceeds
    :data:`MAX_COUPLING` for these drones and this domain; the message names the longest horizon that fits.
    """
    def coupling(h):
        return coupled_pairs(n, radius, domain.volume, h, dt, v_max, u_max) * h * h

    if coupling(horizon) <= MAX_COUPLING:
        return
    fits = next((h for h in range(horizon - 1, 0, -1) if coupling(h) <= MAX_COUPLING), None)
    raise ConfigError(field, f'{horizon} steps with {n} drones in {domain.volume:.4g} m^3: about '
                             f'{coupled_pairs(n, radius, domain.volume, horizon, dt, v_max, u_max):.0f} pairs within '
                             f'reach x H^2 = {coupling(horizon):.3g}, at most {MAX_COUPLING} (memory: N = 100, H = 40 '
                             'needed more than 8 GiB); '
                             + (f'at most H = {fits} here' if fits else 'not even H = 1 fits: fewer drones'))


def check_drone_count(n: int, field: str, domain=None, radius: Any = None) -> None:
    """Refuse more than :data:`MAX_DRONES` drones; with ``domain`` and a numeric ``radius`` the message also
    states the packing bound of Theorem 1 (a scalar computation: nothing is allocated per drone).
    """
    if n <= MAX_DRONES:
        return
    why = (f'at most {MAX_DRONES} (memory: N = 1000 at H = 5 peaked at 1.8 GiB of a 4 GiB budget in its first 30 '
           'ticks, with ticks of 5-80 s)')
    if domain is not None and isinstance(radius, (int, float)) and not isinstance(radius, bool) and radius > 0:
        from .bounds import packing_number

        bound = packing_number(domain.volume, float(radius))
        if math.isfinite(bound):
            why += f'; the packing bound of Theorem 1 allows N <= {math.floor(bound)} of radius {float(radius):g} m here'
    raise ConfigError(field, f'{shown(n)} drones: {why}')


def check_run_size(n: int, dt: float, time_limit_s: float, field: str = 'run.time_limit_s') -> None:
    """Refuse a run of more than :data:`MAX_STEPS` steps or :data:`MAX_DRONE_STEPS` drone-steps."""
    ratio = time_limit_s / dt
    if not ratio <= MAX_STEPS:                    # (also inf for a tiny dt)
        many = f'{math.ceil(ratio - 1e-9)}' if ratio < 1e15 else f'{ratio:.3g}'
        raise ConfigError(field, f'{time_limit_s:g} s at dt = {dt:g} s is {many} steps: at most {MAX_STEPS} '
                                 '(every step keeps each drone\'s state; a longer run takes hours)')
    steps = max(1, math.ceil(ratio - 1e-9))
    if n * steps > MAX_DRONE_STEPS:
        raise ConfigError(field, f'{time_limit_s:g} s at dt = {dt:g} s is {steps} steps of {n} drones = '
                                 f'{n * steps} drone-steps: at most {MAX_DRONE_STEPS} (the trajectory arrays, '
                                 'about 160 bytes each)')


def check_lengths(domain, drones: Any) -> None:
    """Refuse a domain or drones (their YAML form) with lengths outside [:data:`MIN_LENGTH_M`, :data:`MAX_LENGTH_M`];
    values that are not numbers are left to the parser.
    """
    lo, hi = (np.asarray(v, float) for v in domain.bounding_box)
    reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
    if not reach <= MAX_LENGTH_M:
        raise ConfigError('domain', f'reaches {reach:g} m from the origin: at most {MAX_LENGTH_M:g} m (beyond, double '
                                    'precision no longer resolves the 1e-9 m tolerances of the separation checks)')
    if not float(np.min(hi - lo)) >= MIN_LENGTH_M:
        raise ConfigError('domain', f'is {float(np.min(hi - lo)):g} m across: at least {MIN_LENGTH_M:g} m')
    for field, value, size in _lengths(drones):
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        if not abs(value) <= MAX_LENGTH_M:
            raise ConfigError(field, f'must be within {MAX_LENGTH_M:g} m, got {shown(value)}')
        if size and 0 < value < MIN_LENGTH_M:
            raise ConfigError(field, f'must be at least {MIN_LENGTH_M:g} m, got {value:g}')


def _lengths(drones: Any):
    """(field, value, whether it is a size) of every radius, coordinate and distance in the drones' YAML form."""
    if isinstance(drones, Mapping):
        yield 'drones.radius', drones.get('radius'), True
        yield 'drones.margin_m', drones.get('margin_m'), False
        yield 'drones.min_travel_m', drones.get('min_travel_m'), False
        radii = drones.get('radii')
        for i, r in enumerate(radii if isinstance(radii, list) else ()):
            yield f'drones.radii[{i}]', r, True
    elif isinstance(drones, list):
        for i, item in enumerate(drones):
            if isinstance(item, Mapping):
                yield f'drones[{i}].radius', item.get('radius'), True
                for key in ('start', 'goal'):
                    point = item.get(key)
                    for j, x in enumerate(point if isinstance(point, list) else ()):
                        yield f'drones[{i}].{key}[{j}]', x, False


def check_braking(v_max: float, u_max: float, dt: float) -> None:
    """Refuse limits whose stop from full speed takes more than :data:`MAX_BRAKING_STEPS` control periods."""
    steps = v_max / (u_max * dt)
    if not steps <= MAX_BRAKING_STEPS:
        raise ConfigError('u_max', f'a stop from v_max = {v_max:g} m/s at u_max = {u_max:g} m/s^2 takes {steps:.6g} '
                                   f'control periods of dt = {dt:g} s: at most {MAX_BRAKING_STEPS} (every tick plans '
                                   'such stops for every drone)')


def check_sizes(drones: Any, domain, dt: float, time_limit_s: float, horizon: int | None = None,
                v_max: float | None = None, u_max: float | None = None) -> None:
    """Refuse a population or a run larger than these limits allow, from the drones' YAML form (a list, or a
    generator's ``count``) before anything is allocated per drone or step; other problems are left to the parser.
    With ``horizon``, ``v_max`` and ``u_max`` also the coupling of :func:`check_coupling` (largest numeric radius).
    """
    check_lengths(domain, drones)
    if isinstance(drones, list):
        n = len(drones)
        check_drone_count(n, 'drones')
    elif isinstance(drones, Mapping) and 'count' in drones:
        n = expect_int(drones['count'], 'drones.count', minimum=1)
        check_drone_count(n, 'drones.count', domain, drones.get('radius'))
        radii = drones.get('radii')
        if isinstance(radii, list) and len(radii) > MAX_DRONES:
            raise ConfigError('drones.radii', f'{len(radii)} radii: at most {MAX_DRONES} (one per drone)')
    else:
        return
    check_run_size(n, dt, time_limit_s)
    radii = [v for _, v, size in _lengths(drones) if size and isinstance(v, (int, float)) and not isinstance(v, bool)]
    if horizon is not None and radii and max(radii) > 0:
        check_coupling(n, float(max(radii)), domain, horizon, dt, v_max, u_max)
