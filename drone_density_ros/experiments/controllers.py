"""The controllers an experiment compares: the MPC alone, and the MPC under the coordination layer.

A controller is a change of the run's scenario (its YAML form), so it is part of the run's cache
key and of nothing else: ``mpc`` leaves the scenario as it is (the keys of every run cached before
this setting existed stay valid), ``coordinated`` adds ``coordination: {method: mapf}`` with the
layer's defaults (:class:`..core.coordination.settings.CoordinationSettings`: plans when the
swarm stalls, on the stall window of the run's deadlock definition).
"""

from __future__ import annotations

from ..core.config_checks import ConfigError

__all__ = ['CONTROLLERS', 'DEFAULT_CONTROLLERS', 'with_controller', 'parse_controllers', 'layer_text']

CONTROLLERS = {
    'mpc': None,
    'coordinated': {'method': 'mapf'},
}
"""Controller name -> the scenario's ``coordination`` section (None: the MPC alone, no section)."""

DEFAULT_CONTROLLERS = ('mpc',)
"""What an experiment runs unless told otherwise (``--controllers``)."""


def with_controller(scenario: dict, controller: str) -> dict:
    """``scenario`` (YAML form) flown by ``controller`` (:data:`CONTROLLERS`); the same dict for ``mpc``."""
    section = CONTROLLERS[controller]
    return scenario if section is None else {**scenario, 'coordination': dict(section)}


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
