"""Regenerate the stored runs of ``test/test_regression.py`` (run from the repository root).

    python test/data/make_regression_runs.py

Only when the controller's behaviour changes on purpose; say in the commit message why the
stored trajectories moved.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from regression_cases import CASES, run_case  # noqa: E402


def main() -> None:
    for name in CASES:
        res = run_case(name)
        path = HERE / f'regression_{name}.npz'
        np.savez_compressed(path, states=res.states, inputs=res.inputs, outcome=np.array(res.outcome),
                            statuses=np.array(res.statuses), fallbacks=np.array([f or '' for f in res.fallbacks]))
        print(f'{path.name}: {res.outcome} in {len(res.inputs)} steps')


if __name__ == '__main__':
    main()
