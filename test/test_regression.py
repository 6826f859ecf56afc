"""Behaviour that must not drift: closed loops compared with runs stored in ``test/data``.

Each stored run is the whole trajectory (states and applied inputs at every 0.1 s tick),
the outcome and the controller status of every tick. A change that moves them is either a
bug or a deliberate change of the controller; in the latter case regenerate the runs with
``python test/data/make_regression_runs.py`` and say why in the commit. The tolerance
(1e-6 m, 1e-6 m/s, 1e-5 m/s^2) absorbs floating-point differences between BLAS builds, not
behaviour.
"""

from pathlib import Path

import numpy as np
import pytest

from regression_cases import CASES, run_case

DATA = Path(__file__).resolve().parent / 'data'


@pytest.mark.parametrize('name', sorted(CASES))
def test_closed_loop_matches_the_stored_run(name):
    stored = np.load(DATA / f'regression_{name}.npz')
    res = run_case(name)
    assert res.outcome == str(stored['outcome'])
    assert res.inputs.shape == stored['inputs'].shape, 'the run took a different number of steps'
    assert list(res.statuses) == list(stored['statuses'])
    assert [f or '' for f in res.fallbacks] == list(stored['fallbacks'])
    dp = np.abs(res.states[..., :3] - stored['states'][..., :3]).max()
    dv = np.abs(res.states[..., 3:] - stored['states'][..., 3:]).max()
    du = np.abs(res.inputs - stored['inputs']).max()
    assert dp <= 1e-6 and dv <= 1e-6 and du <= 1e-5, (dp, dv, du)
