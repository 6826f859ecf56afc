#!/usr/bin/env python3
"""Benchmark: ClarabelQP (Clarabel, sparse form) vs StructuredQP (condensed, structured interior point).

Both solve the same recorded problems of real closed loops: antipodal swaps
(``generate_drones('antipodal', ...)``), r = 1 m, V = 2.5 m/s, U = 3 m/s^2, dt = 0.1 s, the
paper's weights, driven for a few ticks by a JointMPC whose fast back-end's QP is the structured solver
(two convexified solves per tick). Every recorded problem is then solved by

* ``clarabel``: ClarabelQP, the reference solver (``drone_density_ros/core/qp/clarabel_reference.py``);
* ``warm``: StructuredQP fed the problems in closed-loop order (its default warm start from
  the previous plan);
* ``cold``: StructuredQP with ``warm_start=False``;

interleaved problem by problem, so that all three see the same machine load. Times are wall
clock of the whole ``solve`` call (assembly included). Usage::

    source scripts/env.sh && python scripts/bench_qp.py [--ticks-scale 1.0] [--cases 7x5,25x5,25x10,50x5] [--clock cpu]

``iters`` counts interior-point iterations, plus the Newton steps of the active-set path
for the structured solver (warm); ``max|du|`` is the largest input difference between
Clarabel and the structured solver over all problems [m/s^2] (Clarabel's default
tolerances leave ~1e-3 there; the structured solver is closer to a tightly converged
Clarabel, see test/test_qp_structured.py).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drone_density_ros.core.domain import cube  # noqa: E402
from drone_density_ros.core.dynamics import DoubleIntegrator  # noqa: E402
from drone_density_ros.core.mpc import JointMPC  # noqa: E402
from drone_density_ros.core.problem import MPCProblem  # noqa: E402
from drone_density_ros.core.qp import ClarabelQP, StructuredQP  # noqa: E402
from drone_density_ros.core.scenario import MPCSettings, generate_drones  # noqa: E402

CASES = {'7x5': (7, 5, 5.0, 20), '25x5': (25, 5, 8.0, 10), '25x10': (25, 10, 8.0, 6), '50x5': (50, 5, 10.0, 6)}
V_MAX, U_MAX, DT = 2.5, 3.0, 0.1


class Recorder:
    """A QP for the fast back-end that records every problem it is given and solves it with ``inner``."""

    def __init__(self, inner):
        self.inner, self.problems = inner, []

    def solve(self, *args):
        self.problems.append(tuple(None if a is None else np.array(a, copy=True) for a in args))
        return self.inner.solve(*args)


def record(n, h, side, ticks, seed=0):
    """Problems of a closed loop of ``ticks`` ticks (antipodal swap, N drones, horizon h, [0, side]^3)."""
    dom = cube(side)
    radii = np.ones(n)
    starts, goals = generate_drones('antipodal', dom, radii, seed)
    settings = MPCSettings(horizon=h)
    mpc = JointMPC(problem_of(radii, dom, settings), settings)
    rec = Recorder(StructuredQP(problem_of(radii, dom, settings)))
    mpc.backend.qp = rec
    plant = DoubleIntegrator(V_MAX, U_MAX, DT)
    x = np.hstack([starts, np.zeros((n, 3))])
    for _ in range(ticks):
        res = mpc.solve(x, goals)
        x, _, _ = plant.step(x, res.u0)
    return (radii, dom, settings), rec.problems


def problem_of(radii, dom, s):
    return MPCProblem.from_settings(radii, dom, V_MAX, U_MAX, DT, s)


def bench(name, n, h, side, ticks, clock=time.perf_counter):
    (radii, dom, s), problems = record(n, h, side, ticks)
    problem = problem_of(radii, dom, s)
    solvers = {'clarabel': ClarabelQP(problem), 'warm': StructuredQP(problem),
               'cold': StructuredQP(problem, warm_start=False)}
    times = {k: [] for k in solvers}
    iters = {k: [] for k in solvers}
    status = {k: {} for k in solvers}
    du = []
    for prob in problems:
        sols = {}
        for key, solver in solvers.items():
            t = clock()
            sol = solver.solve(*prob)
            times[key].append(clock() - t)
            iters[key].append(sol.iterations)
            status[key][sol.status] = status[key].get(sol.status, 0) + 1
            sols[key] = sol
        if sols['clarabel'].inputs is not None and sols['warm'].inputs is not None:
            du.append(float(np.max(np.abs(sols['clarabel'].inputs - sols['warm'].inputs))))
    pairs = np.mean([len(p[2]) for p in problems])
    ms = {k: np.array(v) * 1e3 for k, v in times.items()}
    row = dict(case=name, n=n, h=h, side=side, solves=len(problems), pairs=pairs, du=max(du) if du else float('nan'))
    for k, v in ms.items():
        row[k] = (float(np.median(v)), float(np.percentile(v, 95)), float(np.mean(iters[k])), status[k])
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--cases', default=','.join(CASES), help='comma-separated subset of ' + ', '.join(CASES))
    ap.add_argument('--ticks-scale', type=float, default=1.0, help='multiply the closed-loop ticks per case')
    ap.add_argument('--clock', choices=('wall', 'cpu'), default='wall',
                    help='wall clock (default) or CPU time of this process (less sensitive to other load)')
    opt = ap.parse_args(argv)
    clock = time.perf_counter if opt.clock == 'wall' else time.process_time
    rows = []
    for name in opt.cases.split(','):
        n, h, side, ticks = CASES[name]
        t0 = time.perf_counter()
        rows.append(bench(name, n, h, side, max(1, round(ticks * opt.ticks_scale)), clock))
        print(f'# {name}: {rows[-1]["solves"]} solves in {time.perf_counter() - t0:.1f} s', file=sys.stderr)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'# {opt.clock} clock; load average {load:.1f} on {os.cpu_count()} CPUs')
    head = (f'{"case":>6} {"N":>3} {"H":>3} {"side":>4} {"solves":>6} {"pairs":>6} | {"Clarabel med/p95 ms":>20} | '
            f'{"warm med/p95 ms":>16} | {"cold med/p95 ms":>16} | {"speed-up warm med/p95":>21} | '
            f'{"cold":>11} | {"iters C/w/c":>14} | {"max|du|":>8}')
    print(head)
    print('-' * len(head))
    for r in rows:
        c, w, k = r['clarabel'], r['warm'], r['cold']
        print(f'{r["case"]:>6} {r["n"]:>3} {r["h"]:>3} {r["side"]:>4.0f} {r["solves"]:>6} {r["pairs"]:>6.0f} | '
              f'{c[0]:>9.1f} / {c[1]:>8.1f} | {w[0]:>7.1f} / {w[1]:>6.1f} | {k[0]:>7.1f} / {k[1]:>6.1f} | '
              f'{c[0] / w[0]:>9.1f}x / {c[1] / w[1]:>6.1f}x | {c[0] / k[0]:>4.1f}x/{c[1] / k[1]:>4.1f}x | '
              f'{c[2]:>4.1f}/{w[2]:>4.1f}/{k[2]:>4.1f} | {r["du"]:>8.1e}')
    print()
    for r in rows:
        print(f'{r["case"]}: statuses ' + '; '.join(f'{k} {r[k][3]}' for k in ('clarabel', 'warm', 'cold')))


if __name__ == '__main__':
    main()
