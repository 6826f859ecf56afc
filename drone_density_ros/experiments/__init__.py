"""Experiments that reproduce the paper on the headless engine (``ros2 run drone_density_ros experiment NAME``).

One module per job: :mod:`.spec` (runs and their keys), :mod:`.cache` (finished runs on
disk), :mod:`.worker` (what a worker process runs), :mod:`.executor` (local process pool or
Dask cluster behind one ``concurrent.futures`` interface), :mod:`.progress` (the progress
bar), :mod:`.session` (options and one invocation), :mod:`.paper` (the printed numbers),
:mod:`.aggregate`, :mod:`.report` and :mod:`.figures` (the report folder), and one module per experiment:
:mod:`.tables`, :mod:`.horizon_sweep`, :mod:`.validation`, :mod:`.capacity`, :mod:`.disturbance`,
:mod:`.robustness`, :mod:`.margins`; :mod:`.controllers` names the controllers an experiment compares (the MPC
alone, under the coordination layer, with a speed-dependent or a fixed braking margin).
"""

from __future__ import annotations

import importlib

__all__ = ['EXPERIMENTS', 'experiment_module']

EXPERIMENTS = {
    'tables': 'tables',
    'horizon-sweep': 'horizon_sweep',
    'validation': 'validation',
    'capacity': 'capacity',
    'disturbance': 'disturbance',
    'robustness': 'robustness',
    'margins': 'margins',
}
"""Experiment name (command line) -> module of this package."""


def experiment_module(name: str):
    """The module of experiment ``name`` (it defines ``NAME``, ``DESCRIPTION`` and ``run(options)``)."""
    return importlib.import_module(f'{__name__}.{EXPERIMENTS[name]}')
