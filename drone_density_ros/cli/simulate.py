"""``ros2 run drone_density_ros simulate SCENARIO.yaml``: run a scenario headless, in lock-step.

The closed loop of the ROS graph without ROS: the joint MPC on the exact double integrator,
deterministic for a given scenario and seed, classified by simulated time only. Prints a
summary; ``--out DIR`` writes ``summary.json`` and ``trajectory.npz`` (each atomically: when the
disk is full or the folder read-only or gone, the summary still reaches stdout, nothing half-written
is left and the exit status is 3); ``--json`` prints the summary as JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core.engine import simulate
from ..core.registry import BACKENDS
from ..core.scenario import TERMINALS, load_scenario
from ..core.config_checks import ConfigError
from .common import (EXIT_STATUS_HELP, OUTPUT_FAULT, OneLineParser, cli_main, dump_json, override_scenario,
                     write_outputs)


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``simulate``."""
    p = OneLineParser(prog='simulate', description=__doc__.split('\n\n')[0].replace('``', ''),
                      epilog='Example: simulate config/default.yaml --solver fast --out runs/default --json. '
                             + EXIT_STATUS_HELP)
    p.add_argument('scenario', help='scenario YAML file (see README, "Scenario format")')
    p.add_argument('--solver', help=f"override mpc.solver: the MPC back-end ({', '.join(BACKENDS.names())}, or a "
                   "plug-in 'package.module:Factory')")
    p.add_argument('--horizon', type=int, help='override mpc.horizon [steps]')
    p.add_argument('--terminal', choices=TERMINALS, help='override mpc.terminal (rest = recursively feasible)')
    p.add_argument('--time-limit', type=float, help='override run.time_limit_s [s of simulated time]')
    p.add_argument('--seed', type=int, help='override mpc.seed (symmetry break)')
    p.add_argument('--out', metavar='DIR', help='write trajectory.npz and summary.json here')
    p.add_argument('--json', action='store_true', help='print the summary as JSON on stdout')
    p.add_argument('--progress', action='store_true', help='print one line per simulated second to stderr')
    return p


def apply_overrides(scenario, args):
    """The scenario with the command-line overrides applied, each validated by the scenario's own field check
    and the run size limits (an error names the flag and the field: ``--horizon (mpc.horizon): must be <= 12, ...``).
    """
    return override_scenario(scenario, {
        '--solver': ('mpc.solver', args.solver), '--horizon': ('mpc.horizon', args.horizon),
        '--terminal': ('mpc.terminal', args.terminal), '--seed': ('mpc.seed', args.seed),
        '--time-limit': ('run.time_limit_s', args.time_limit)})


def _m(value) -> str:
    return 'n/a' if value is None else f'{value:+.2e} m'


def format_summary(s: dict) -> str:
    """Human-readable lines of a run summary."""
    sep = ('n/a' if s['min_separation_m'] is None
           else f"{s['min_separation_m']:.4f} m (margin {s['min_separation_margin_m']:+.2e} m)")
    return '\n'.join([
        f"scenario    {s['scenario']}: N = {s['n_drones']}, solver {s['solver']}, H = {s['horizon']}, terminal {s['terminal']}",
        f"outcome     {s['outcome']} after {s['steps']} steps ({s['sim_time_s']:.1f} s simulated, {s['wall_time_s']:.1f} s wall)"
        + (f": {s['unreachable_reason']}" if s.get('unreachable_reason') else ''),
        f"separation  min {sep}, violations {s['violations']} (in continuous time)",
        f"between     the samples: min margin {_m(s.get('min_separation_margin_ct_m'))}, airspace clearance "
        f"{_m(s.get('min_clearance_margin_m'))} at the samples, {_m(s.get('min_clearance_margin_ct_m'))} between, "
        f"{s.get('airspace_violations', 0)} airspace violations",
        f"controller  step median {s['step_ms_median']:.2f} ms, p95 {s['step_ms_p95']:.2f} ms, max {s['step_ms_max']:.2f} ms; "
        f"fallbacks {s['fallbacks']} {s['fallback_kinds'] or ''}; statuses {s['statuses']}",
        f"trajectory  mean pairwise {s['mean_pairwise_distance_m']:.3f} m, mean step {s['mean_step_distance_m']:.4f} m, "
        f"jerk integral {s['jerk_integral_m2ps5']:.1f} m^2/s^5",
        *([_uncertainty_line(s['uncertainty'])] if s.get('uncertainty') else []),
    ])


def _uncertainty_line(u: dict) -> str:
    """The uncertainty block of a summary (:func:`..core.engine.uncertainty_record`) in one line."""
    t = u.get('tube') or {}
    tube = (f"tube {t['z_p']:.4f} m / {t['z_v']:.4f} m/s, correction <= {t['c_max']:.3f} m/s^2 (k_p {t['k_p']:.3g}, "
            f"k_v {t['k_v']:.3g})" if t else 'no tube')
    return (f"uncertainty {'robust' if u['robust'] else 'trusting the estimates (robust: false)'}: {tube}; occurred: "
            f"disturbance <= {u['disturbance_max_mps2']:.3f} m/s^2, estimate error <= {u['estimate_error_max_m']:.4f} m / "
            f"{u['estimate_error_max_mps']:.4f} m/s, deviation from the nominal <= {u['deviation_max_m']:.4f} m; "
            f"{u['tube_exceeded']} ticks beyond the bounds")


@cli_main
def main(argv) -> int:
    """Run ``simulate`` with ``argv``; returns the exit status."""
    args = build_parser().parse_args(argv)
    sc = apply_overrides(load_scenario(args.scenario), args)
    out = Path(args.out) if args.out else None
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)     # an impossible --out is refused before the run
        except OSError as exc:
            raise ConfigError('--out', f'cannot write to {out}: {exc.strerror or exc}') from None

    def tick(eng, res):
        if args.progress and eng.tick % int(round(1 / sc.dt)) == 0:
            print(f'  t = {eng.t:6.1f} s  {res.status:<14} {res.solve_time_s * 1000:7.2f} ms', file=sys.stderr)

    result = simulate(sc, on_tick=tick)
    summary = result.summary()
    lost = None if out is None else write_outputs(out, {'summary.json': dump_json(summary) + '\n',
                                                        'trajectory.npz': result.save_npz})
    if args.json:
        print(json.dumps(json.loads(dump_json(summary)), indent=2))
    else:
        print(format_summary(summary))
        if out is not None and lost is None:
            print(f'wrote {out / "trajectory.npz"} and summary.json')
    if lost:
        print(f'error: {lost}', file=sys.stderr)
        return OUTPUT_FAULT
    return 0


entry = main.entry

if __name__ == '__main__':
    entry()
