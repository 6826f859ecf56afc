"""``bench --scaling``: per-tick time against the number of drones, for every back-end, at a fixed density.

N drones (r = 1 m, V = 2.5 m/s, U = 3 m/s^2, H = 5) in a cube of side L(N) = 8 m (N / 25)^(1/3)
-- the density of the N = 25 benchmark ([0,8]^3): 12.7 m at N = 100, 27.4 m at N = 1000 -- with
the ``random`` and ``antipodal`` generators; each run is ``--ticks`` control ticks of the headless
closed loop (:class:`..core.engine.Engine`), timing every controller call. Prints median / p95 /
max per tick, the share of the time the back-end's nominal solves took (``nominal``: the rest is the checks and
the safety filter), fallbacks and violations (in continuous time) per (back-end, generator, N), the
growth exponent of the median between the smallest and largest N (log-log slope), and writes a
log-log figure ``scaling.png`` (and ``scaling.json``) to ``--out``.
"""

from __future__ import annotations

import math
import time

import numpy as np

__all__ = ['side_for', 'scaling_scenario', 'run_scaling']

DENSITY_REF = (25, 8.0)
"""(N, side [m]) of the reference density: the N = 25 benchmark in [0,8]^3."""


def side_for(n: int) -> float:
    """Cube side [m] that holds N drones at the reference density (12.7 m for 100, 27.4 m for 1000)."""
    n_ref, side_ref = DENSITY_REF
    return round(side_ref * (n / n_ref) ** (1.0 / 3.0), 1)


def scaling_scenario(n: int, generator: str, solver: str, seed: int = 0):
    """The scenario of one scaling run."""
    from ..core.scenario import scenario_from_dict

    return scenario_from_dict({'name': f'scale_{generator}_n{n}', 'domain': {'type': 'cube', 'side': side_for(n)},
                               'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
                               'drones': {'count': n, 'radius': 1.0, 'generator': generator, 'seed': seed},
                               'mpc': {'horizon': 5, 'solver': solver}, 'run': {'time_limit_s': 60.0}})


def _one(n: int, generator: str, solver: str, ticks: int) -> dict:
    from ..core.engine import Engine
    from ..core.metrics import closed_loop_margins

    sc = scaling_scenario(n, generator, solver)
    eng = Engine(sc)
    step_ms, propose_ms, fallbacks, states, inputs = [], [], 0, [eng.state.copy()], []
    t0 = time.perf_counter()
    for _ in range(ticks):
        if eng.outcome() is not None:
            break
        res = eng.control()
        step_ms.append(res.solve_time_s * 1000.0)
        propose_ms.append(res.propose_time_s * 1000.0)
        fallbacks += res.fallback is not None
        eng.plant_step(res.u0)
        states.append(eng.state.copy())
        inputs.append(res.u0)
    margins = closed_loop_margins(np.array(states), np.array(inputs).reshape(-1, n, 3), sc.radii, sc.domain, sc.dt,
                                  u_max=sc.u_max)
    ms = np.array(step_ms)
    return {'solver': solver, 'generator': generator, 'n': n, 'side_m': side_for(n), 'ticks': len(ms),
            'median_ms': float(np.median(ms)), 'p95_ms': float(np.percentile(ms, 95)), 'max_ms': float(ms.max()),
            'nominal_median_ms': float(np.median(propose_ms)), 'nominal_share': float(np.sum(propose_ms) / ms.sum()),
            'fallbacks': int(fallbacks), 'violations': len(margins.pair_violations),
            'airspace_violations': len(margins.airspace_violations), 'wall_s': time.perf_counter() - t0}


def _exponent(records: list, solver: str, generator: str) -> float | None:
    rows = sorted((r['n'], r['median_ms']) for r in records if r['solver'] == solver and r['generator'] == generator)
    if len(rows) < 2 or rows[0][0] == rows[-1][0]:
        return None
    (n0, t0), (n1, t1) = rows[0], rows[-1]
    return math.log(t1 / t0) / math.log(n1 / n0)


def run_scaling(counts, solvers, generators, ticks: int, out=None, stream=None) -> list:
    """Run every (back-end, generator, N) and print the table and exponents; write the figure to ``out``."""
    import sys

    stream = stream or sys.stdout
    records = []
    print(f"{'back-end':<12} {'gen':<10} {'N':>5} {'side m':>7} {'ticks':>5} {'median ms':>10} {'p95 ms':>9} "
          f"{'max ms':>9} {'nominal':>8} {'fallbacks':>9} {'viol':>5}", file=stream)
    for solver in solvers:
        for gen in generators:
            for n in counts:
                r = _one(n, gen, solver, ticks)
                records.append(r)
                print(f"{solver:<12} {gen:<10} {n:>5} {r['side_m']:>7.1f} {r['ticks']:>5} {r['median_ms']:>10.1f} "
                      f"{r['p95_ms']:>9.1f} {r['max_ms']:>9.1f} {r['nominal_share']:>8.0%} {r['fallbacks']:>9} "
                      f"{r['violations'] + r['airspace_violations']:>5}", file=stream, flush=True)
    for solver in solvers:
        for gen in generators:
            e = _exponent(records, solver, gen)
            if e is not None:
                print(f'growth of the median per tick, {solver} {gen}: N^{e:.2f} from N = {min(counts)} to {max(counts)}',
                      file=stream)
    if out is not None:
        _figure(records, out)
    return records


def _figure(records: list, out) -> None:
    from pathlib import Path

    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from ..io.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for key in sorted({(r['solver'], r['generator']) for r in records}):
        rows = sorted((r['n'], r['median_ms'], r['p95_ms']) for r in records if (r['solver'], r['generator']) == key)
        n = [x[0] for x in rows]
        ax.loglog(n, [x[1] for x in rows], 'o-', label=f'{key[0]} {key[1]} median')
        ax.loglog(n, [x[2] for x in rows], 'x:', alpha=0.6, label=f'{key[0]} {key[1]} p95')
    ax.axhline(100.0, color='grey', lw=0.8, ls='--')
    ax.set_xlabel('drones N (fixed density)')
    ax.set_ylabel('controller time per tick [ms]')
    ax.set_title('Per-tick time against N (H = 5)')
    ax.legend(fontsize=7)
    fig.tight_layout()
    Path(out).mkdir(parents=True, exist_ok=True)
    with atomic_path(Path(out) / 'scaling.png') as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
