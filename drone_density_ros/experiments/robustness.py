"""Experiment ``robustness``: the robust guarantee over many random runs, and what happens without it (issue 18).

Run i (i = 0 .. K-1; full K = 1000, quick K = 2) draws from ``numpy.random.default_rng([7, i])``: N uniform
in 2..25, the generator ``random`` for even i and ``antipodal`` for odd i, r = 0.5 m, a cube of side
8 (N / 25)^(1/3) m (at least 5 m: the density of the N = 25 benchmark), V = 2.5 m/s, U = 3 m/s^2, H = 5, a
30 s limit, under the issue's bounds (:data:`BOUNDS`: W = 0.5 m/s^2 gusts, 2 cm / 5 cm/s odometry noise,
50 ms odometry and 50 ms command latency; uncertainty seed i). Each run is flown twice with the same drones:
``robust`` (the robust controller) and ``trusting`` (the scenario's MPC on the estimates). Counted per run
(``runs.csv``): separation and airspace violations of the true drones in continuous time, their least
margins, the outcome.

Report folder: ``runs.csv``, ``summary.md``, ``findings.md`` (in numbers from ``runs.csv``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .aggregate import least_margin, unsafe
from .report import fmt, load_runs, md_table, outcome_sentence, write_text
from .session import ExperimentOptions, run_fixed_plan
from .spec import RunSpec, spread_subset, with_drones_listed
from .worker import NOT_PLACEABLE, RESULT_FIELDS

__all__ = ['NAME', 'DESCRIPTION', 'BOUNDS', 'make_specs', 'run', 'write_report', 'COLUMNS']

NAME = 'robustness'
DESCRIPTION = 'many random runs under the issue\'s bounds: violations with the robust controller and without it'

BOUNDS = {'accel_disturbance_max': 0.5, 'position_noise_m': 0.02, 'velocity_noise_mps': 0.05,
          'odom_latency_max_s': 0.05, 'command_latency_max_s': 0.05}
"""The bounds of issue 18's target (W [m/s^2], E_p [m], E_v [m/s], L_o [s], L_c [s])."""

RUNS = {True: 2, False: 1000}
CONTROLLERS = ('robust', 'trusting')
PARAM_COLUMNS = ('key', 'index', 'controller', 'generator', 'n_drones', 'side_m', 'seed', 'time_limit_s')
COLUMNS = PARAM_COLUMNS + tuple(c for c in RESULT_FIELDS if c not in PARAM_COLUMNS)
"""Columns of ``runs.csv``."""


def _draw(i: int, quick: bool) -> tuple[int, str, float]:
    rng = np.random.default_rng([7, i])
    n = int(rng.integers(2, 6 if quick else 26))
    return n, ('random' if i % 2 == 0 else 'antipodal'), round(max(5.0, 8.0 * (n / 25.0) ** (1.0 / 3.0)), 3)


def make_specs(quick: bool, count: int | None = None) -> list[RunSpec]:
    """Both controllers' runs of every index (module docstring); ``count`` overrides K."""
    specs = []
    for i in range(count or RUNS[quick]):
        n, generator, side = _draw(i, quick)
        unc = {**BOUNDS, 'seed': i, 'robust': True}
        base = {'name': f'robustness_{i}', 'domain': {'type': 'cube', 'side': side}, 'v_max': 2.5, 'u_max': 3.0,
                'dt': 0.1, 'drones': {'count': n, 'radius': 0.5, 'generator': generator, 'seed': i},
                'mpc': {'horizon': 5, 'seed': i}, 'run': {'time_limit_s': 30.0}, 'uncertainty': unc}
        base = with_drones_listed(base)      # the same drones for both controllers
        for controller in CONTROLLERS:
            sc = base if controller == 'robust' else {**base, 'uncertainty': {**unc, 'robust': False}}
            specs.append(RunSpec('simulate', sc, i, {'index': i, 'controller': controller, 'generator': generator,
                                                     'n_drones': n, 'side_m': side, 'seed': i, 'time_limit_s': 30.0}))
    return specs


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) the runs and write the report folder (``--seeds K``: K indices instead of 1000, at most
    100; ``--limit K``: K indices spread over the plan, each with both controllers).
    """
    specs = make_specs(options.quick, options.seeds)
    chosen = set(spread_subset(sorted({s.params['index'] for s in specs}), options.limit))
    out = run_fixed_plan(options, specs, [s for s in specs if s.params['index'] in chosen], COLUMNS)
    write_report(out)
    return out


def _tally(sel: list[dict]) -> dict:
    placed = [r for r in sel if r['outcome'] != NOT_PLACEABLE]
    margins = [m for m in (least_margin(r) for r in placed) if m is not None]
    return {'runs': len(placed), 'unsafe': sum(unsafe(r) for r in placed),
            'pair': sum(bool(r.get('violations')) for r in placed),
            'airspace': sum(bool(r.get('airspace_violations')) for r in placed),
            'least': min(margins) if margins else None, 'reached': sum(r['outcome'] == 'reached' for r in placed)}


def summary_markdown(rows: list[dict]) -> str:
    """``summary.md``: per controller, generator and N range: runs, unsafe runs, least margin, reached."""
    body = []
    for c in CONTROLLERS:
        for g in ('random', 'antipodal'):
            for lo, hi in ((2, 9), (10, 17), (18, 25)):
                t = _tally([r for r in rows if r['controller'] == c and r['generator'] == g and lo <= r['n_drones'] <= hi])
                if t['runs']:
                    body.append([c, g, f'{lo}-{hi}', str(t['runs']), str(t['unsafe']), str(t['pair']), str(t['airspace']),
                                 fmt(t['least'], 4), str(t['reached'])])
    return '\n'.join(['# Robustness: the guarantee over many random runs', '',
                      f'- Bounds: {", ".join(f"{k} {v:g}" for k, v in BOUNDS.items())}; r = 0.5 m, cubes of side '
                      '8 (N/25)^(1/3) m (at least 5), 30 s limit.', f'- {outcome_sentence(rows)}', '',
                      md_table(['controller', 'generator', 'N', 'runs', 'unsafe', 'pair violations', 'airspace violations',
                                'least margin [m]', 'reached'], body), ''])


def findings_markdown(rows: list[dict]) -> str:
    """``findings.md``: violations per controller over the same runs, in numbers from ``runs.csv``."""
    out = ['# Findings: robustness', '', f'- Outcomes: {outcome_sentence(rows)}.']
    for c in CONTROLLERS:
        t = _tally([r for r in rows if r['controller'] == c])
        out.append(f'- {c}: {t["unsafe"]} of {t["runs"]} runs unsafe in continuous time ({t["pair"]} with a separation '
                   f'violation, {t["airspace"]} with an airspace violation); least margin {fmt(t["least"], 4)} m; reached '
                   f'{t["reached"]}.')
    refused = sum(r['outcome'] == NOT_PLACEABLE for r in rows)
    out.append(f'- Not placeable (the grown radii do not fit): {refused} runs.')
    return '\n'.join(out)


def write_report(out: Path) -> None:
    """``summary.md`` and ``findings.md`` from ``out/runs.csv``."""
    rows = load_runs(out / 'runs.csv')
    write_text(out / 'summary.md', summary_markdown(rows))
    write_text(out / 'findings.md', findings_markdown(rows))
