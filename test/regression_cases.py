"""The scenarios whose closed-loop runs are stored in ``test/data/regression_<name>.npz``."""

from __future__ import annotations

from pathlib import Path

from drone_density_ros.core.engine import simulate
from drone_density_ros.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parent.parent / 'config'

CASES = {
    'default': CONFIG / 'default.yaml',                 # the paper's [0,5]^3 example, N = 6, H = 5 (make run)
    'cube5_n4': CONFIG / 'paper_cube5_n4.yaml',         # N = 4, H = 5
}
"""Stored case name -> scenario file."""


def run_case(name: str):
    """The headless closed loop of case ``name`` (:func:`drone_density_ros.core.engine.simulate`)."""
    return simulate(load_scenario(CASES[name]))
