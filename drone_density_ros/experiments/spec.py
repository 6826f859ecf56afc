"""Run specifications and their keys: what one run is, and the hash that names it on disk.

A run is one closed-loop simulation of one scenario (the YAML form of
:mod:`drone_density_ros.core.scenario`, drones generated from a seed) or one placement probe
(can the generator place N drones of radius r in the domain with this seed?). Its key is the
SHA-256 of the canonical JSON of the scenario dict, the solver settings, the seed and the
*code version* -- the hash of every source under ``core/`` (its subpackages too: the QP solver,
the back-ends, the coordination layer) plus the package version -- so a change of the core
invalidates every cached run and nothing else does.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ['RunSpec', 'KINDS', 'code_version', 'canonical_json', 'run_key', 'scenario_spec', 'spread_subset',
           'with_drones_listed']

KINDS = ('simulate', 'probe', 'wave')
"""``simulate``: a closed-loop run; ``probe``: only the drone generator (placeable or not); ``wave``: a run with one
drone's pulse and the same without it (:func:`..core.uncertainty.wave.perturbation_response`)."""

_CORE = Path(__file__).resolve().parents[1] / 'core'


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Hash of the core sources and the package version (16 hex digits).

    Returns
    -------
    str
        ``sha256(version + for each core/**/*.py in path order: relative path + source)[:16]``.
    """
    from .. import __version__

    h = hashlib.sha256(f'drone_density_ros {__version__}\n'.encode())
    for path in sorted(_CORE.rglob('*.py')):
        h.update(path.relative_to(_CORE).as_posix().encode() + b'\n' + path.read_bytes() + b'\n')
    return h.hexdigest()[:16]


def canonical_json(value: Any) -> str:
    """Deterministic JSON text (sorted keys, no spaces, floats as Python's shortest repr)."""
    return json.dumps(value, sort_keys=True, separators=(',', ':'), allow_nan=False)


def run_key(kind: str, scenario: dict, seed: int, version: str | None = None) -> str:
    """The cache key of one run (20 hex digits).

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    scenario : dict
        Scenario in its YAML form (``scenario_from_dict`` input), drones generated or listed.
    seed : int
        The run's seed (generator seed and MPC symmetry-break seed).
    version : str, optional
        Code version; :func:`code_version` when omitted.
    """
    payload = {'kind': kind, 'scenario': scenario, 'solver': scenario.get('mpc', {}), 'seed': int(seed),
               'code_version': version or code_version()}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()[:20]


def scenario_spec(name: str, domain: dict, n: int, radius: float, v_max: float, u_max: float, seed: int,
                  horizon: int = 5, time_limit_s: float = 60.0, q_position: float = 6.0, r_input: float = 1.0,
                  generator: str = 'antipodal', dt: float = 0.1) -> dict:
    """The YAML-form scenario of one experiment run (antipodal swap by default).

    Parameters
    ----------
    name : str
        Scenario name.
    domain : dict
        Domain in YAML form, e.g. ``{'type': 'cube', 'side': 5.0}``.
    n : int
        Number of drones N.
    radius : float
        Safety radius r [m].
    v_max, u_max : float
        Speed [m/s] and acceleration [m/s^2] limits.
    seed : int
        Generator seed, also used as the MPC symmetry-break seed.
    horizon : int
        MPC horizon H [steps].
    time_limit_s : float
        Simulated-time limit [s].
    q_position, r_input : float
        MPC weights Qp and R (Qv stays 1).
    generator : str
        Drone generator (``antipodal`` is the paper's swap).
    dt : float
        Control period [s].
    """
    return {
        'name': name, 'domain': dict(domain), 'v_max': float(v_max), 'u_max': float(u_max), 'dt': float(dt),
        'drones': {'count': int(n), 'radius': float(radius), 'generator': generator, 'seed': int(seed)},
        'mpc': {'horizon': int(horizon), 'q_position': float(q_position), 'q_velocity': 1.0, 'r_input': float(r_input),
                'solver': 'fast', 'terminal': 'none', 'seed': int(seed)},
        'run': {'time_limit_s': float(time_limit_s), 'goal_tolerance_m': 0.1},
    }


@dataclass(frozen=True)
class RunSpec:
    """One unit of work for an executor.

    Attributes
    ----------
    kind : str
        ``simulate`` or ``probe`` (:data:`KINDS`).
    scenario : dict
        Scenario in YAML form.
    seed : int
        The run's seed.
    params : dict
        The sweep coordinates of the run (domain label, r, V, U, H, N, seed, ...): the
        leading columns of ``runs.csv``; not part of the key.
    """

    kind: str
    scenario: dict
    seed: int
    params: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f'kind: must be one of {KINDS}, got {self.kind!r}')

    @functools.cached_property
    def key(self) -> str:
        """The run's cache key (:func:`run_key`)."""
        return run_key(self.kind, self.scenario, self.seed)


def spread_subset(items: list, count: int | None) -> list:
    """``count`` items spread evenly over ``items`` (all of them when ``count`` is None or large).

    Used by ``--limit`` to time a representative subset of a plan: index ``floor(i len/count)``.
    """
    if count is None or count >= len(items):
        return list(items)
    return [items[(i * len(items)) // count] for i in range(count)]


def with_drones_listed(scenario: dict) -> dict:
    """``scenario`` (YAML form) with its generated drones listed explicitly, as its own settings place them, so that
    variants of it (another controller, no uncertainty) fly the same drones; unchanged when they cannot be placed
    (its runs are then ``not_placeable`` with the loader's reason).
    """
    from ..core.config_checks import ConfigError
    from ..core.scenario import scenario_from_dict

    try:
        return {**scenario, 'drones': scenario_from_dict(scenario).to_dict()['drones']}
    except ConfigError:
        return scenario
