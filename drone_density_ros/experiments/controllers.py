"""The controllers an experiment compares: the MPC alone, under the coordination layer, with margins.

A controller is a change of the run's scenario (its YAML form), so it is part of the run's cache
key and of nothing else: ``mpc`` leaves the scenario as it is (the keys of every run cached before
this setting existed stay valid), ``coordinated`` adds ``coordination: {method: mapf}`` with the
layer's defaults (:class:`..core.coordination.settings.CoordinationSettings`: plans when the
swarm stalls, on the stall window of the run's deadlock definition). The two margin controllers
(``experiment margins``, the paper's Section 6) keep the MPC and its safety filter and change the
distance pairs are planned at (:mod:`..core.speed_margin`): ``speed-margin`` adds c^2 / (4 U) for a
pair closing at c (``mpc.speed_margin: braking``), ``fixed-margin`` the same braking room at every
speed, a fixed ``mpc.separation_margin_m`` of the continuous-time margin plus V^2 / U.
"""

from __future__ import annotations

from ..core.config_checks import ConfigError
from ..core.segments import separation_margin_m
from ..core.speed_margin import fixed_equivalent_m
from .worker import ERROR

__all__ = ['CONTROLLERS', 'DEFAULT_CONTROLLERS', 'LAYER_CONTROLLERS', 'MARGIN_CONTROLLERS', 'with_controller',
           'parse_controllers', 'layer_text', 'TWIN_TIMING_FIELDS', 'mpc_twin_result']


def _same(scenario: dict) -> dict:
    return scenario


def _coordinated(scenario: dict) -> dict:
    return {**scenario, 'coordination': {'method': 'mapf'}}


def _with_mpc(scenario: dict, **changes) -> dict:
    return {**scenario, 'mpc': {**scenario.get('mpc', {}), **changes}}


def _speed_margin(scenario: dict) -> dict:
    return _with_mpc(scenario, speed_margin='braking')


def fixed_margin_m(scenario: dict) -> float:
    """The ``fixed-margin`` controller's ``mpc.separation_margin_m`` [m] for a YAML-form scenario with one radius:
    the continuous-time margin of ``auto`` (:func:`..core.segments.separation_margin_m` for 2 r) plus V^2 / U
    (:func:`..core.speed_margin.fixed_equivalent_m`, the largest speed term).
    """
    r, v, u, dt = (float(x) for x in (scenario['drones']['radius'], scenario['v_max'], scenario['u_max'],
                                      scenario.get('dt', 0.1)))
    return separation_margin_m(2.0 * r, v, u, dt) + fixed_equivalent_m(v, u)


def _fixed_margin(scenario: dict) -> dict:
    return _with_mpc(scenario, separation_margin_m=fixed_margin_m(scenario))


CONTROLLERS = {
    'mpc': _same,
    'coordinated': _coordinated,
    'speed-margin': _speed_margin,
    'fixed-margin': _fixed_margin,
}
"""Controller name -> the change of a YAML-form scenario that makes it fly that controller (module docstring)."""

DEFAULT_CONTROLLERS = ('mpc',)
"""What an experiment runs unless told otherwise (``--controllers``)."""

LAYER_CONTROLLERS = ('mpc', 'coordinated')
"""What ``experiment capacity`` compares by default."""

MARGIN_CONTROLLERS = ('mpc', 'speed-margin', 'fixed-margin')
"""What ``experiment margins`` compares by default."""


def with_controller(scenario: dict, controller: str) -> dict:
    """``scenario`` (YAML form) flown by ``controller`` (:data:`CONTROLLERS`); the same dict for ``mpc``."""
    return CONTROLLERS[controller](scenario)


def parse_controllers(text: str, flag: str = '--controllers') -> tuple:
    """``'mpc,coordinated'`` -> ``('mpc', 'coordinated')``; ConfigError naming ``flag`` on an unknown or repeated name."""
    names = tuple(t.strip() for t in str(text).split(','))
    for name in names:
        if name not in CONTROLLERS:
            raise ConfigError(flag, f'unknown controller {name!r}; choose from {", ".join(CONTROLLERS)} '
                                    '(comma-separated)')
    if len(set(names)) != len(names):
        raise ConfigError(flag, f'a controller is named twice in {text!r}')
    return names


def layer_text(plans, failed_plans, stalls, reason=None, width: int = 200) -> str:
    """The layer's account of runs in one phrase (the ``coordination_*`` columns of ``runs.csv``; empty cells 0):
    ``layer: 3 plans found, 1 searches failed, 0 flights stalled; last reason: ...`` (the reason cut at ``width``).
    """
    text = f'layer: {plans or 0} plans found, {failed_plans or 0} searches failed, {stalls or 0} flights stalled'
    return text + (f'; last reason: {str(reason)[:width]}' if reason else '')


TWIN_TIMING_FIELDS = ('wall_time_s', 'step_ms_median', 'step_ms_mean', 'step_ms_p95', 'step_ms_max')
"""Fields of a run result that time the computation rather than describe the run: not carried to a twin."""


def mpc_twin_result(layer_result: dict, layer_key: str) -> dict | None:
    """The MPC alone's result of the run whose ``coordinated`` twin (the same scenario under the layer, cache key
    ``layer_key``) gave ``layer_result``, when that run took no plan; else None (the MPC's run must be flown).

    Until it takes a plan the layer hands the MPC the true goals and no input reference, and the MPC's inputs are
    its own (:class:`..core.coordination.layer.CoordinatedController`: a search that finds no plan or a plan
    refused as too slow changes neither): a run in which no plan was taken is the MPC alone's run, state for state
    (``test_coordination``: whole runs compared state by state; in the capacity experiment's first 472 pairs of
    cached runs, 370 took no plan and every one had the MPC's outcome and simulated time). The result is the
    twin's without its ``coordination_*`` account and its timings (:data:`TWIN_TIMING_FIELDS`: the layer's
    searches are in them), with ``same_run_as`` = ``layer_key``. An ``error`` is no run: None.
    """
    if layer_result.get('outcome') == ERROR or (layer_result.get('coordination_plans') or 0) != 0:
        return None
    result = {k: v for k, v in layer_result.items() if not k.startswith('coordination_')}
    result.update({k: None for k in TWIN_TIMING_FIELDS if k in result})
    result['same_run_as'] = layer_key
    return result
