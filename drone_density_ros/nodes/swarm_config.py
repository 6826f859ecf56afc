"""The swarm description shared by coordinator and monitor: a scenario file, or parameters.

Either ``scenario:=FILE`` (domain, drones, limits, MPC settings from the YAML of
:mod:`..core.scenario`), or the drones as parameters: ``num_drones``, ``radius`` (or
``radii``), ``goals`` (flattened x0, y0, z0, x1, ...), the domain and the limits. The
starts are then whatever the drones' odometry says. The MPC parameters override the file.
Everything is validated by the core, so errors name the field.
"""

from __future__ import annotations

from ..core.limits import MAX_DRONES, MAX_HORIZON
from ..core.scenario import TERMINALS, Scenario, load_scenario, scenario_from_dict
from ..core.config_checks import ConfigError
from .common import Param, ParameterError, declare_parameters

SWARM_PARAMS = [
    Param('scenario', '', 'scenario YAML file (drones, domain, limits, MPC settings); empty: use the parameters below'),
    Param('num_drones', 0, 'number of drones N (without a scenario file)', 0, MAX_DRONES),
    Param('radius', 1.0, 'safety radius of every drone [m] (without a scenario file)', 1e-6, 1e6),
    Param('radii', [0.0], 'per-drone safety radii [m] (overrides radius when N values are given)'),
    Param('goals', [0.0], 'goals, flattened [x0, y0, z0, x1, ...] [m; world] (without a scenario file)'),
    Param('domain_type', 'cube', 'airspace: cube [0, domain_side]^3, or sphere (centre 0, radius domain_side)',
          choices=('cube', 'sphere')),
    Param('domain_side', 5.0, 'cube side or sphere radius [m] (without a scenario file)', 1e-6, 1e6),
    Param('v_max', 2.5, 'speed limit [m/s] (without a scenario file)', 1e-6, 1e6),
    Param('u_max', 3.0, 'acceleration limit [m/s^2] (without a scenario file)', 1e-6, 1e6),
    Param('control_dt', 0.1, 'control period [s] (without a scenario file; else the scenario dt)', 1e-3, 10.0),
    Param('horizon', 0, 'MPC horizon H [steps]; 0 = from the scenario (default 5)', 0, MAX_HORIZON),
    Param('solver', '', "MPC back-end: fast | exact | a plug-in 'package.module:Factory'; empty = from the scenario"),
    Param('terminal', '', 'terminal condition none | rest; empty = from the scenario', choices=('',) + TERMINALS),
]


def resolve_swarm(node) -> tuple[Scenario, dict]:
    """Declare :data:`SWARM_PARAMS` on ``node`` and build the validated scenario they describe."""
    p = declare_parameters(node, SWARM_PARAMS)
    if p['scenario']:
        sc = load_scenario(p['scenario'])
    else:
        n = p['num_drones']
        if n < 1:
            raise ParameterError("parameter 'num_drones': give a scenario file or num_drones >= 1 with goals")
        goals = list(p['goals'])
        if len(goals) != 3 * n:
            raise ParameterError(f"parameter 'goals': expected {3 * n} numbers (3 per drone), got {len(goals)}")
        radii = list(p['radii']) if len(p['radii']) == n else [p['radius']] * n
        dom = ({'type': 'cube', 'side': p['domain_side']} if p['domain_type'] == 'cube'
               else {'type': 'sphere', 'radius': p['domain_side']})
        drones = [{'radius': float(radii[i]), 'start': goals[3 * i:3 * i + 3], 'goal': goals[3 * i:3 * i + 3]}
                  for i in range(n)]
        try:
            sc = scenario_from_dict({'name': 'parameters', 'domain': dom, 'v_max': p['v_max'], 'u_max': p['u_max'],
                                     'dt': p['control_dt'], 'drones': drones})
        except ConfigError as exc:
            raise ParameterError(f'parameters: {exc}') from None
    mpc = {k: p[k] for k in ('horizon', 'solver', 'terminal') if p[k]}
    try:
        return (sc.replace(mpc=mpc) if mpc else sc), p
    except ConfigError as exc:
        raise ParameterError(f"parameter '{exc.field.rpartition('.')[2]}': {exc.problem}") from None
