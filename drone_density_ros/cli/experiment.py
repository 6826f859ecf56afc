"""``ros2 run drone_density_ros experiment NAME``: reproduce the paper's tables and figures on the headless engine.

Experiments: ``tables`` (Tables 1-2, Sections 5.1-5.2), ``horizon-sweep`` (Figures 2-3),
``validation`` (Figure 7), ``capacity`` (the largest N every seed resolves, up to the packing
number, with the MPC alone and with the coordination layer), ``disturbance`` and ``robustness`` (wind and
imperfect odometry), ``margins`` (fixed vs speed-dependent separation margins). Each writes a report folder
(default ``runs/experiments/NAME``):
``runs.csv``, ``summary.md``, ``findings.md``, PNG figures, and caches every finished run in
``<out>/cache`` so a second invocation only runs what is missing. Runs go to a local
process pool (all cores by default) or, with ``--scheduler tcp://host:port``, to an existing
Dask cluster.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from ..core.config_checks import ConfigError, expect_int, expect_number
from ..core.limits import MAX_DRONES
from ..experiments import EXPERIMENTS, experiment_module
from ..experiments.controllers import parse_controllers
from ..experiments.executor import WorkerPoolBroken
from ..experiments.session import ExperimentOptions
from .common import EXIT_STATUS_HELP, OUTPUT_FAULT, OneLineParser, cli_main


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``experiment``."""
    p = OneLineParser(prog='experiment', description=__doc__.split('\n\n')[0].replace('``', ''),
                      epilog='Examples: experiment tables | experiment horizon-sweep --quick --workers 2 | '
                             'experiment validation --scheduler tcp://10.0.0.5:8786 --out runs/validation. '
                             + EXIT_STATUS_HELP.replace('the run failed', 'the worker pool broke')
                             + '; 130 interrupted (finished runs stay cached)')
    p.add_argument('name', metavar='NAME', help=f'experiment: {", ".join(EXPERIMENTS)}')
    p.add_argument('--quick', action='store_true', help='the small CI-sized variant (about a minute on 2 cores)')
    p.add_argument('--out', metavar='DIR', help='report folder (default runs/experiments/NAME)')
    p.add_argument('--workers', metavar='K', type=int, help='local worker processes (default: all cores)')
    p.add_argument('--scheduler', metavar='ADDR', help='run on the Dask cluster of this scheduler (tcp://host:port)')
    p.add_argument('--seeds', metavar='S', type=int,
                   help='seeds per configuration (default: quick 1; full: 2 horizon-sweep, 3 validation)')
    p.add_argument('--limit', metavar='K', type=int,
                   help='run only K runs of the plan, spread evenly over it (to time a subset and extrapolate)')
    p.add_argument('--n-max', metavar='N',
                   help='validation, capacity, margins: largest N of every ladder, an integer or "packing" (the finite '
                        'packing number of '
                        'each configuration); default floor(N_dyn_jam) + 2 in full mode')
    p.add_argument('--only', metavar='TEXT', help='validation, capacity, margins: only the configurations whose label contains '
                                                   'TEXT (e.g. "[0,9]^3 r2")')
    p.add_argument('--controllers', metavar='LIST',
                   help='horizon-sweep, validation, capacity, margins: comma-separated controllers, reported side by side: '
                        'mpc (the MPC alone, the default), coordinated (under the coordination layer), speed-margin '
                        '(pairs planned c^2/(4U) farther while closing at c), fixed-margin (V^2/U farther always); '
                        'capacity runs mpc,coordinated and margins the three margins unless told')
    p.add_argument('--connect-timeout', metavar='SECONDS', type=float, default=10.0,
                   help='how long to try to reach the Dask scheduler (default 10 s)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    p.add_argument('--cached-only', action='store_true',
                   help='start no run: write the report from the runs already in <out>/cache (a look at a long '
                        'experiment while it runs, or after an interrupt; a ladder stops at its first level not '
                        'cached in full)')
    return p


MAX_WORKERS = 4 * (os.cpu_count() or 1)
"""Most local worker processes: each takes about 150 MB and a core; more than a few per core only queue."""

MAX_SEEDS = 100
"""Most seeds per configuration: each repeats the whole plan (the full horizon sweep: 2688 runs per seed)."""


def options_from_args(args) -> ExperimentOptions:
    """Validated :class:`ExperimentOptions` from parsed arguments."""
    if args.name not in EXPERIMENTS:
        raise ConfigError('NAME', f'unknown experiment {args.name!r}; choose one of {", ".join(EXPERIMENTS)}')
    n_max = args.n_max
    if n_max is not None and n_max != 'packing':
        try:
            n_max = int(n_max)
        except ValueError:
            raise ConfigError('--n-max', f'expected an integer or "packing", got {args.n_max!r}') from None
    for flag, value, most in (('--workers', args.workers, MAX_WORKERS), ('--seeds', args.seeds, MAX_SEEDS),
                              ('--limit', args.limit, None), ('--n-max', n_max if n_max != 'packing' else None, MAX_DRONES)):
        if value is not None:
            expect_int(value, flag, minimum=1, maximum=most)
    if args.scheduler is not None:
        if args.workers is not None:
            raise ConfigError('--workers', 'not used with --scheduler (the cluster\'s workers run the sweep); give one of them')
        if '://' not in args.scheduler:
            raise ConfigError('--scheduler', f'expected an address like tcp://host:8786, got {args.scheduler!r}')
    expect_number(args.connect_timeout, '--connect-timeout', positive=True, maximum=3600.0)
    out = Path(args.out) if args.out else Path('runs') / 'experiments' / args.name
    if out.exists() and not out.is_dir():
        raise ConfigError('--out', f'{out} exists and is not a directory')
    if args.only is not None and args.name not in ('validation', 'capacity', 'margins'):
        raise ConfigError('--only', f'only the validation, capacity and margins experiments have configurations to choose, '
                                    f'not {args.name}')
    controllers = None
    if args.controllers is not None:
        if args.name not in ('horizon-sweep', 'validation', 'capacity', 'margins'):
            raise ConfigError('--controllers', f'the {args.name} experiment runs no controller')
        controllers = parse_controllers(args.controllers)
    extra = {k: v for k, v in (('n_max', n_max), ('only', args.only), ('controllers', controllers)) if v is not None}
    return ExperimentOptions(name=args.name, out=out, quick=args.quick, workers=args.workers, scheduler=args.scheduler,
                             seeds=args.seeds, limit=args.limit, connect_timeout_s=args.connect_timeout,
                             progress=not args.no_progress, cached_only=args.cached_only, extra=extra)


def _terminate(signum, frame):
    raise KeyboardInterrupt


@cli_main
def main(argv) -> int:
    """Run ``experiment`` with ``argv``; returns the exit status (130 when interrupted: finished runs stay cached)."""
    options = options_from_args(build_parser().parse_args(argv))
    try:
        options.out.mkdir(parents=True, exist_ok=True)       # an impossible --out is refused before any run
    except OSError as exc:
        raise ConfigError('--out', f'cannot create {options.out}: {exc.strerror or exc}') from None
    module = experiment_module(options.name)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        out = module.run(options)
    except WorkerPoolBroken as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:                             # the report folder: a full disk, read-only, vanished
        from ..io.atomic import describe_write_error

        print(f'error: {options.name}: cannot write to {options.out}: {describe_write_error(exc)} (the runs cached '
              f'in {options.out}/cache before the fault are kept; the same command resumes once the folder is writable)',
              file=sys.stderr)
        return OUTPUT_FAULT
    except KeyboardInterrupt:
        print(f'\n{options.name}: interrupted; finished runs are cached in {options.out}/cache, run the same command to '
              'resume', file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f'{options.name}: report in {out}/ (summary.md, findings.md, runs.csv, figures)')
    return 0


entry = main.entry

if __name__ == '__main__':
    entry()
