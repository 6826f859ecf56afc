"""``swarm SCENARIO.yaml``: bring up the whole graph, run it until the outcome is decided, summarise.

Starts one ``drone_sim`` per drone, the ``coordinator``, the ``monitor``, the ``sim_clock``
and (with recording on) the ``recorder``: by default each node in its own process (real
DDS between them), with ``--composed`` all in this process on one executor (for large N;
DDS discovery degrades past about 100 participants on one host) except the recorder, which
keeps a process of its own so that it does not compete with the controller for the executor. It stops on its own when
the monitor decides the outcome (reached, deadlock, infeasible, time limit, or a fault), shuts every
node down cleanly and prints a summary; ``--out DIR`` puts the bag (when recording),
``summary.json`` (the keys of ``simulate --json`` plus ``ticks_on_time_fraction``),
``trajectory.npz`` and the node logs there. A malformed scenario or option stops the bring-up
before any node starts (exit 2). When the run's files cannot be written (a full disk, a read-only
or vanished folder) the summary still reaches stdout, nothing half-written is left and the exit
status is 3.

This module is the command line only: the graph is :mod:`.graph`'s specification, brought up by
:mod:`.bringup` and watched by :mod:`.supervisor`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from ..cli.common import EXIT_STATUS_HELP, OneLineParser
from ..core.config_checks import ConfigError, expect_number
from ..core.scenario import load_scenario
from .graph import CLOCK_MODES, DRONE_CONTRACTS, GraphOptions, graph_spec


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``swarm``."""
    p = OneLineParser(prog='swarm', description=__doc__.split('\n\n')[0].replace('``', ''),
                      epilog='Example: swarm config/default.yaml --clock lockstep --out runs/default. '
                             + EXIT_STATUS_HELP.replace('the run failed', 'the run failed (a node died)'))
    p.add_argument('scenario', help='scenario YAML file')
    p.add_argument('--composed', action='store_true', help='all nodes in this process on one executor')
    p.add_argument('--clock', choices=CLOCK_MODES, default='lockstep', help='sim_clock mode (default lockstep)')
    p.add_argument('--rate', type=float, default=1.0, help='real-time factor for --clock realtime (default 1.0)')
    rec = p.add_mutually_exclusive_group()
    rec.add_argument('--record', dest='record', action='store_true', default=True, help='record an MCAP bag (default)')
    rec.add_argument('--no-record', dest='record', action='store_false', help='do not record')
    p.add_argument('--out', metavar='DIR', help='output folder: bag/, summary.json, trajectory.npz, logs/ '
                   '(default runs/<scenario>_<date-time>)')
    p.add_argument('--solver', help="override the scenario's MPC back-end (mpc.solver: fast, exact or a plug-in "
                   "'package.module:Factory')")
    p.add_argument('--time-limit', type=float, help='override run.time_limit_s [s of simulated time]')
    p.add_argument('--odom-rate', type=float, help='odometry rate [Hz] in realtime mode (physics step 1/rate)')
    p.add_argument('--drones', choices=DRONE_CONTRACTS, default='plan',
                   help="how the simulated drones take commands: 'plan' (at their stamps, following cmd_plan; default) "
                        "or 'setpoint' (the latest on receipt, up to 50 ms late, failsafe braking: as autopilots do; "
                        'with --clock realtime)')
    p.add_argument('--startup-timeout', type=float, default=90.0, help='wall seconds to wait for the first tick')
    p.add_argument('--monitor-timeout', type=float, default=60.0,
                   help='wall seconds without a summary from the monitor, while the coordinator ticks, after which the '
                        'run stops with an error (a hung monitor never decides the outcome); 0: never')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    return p


def graph_options(args, output_dir: str = 'runs') -> GraphOptions:
    """The graph options of parsed ``swarm`` arguments (with the bring-up's supervisor)."""
    return GraphOptions(clock=args.clock, rate=args.rate, odom_rate_hz=args.odom_rate, solver=args.solver,
                        record=bool(args.record), output_dir=output_dir, supervisor=True, drones=args.drones)


def run_swarm(args) -> int:
    """Bring up, run and summarise (see the module docstring)."""
    from ..cli.common import OUTPUT_FAULT, dump_json, override_scenario, write_outputs
    from ..cli.simulate import format_summary
    from .bringup import run_graph

    scenario_path = str(Path(args.scenario).resolve())
    sc = load_scenario(scenario_path)              # a bad file or option stops us here, before any node starts
    sc = override_scenario(sc, {'--solver': ('mpc.solver', args.solver),
                                '--time-limit': ('run.time_limit_s', args.time_limit)})
    check_options(args)
    out = Path(args.out) if args.out else Path('runs') / f"{sc.name}_{time.strftime('%Y%m%d-%H%M%S')}"
    if args.record and (out / 'bag').exists() and any((out / 'bag').iterdir()):
        raise ConfigError('--out', f'{out / "bag"} already holds a bag; choose another output folder')
    try:
        (out / 'logs').mkdir(parents=True, exist_ok=True)
        if args.time_limit is not None:            # the nodes read the scenario from a file: the one with the limit
            from ..io.atomic import write_atomic

            import yaml
            scenario_path = str(write_atomic(out / 'scenario.yaml', yaml.safe_dump(sc.to_dict(), sort_keys=False))
                                .resolve())
    except OSError as exc:
        raise ConfigError('--out', f'cannot create {out}: {exc.strerror or exc}') from None
    spec = graph_spec(scenario_path, sc, graph_options(args, str(out.resolve())))
    run = run_graph(spec, sc, composed=bool(args.composed), log_dir=out / 'logs', startup_timeout_s=args.startup_timeout,
                    monitor_timeout_s=args.monitor_timeout)
    error, codes, published = run.error, run.exit_codes, run.odom_published
    result, extra = run.supervisor.result(run.wall_s, args.rate if args.clock == 'realtime' else 1.0, run.run_wall_s)
    summary = result.summary()
    summary.update(extra, clock=args.clock, composed=bool(args.composed), rate=args.rate,
                   bag=str(out / 'bag') if args.record else None, exit_codes=codes, error=error)
    if published:
        summary['odom_published'] = published
    lost = write_outputs(out, {'summary.json': dump_json(summary) + '\n', 'trajectory.npz': result.save_npz})
    if args.record and codes.get('recorder') == OUTPUT_FAULT:
        cut = f'the bag is cut short or missing: the recorder could not write it (see {out / "logs" / "recorder.log"})'
        lost = f'{lost}; {cut}' if lost else f'the run finished but {cut} (the summary is on stdout)'
    if args.json:
        print(dump_json(summary))
    else:
        print(format_summary(summary))
        print(f"graph       {'composed' if args.composed else 'separate processes'}, {args.clock} clock; "
              f"{summary['sim_seconds_per_wall_second']:.2f} simulated s per wall s after {summary['startup_wall_s']:.1f} s "
              f"of start-up; ticks on time {summary['ticks_on_time_fraction']:.3f}; bound margins {summary.get('bounds_live')}")
        print(f'output      {out}')
    if error:
        print(f'error: {error}', file=sys.stderr)
    if lost:
        print(f'error: {lost}', file=sys.stderr)
    return 1 if error else OUTPUT_FAULT if lost else 0


def check_options(args) -> None:
    """The graph options of ``swarm`` within the ranges its nodes accept (``ConfigError`` naming the flag)."""
    expect_number(args.rate, '--rate', minimum=1e-3, maximum=1e4)                  # sim_clock's 'rate'
    if args.odom_rate:                                        # (0: the control rate) drone_sim's 'physics_dt' = 1/rate
        expect_number(args.odom_rate, '--odom-rate', minimum=0.1, maximum=1e4)
    expect_number(args.startup_timeout, '--startup-timeout', positive=True, maximum=86400.0)
    expect_number(args.monitor_timeout, '--monitor-timeout', nonnegative=True, maximum=86400.0)
    if args.drones == 'setpoint' and args.clock != 'realtime':
        raise ConfigError('--drones', 'setpoint: needs --clock realtime (lock-step drones step on the command for '
                          'their time)')


def main(argv=None) -> int:
    """Entry point of ``swarm``."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        return run_swarm(build_parser().parse_args(argv))
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2


def entry():
    """Console-script entry."""
    os.environ.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    raise SystemExit(main())
