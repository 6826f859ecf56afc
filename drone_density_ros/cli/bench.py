"""``ros2 run drone_density_ros bench``: closed-loop benchmark of the joint MPC.

Runs the headless engine on the paper's scenarios and larger ones and prints, per run,
the median and p95 wall time of the whole controller call per 0.1 s step, the outcome,
steps, the minimum separation margin and the fallbacks. Targets on a 2-core machine:
N = 7, H = 5 in [0,5]^3 median <= 10 ms (the paper's SLSQP controller: about 1.1 s);
N = 25, H = 5 in [0,8]^3 p95 <= 100 ms (real time at 10 Hz); zero separation violations.
The machine is shared and noisy: compare medians and ratios from the same run. The
``filter`` column says whether the safety filter (a verified stop from the next state,
checked or solved every tick) was on; off is the paper's problem exactly.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.config_checks import expect_int
from ..core.engine import simulate
from ..core.limits import MAX_DRONES
from ..core.registry import BACKENDS
from ..core.scenario import scenario_from_dict
from .common import EXIT_STATUS_HELP, OUTPUT_FAULT, OneLineParser, cli_main, dump_json, write_outputs

#: Paper reference (Section 5.3.1 and DESIGN notes): its SLSQP controller's time per step.
PAPER_SLSQP_MS = {(6, 4): 360.0, (7, 5): 1100.0}


def bench_cases(quick: bool) -> list[dict]:
    """The benchmark matrix: (side, N, H, generator, time limit, safety filter) records.

    Every case runs with the safety filter (the default controller); the headline cases also
    run without it, which is the paper's problem exactly (no certified stop per tick).
    """
    def case(side, n, h, gen='antipodal', limit=60.0, sf=True):
        return dict(side=side, n=n, h=h, gen=gen, limit=limit, filter=sf)

    if quick:
        return [case(5.0, 2, 5, limit=40.0), case(5.0, 7, 5, limit=40.0), case(5.0, 7, 5, limit=40.0, sf=False),
                case(8.0, 25, 5, limit=6.0), case(8.0, 25, 5, limit=6.0, sf=False)]
    cases = [case(5.0, n, h, g) for g in ('antipodal', 'random') for n in (2, 4, 6, 7, 8) for h in (4, 5, 10)]
    cases += [case(8.0, n, 5) for n in (10, 16, 25)] + [case(10.0, 50, 5, limit=30.0)]
    cases += [case(5.0, 7, 5, sf=False), case(5.0, 6, 4, sf=False), case(8.0, 25, 5, sf=False),
              case(10.0, 50, 5, limit=30.0, sf=False)]
    return cases


def case_scenario(case: dict, solver: str, seed: int = 0):
    """The scenario of one benchmark case (r = 1 m, V = 2.5 m/s, U = 3 m/s^2, the paper's weights)."""
    return scenario_from_dict({
        'name': f"cube{case['side']:g}_{case['gen']}_n{case['n']}_h{case['h']}",
        'domain': {'type': 'cube', 'side': case['side']}, 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
        'drones': {'count': case['n'], 'radius': 1.0, 'generator': case['gen'], 'seed': seed},
        'mpc': {'horizon': case['h'], 'solver': solver, 'safety_filter': 'braking' if case['filter'] else 'none'},
        'run': {'time_limit_s': case['limit']}})


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``bench``."""
    p = OneLineParser(prog='bench', description=__doc__.split('\n\n')[0].replace('``', ''),
                      epilog=EXIT_STATUS_HELP.replace('the run failed', 'a separation violation'))
    p.add_argument('--quick', action='store_true', help='three short runs (N = 2, 7 in [0,5]^3; N = 25 for 6 s)')
    p.add_argument('--solver', default='fast', help=f"MPC back-end ({', '.join(BACKENDS.names())}, or a plug-in "
                   "'package.module:Factory'; default fast)")
    p.add_argument('--json', metavar='FILE', help='write one record per run to FILE')
    p.add_argument('--only', metavar='N', type=int, action='append', help='only runs with this many drones (repeatable)')
    fz = p.add_argument_group('fuzz', 'random scenarios through the closed loop, checked in continuous time '
                              '(see drone_density_ros/cli/fuzz.py)')
    fz.add_argument('--fuzz', metavar='K', type=int, help='run K random scenarios instead of the benchmark matrix')
    fz.add_argument('--seed', type=int, default=0, help='first fuzz seed (default 0)')
    fz.add_argument('--workers', type=int, default=2, help='fuzz worker processes (default 2)')
    fz.add_argument('--out', metavar='DIR', help='fuzz: write runs.json and the scenario of every violating run here; '
                    'scaling: scaling.json and scaling.png; side by side: side_by_side.json')
    sg = p.add_argument_group('scaling', 'per-tick time against N at the density of the N = 25 benchmark, every '
                              'back-end (see drone_density_ros/cli/scaling.py)')
    sg.add_argument('--scaling', metavar='N', type=int, action='append',
                    help='run these N (repeatable, e.g. --scaling 25 --scaling 100 --scaling 1000) instead of the matrix')
    sg.add_argument('--backends', default='fast,distributed',
                    help='scaling: comma-separated back-ends (default fast,distributed)')
    sg.add_argument('--generators', default='random,antipodal', help='scaling: comma-separated generators')
    sg.add_argument('--ticks', type=int, default=40, help='scaling: control ticks per run (default 40)')
    sb = p.add_argument_group('side by side', 'the back-ends on the same whole runs at the density of --scaling '
                              '(see drone_density_ros/cli/side_by_side.py)')
    sb.add_argument('--side-by-side', action='store_true',
                    help='run N = 7, 25, 100 (or --only N) to their outcomes with every back-end of --backends and '
                    'generator of --generators: outcome, time to the goals, path length, fallbacks, per-tick time; '
                    'side_by_side.json in --out')
    se = p.add_argument_group('search', "the coordination layer's search on fixed swaps "
                              '(see drone_density_ros/cli/search_bench.py)')
    se.add_argument('--search', action='store_true',
                    help='time the searches from the [0,5]^3 example to the capacity frontier: wall time, successors, '
                    'ms per successor, outcome (--json FILE: the rows)')
    se.add_argument('--frontier', action='store_true', help='search: also two full-budget searches of 16-17 drones')
    se.add_argument('--repeats', type=int, default=1, help='search: runs of each case (default 1)')
    return p


@cli_main
def main(argv) -> int:
    """Run ``bench`` with ``argv``; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.fuzz is not None:
        return _fuzz(args)
    if args.scaling:
        return _scaling(args)
    if args.side_by_side:
        return _side_by_side(args)
    if args.search:
        return _search(args)
    BACKENDS.check(args.solver, '--solver')
    for n in args.only or ():
        expect_int(n, '--only', minimum=1, maximum=MAX_DRONES)
    records = []
    head = (f"{'domain':<8} {'N':>3} {'H':>3} {'scenario':<10} {'filter':>6} {'median ms':>10} {'p95 ms':>8} "
            f"{'outcome':<11} {'steps':>5} {'min margin m':>13} {'fallbacks':>9} {'viol':>4}")
    print(head)
    print('-' * len(head))
    for case in bench_cases(args.quick):
        if args.only and case['n'] not in args.only:
            continue
        sc = case_scenario(case, args.solver)
        s = simulate(sc).summary()
        rec = {'domain': f"[0,{case['side']:g}]^3", 'n_drones': case['n'], 'horizon': case['h'], 'solver': args.solver,
               'scenario': case['gen'], 'safety_filter': case['filter'], 'step_ms_median': s['step_ms_median'],
               'step_ms_p95': s['step_ms_p95'],
               'outcome': s['outcome'], 'steps': s['steps'], 'min_separation_margin_m': s['min_separation_margin_m'],
               'fallbacks': s['fallbacks'], 'violations': s['violations'], 'sim_time_s': s['sim_time_s'],
               'paper_slsqp_ms': PAPER_SLSQP_MS.get((case['n'], case['h']))}
        records.append(rec)
        margin = rec['min_separation_margin_m']
        print(f"{rec['domain']:<8} {case['n']:>3} {case['h']:>3} {case['gen']:<10} {'on' if case['filter'] else 'off':>6} "
              f"{rec['step_ms_median']:>10.2f} "
              f"{rec['step_ms_p95']:>8.2f} {rec['outcome']:<11} {rec['steps']:>5} "
              f"{(margin if margin is not None else float('nan')):>13.2e} {rec['fallbacks']:>9} {rec['violations']:>4}",
              flush=True)
    total_viol = sum(r['violations'] for r in records)
    print(f'\nruns {len(records)}, separation violations in closed loop: {total_viol}')
    lost = None
    if args.json:
        path = Path(args.json)
        lost = write_outputs(path.parent, {path.name: dump_json(records) + '\n'})
        print(f'error: bench: {lost}' if lost else f'wrote {args.json}', file=sys.stderr)
    return 1 if total_viol else OUTPUT_FAULT if lost else 0


def _search(args) -> int:
    """``bench --search``: the layer's search timed (:mod:`.search_bench`)."""
    from .search_bench import run_search_bench

    rows = run_search_bench(args.frontier, expect_int(args.repeats, '--repeats', minimum=1, maximum=100))
    if args.json:
        path = Path(args.json)
        lost = write_outputs(path.parent, {path.name: dump_json(rows) + '\n'})
        print(f'error: bench: {lost}' if lost else f'wrote {args.json}', file=sys.stderr)
        return OUTPUT_FAULT if lost else 0
    return 0


def _backends_and_generators(args) -> tuple[list, list]:
    """``--backends`` and ``--generators`` as lists, each name checked (one clear line for a bad one)."""
    from ..core.config_checks import ConfigError

    solvers = [s for s in args.backends.split(',') if s]
    for s in solvers:
        BACKENDS.check(s, '--backends')
    gens = [g for g in args.generators.split(',') if g]
    for g in gens:
        if g not in ('random', 'antipodal', 'crossing', 'opposite_faces'):
            raise ConfigError('--generators', f'unknown generator {g!r}')
    return solvers, gens


def _write_records(args, name: str, records: list, also: str = '') -> int:
    """``name`` in ``--out`` (when given); the exit status: 1 on a violation, else OUTPUT_FAULT if it was lost."""
    lost = None
    if args.out:
        lost = write_outputs(Path(args.out), {name: dump_json(records) + '\n'})
        print(f'error: bench: {lost}' if lost else f'wrote {args.out}/{name}{also}', file=sys.stderr)
    viol = sum(r['violations'] + r['airspace_violations'] for r in records)
    return 1 if viol else OUTPUT_FAULT if lost else 0


def _scaling(args) -> int:
    from .scaling import run_scaling

    solvers, gens = _backends_and_generators(args)
    for n in args.scaling:
        expect_int(n, '--scaling', minimum=2, maximum=MAX_DRONES)
    expect_int(args.ticks, '--ticks', minimum=1, maximum=10_000)
    records = run_scaling(sorted(set(args.scaling)), solvers, gens, args.ticks, out=args.out)
    return _write_records(args, 'scaling.json', records, ' and scaling.png')


def _side_by_side(args) -> int:
    from .side_by_side import DEFAULT_COUNTS, run_side_by_side

    solvers, gens = _backends_and_generators(args)
    for n in args.only or ():
        expect_int(n, '--only', minimum=2, maximum=MAX_DRONES)
    records = run_side_by_side(sorted(set(args.only)) if args.only else DEFAULT_COUNTS, solvers, gens)
    return _write_records(args, 'side_by_side.json', records)


def _fuzz(args) -> int:
    from ..core.config_checks import ConfigError
    from .fuzz import run_fuzz

    for flag, value, low in (('--fuzz', args.fuzz, 1), ('--workers', args.workers, 1), ('--seed', args.seed, 0)):
        if value < low:
            raise ConfigError(flag, f'must be >= {low}, got {value}')
    records, code = run_fuzz(args.fuzz, seed=args.seed, workers=args.workers, out=args.out)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        with open(Path(args.out) / 'runs.json', 'w') as fp:
            dump_json(records, fp)
    return code


entry = main.entry

if __name__ == '__main__':
    entry()
