"""Grouping run records: success rates and per-cell statistics shared by the sweep reports.

A record is one row of ``runs.csv`` as read back by :func:`.report.load_runs`. Rates are
over *simulated* runs only (outcome reached, deadlock, infeasible or time_limit): runs the
generator could not place and runs that crashed are counted separately, never as a
failure of the controller.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from .report import mean, median

__all__ = ['ENGINE_OUTCOMES', 'CONTROLLER_FAILURES', 'simulated', 'reached', 'controller_failures', 'group_by',
           'success', 'grid', 'success_text', 'cell_stat', 'cell_success',
           'cell_count', 'least_margin', 'unsafe']

ENGINE_OUTCOMES = ('reached', 'unreachable', 'deadlock', 'infeasible', 'time_limit')
"""Outcomes of a simulated run (the engine's classification in simulated time)."""


def simulated(rows: Iterable[dict]) -> list[dict]:
    """Rows of runs that were simulated (placeable and not crashed)."""
    return [r for r in rows if r['outcome'] in ENGINE_OUTCOMES]


def reached(rows: Iterable[dict]) -> list[dict]:
    """Rows whose outcome is ``reached`` (all drones at their goals within the time limit)."""
    return [r for r in rows if r['outcome'] == 'reached']


CONTROLLER_FAILURES = ('deadlock', 'infeasible', 'time_limit')
"""Outcomes that count as a failure of the controller (not ``unreachable``: the geometry forbids the swap)."""


def controller_failures(rows: Iterable[dict]) -> list[dict]:
    """Rows whose outcome is a failure of the controller (:data:`CONTROLLER_FAILURES`)."""
    return [r for r in rows if r['outcome'] in CONTROLLER_FAILURES]


def least_margin(r: dict) -> float | None:
    """The run's least continuous-time margin [m]: separation or airspace, whichever is smaller (None: neither)."""
    vals = [v for v in (r.get('min_separation_margin_ct_m'), r.get('min_clearance_margin_ct_m')) if v is not None]
    return min(vals) if vals else None


def unsafe(r: dict) -> bool:
    """Whether the run broke a separation or left the airspace, in continuous time (a violation counted, or a
    negative least margin).
    """
    m = least_margin(r)
    return bool((r.get('violations') or 0) or (r.get('airspace_violations') or 0) or (m is not None and m < -1e-9))


def group_by(rows: Iterable[dict], *keys: str) -> dict[tuple, list[dict]]:
    """Rows grouped by the values of ``keys`` (insertion order of first appearance)."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def success(rows: Sequence[dict]) -> tuple[int, int]:
    """(reached, simulated) counts of ``rows``."""
    sim = simulated(rows)
    return len(reached(sim)), len(sim)


def success_text(rows: Sequence[dict]) -> str:
    """``"a/b (x%)"`` success of ``rows`` over simulated runs."""
    from .report import pct

    return pct(*success(rows))


def grid(rows: Iterable[dict], row_key: str, row_values: Sequence, col_key: str, col_values: Sequence,
         value: Callable[[list[dict]], float | None]) -> np.ndarray:
    """Array (len(row_values), len(col_values)) of ``value(cell rows)``; NaN for empty cells."""
    g = group_by(rows, row_key, col_key)
    z = np.full((len(row_values), len(col_values)), np.nan)
    for i, rv in enumerate(row_values):
        for j, cv in enumerate(col_values):
            cell = g.get((rv, cv), [])
            if cell:
                v = value(cell)
                if v is not None:
                    z[i, j] = float(v)
    return z


def cell_stat(key: str, how: str = 'median') -> Callable[[list[dict]], float | None]:
    """Cell function: the median or mean of ``key`` over the simulated runs of a cell."""
    f = median if how == 'median' else mean

    def stat(cell):
        sim = simulated(cell)
        return f(sim, key) if sim else None

    return stat


def cell_success(cell: list[dict]) -> float | None:
    """Cell function: reached / simulated (None without simulated runs)."""
    ok, n = success(cell)
    return ok / n if n else None


def cell_count(cell: list[dict]) -> float | None:
    """Cell function: number of simulated runs (None when 0)."""
    n = len(simulated(cell))
    return float(n) if n else None
