"""``ros2 run drone_density_ros bench_graph``: performance of the ROS graph (prints numbers).

Two measurements, each a real bring-up of the graph (``swarm``):

* real time: N = 25 in [0,8]^3, composed, real-time factor 1, for up to 60 s of simulated time
  (the swarm stops once its outcome is decided), with odometry at the drones' default 10 Hz
  and at 50 Hz: the fraction of coordinator ticks on time (target >= 99 %) and the odometry
  rate against the declared one;
* lock-step: N = 7 in [0,5]^3, composed and in separate processes: simulated seconds per
  wall second (target >= 5);
* recording: the real-time set-up again with the recorder on: messages in the bag per
  odometry topic against the number each drone published (no loss means equal);
* uncertainty (only with ``--only uncertainty``): ``--runs K`` (default 20) random swaps of N = 3..8 drones
  (r = 0.5 m, [0,8]^3) under issue 18's bounds (gusts up to 0.5 m/s^2, 2 cm / 5 cm/s odometry, 50 ms + 50 ms
  latency), the robust controller (``--controller trusting``: the same drones, ``robust: false``), in real time
  (``--clock lockstep`` too): outcome, violations and the least continuous-time margin of the true states
  (``ground_truth``), ticks on time. In real time the robust
  guarantee is not established (README, "Wind, noise and late odometry"): this measures it;
* interop (only with ``--only interop``, its own options: ``bench_graph --only interop --help``):
  the standalone coordinator against the outsider's setpoint drones (``examples/setpoint_drones.py``),
  the separation they keep measured by that simulator (:mod:`.bench_interop`).

``--quick`` shortens them (N = 10 for 10 s; N = 7 for 10 s). The machine is shared: the
numbers are medians of one run each, compare them only with runs on the same machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from ..core.scenario import scenario_from_dict
from .common import cli_main, dump_json


ODOM_RATES_HZ = (10, 50)
"""Odometry rates of the real-time measurement [Hz]: the drones' default (physics step = the control
period, the paper's dt = 0.1 s) and five times that."""


LOCKSTEP_LAYOUTS = (('composed', ['--composed']), ('separate processes', []))
"""The lock-step measurement's two bring-ups: all nodes on one executor, and one process per node."""


def _scenario_file(folder: Path, name: str, side: float, n: int, limit: float) -> str:
    import yaml

    sc = scenario_from_dict({'name': name, 'domain': {'type': 'cube', 'side': side}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': {'count': n, 'radius': 1.0, 'generator': 'antipodal', 'seed': 0},
                             'run': {'time_limit_s': limit, 'deadlock_window_s': 2 * limit}})
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(sc.to_dict(), sort_keys=False))
    return str(path)


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``bench_graph``."""
    p = argparse.ArgumentParser(prog='bench_graph', description=__doc__.split('\n\n')[0].replace('``', ''))
    p.add_argument('--quick', action='store_true', help='N = 10 / 7 for 10 s of simulated time each')
    p.add_argument('--json', metavar='FILE', help='write both summaries to FILE')
    p.add_argument('--only', choices=('realtime', 'lockstep', 'recording', 'uncertainty', 'interop'),
                   help="run one of the measurements (uncertainty and interop: only this way; interop's options: "
                        '--only interop --help)')
    p.add_argument('--runs', type=int, default=20, help='uncertainty: how many runs (1 to 1000)')
    p.add_argument('--clock', choices=('realtime', 'lockstep'), default='realtime', help='uncertainty: the clock')
    p.add_argument('--controller', choices=('robust', 'trusting'), default='robust',
                   help='uncertainty: the robust controller (default) or the MPC trusting its estimates (robust: false, '
                        'the same drones): the need for the robust margin, in numbers')
    return p


def _interop_argv(argv) -> list | None:
    """The arguments for :mod:`.bench_interop` when ``argv`` selects ``--only interop`` (it has its own options)."""
    argv = list(argv)
    for i, a in enumerate(argv):
        if a == '--only=interop':
            return argv[:i] + argv[i + 1:]
        if a == '--only' and argv[i + 1:i + 2] == ['interop']:
            return argv[:i] + argv[i + 2:]
    return None


@cli_main
def main(argv) -> int:
    """Run ``bench_graph`` with ``argv``; returns the exit status."""
    rest = _interop_argv(argv)
    if rest is not None:
        from .bench_interop import main as interop_main
        return interop_main(rest)
    from ..nodes.swarm import build_parser as swarm_parser
    from ..nodes.swarm import run_swarm

    args = build_parser().parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    limit = 10.0 if args.quick else 60.0
    results = {}
    if args.only == 'uncertainty':
        from ..core.config_checks import expect_int

        results['uncertainty'] = _uncertainty(tmp, expect_int(args.runs, '--runs', minimum=1, maximum=1000), args.clock,
                                              swarm_parser, run_swarm, robust=args.controller == 'robust')
    if args.only in (None, 'realtime'):
        n = 10 if args.quick else 25
        path = _scenario_file(tmp, f'rt_cube8_n{n}', 8.0, n, limit)
        for hz in ODOM_RATES_HZ:
            out = tmp / f'realtime_{hz}hz'
            run_swarm(swarm_parser().parse_args([path, '--composed', '--clock', 'realtime', '--rate', '1', '--odom-rate',
                                                 str(hz), '--no-record', '--out', str(out), '--json']))
            s = json.loads((out / 'summary.json').read_text())
            results[f'realtime_{hz}hz'] = s
            print(f"real time, N = {n} composed, odometry declared {hz} Hz, {s['sim_time_s']:.1f} s simulated: ticks on "
                  f"time {100 * s['ticks_on_time_fraction']:.1f} % (target >= 99 %), {s['late_ticks']} withheld as late, "
                  f"{s['deadline_skips']} fell back at the solve deadline, "
                  f"{s['late_commands']} late commands; solve median {s['step_ms_median']:.1f} ms p95 "
                  f"{s['step_ms_p95']:.1f} ms; odometry median {s['odom_rate_hz_median']:.1f} Hz, min "
                  f"{s['odom_rate_hz_min']:.1f} Hz; min separation {s['min_separation_m']:.6f} m; outcome {s['outcome']}")
    if args.only in (None, 'lockstep'):
        path = _scenario_file(tmp, 'ls_cube5_n7', 5.0, 7, limit if args.quick else 40.0)
        for layout, extra in LOCKSTEP_LAYOUTS:
            out = tmp / f'lockstep_{layout}'
            run_swarm(swarm_parser().parse_args([path, *extra, '--clock', 'lockstep', '--no-record', '--out', str(out),
                                                 '--json']))
            s = json.loads((out / 'summary.json').read_text())
            results[f'lockstep_{layout}'] = s
            print(f"lock-step, N = 7 {layout}: {s['sim_seconds_per_wall_second']:.2f} simulated s per wall s "
                  f"(target >= 5; from the first tick to the outcome, {s['run_wall_s']:.1f} s, after "
                  f"{s['startup_wall_s']:.1f} s of start-up); {s['steps']} steps, solve median {s['step_ms_median']:.1f} ms; "
                  f"outcome {s['outcome']}")
    if args.only in (None, 'recording'):
        results['recording'] = _recording(tmp, 10 if args.quick else 25, limit, swarm_parser, run_swarm)
    if args.json:
        with open(args.json, 'w') as fp:
            dump_json(results, fp)
    return 0


UNCERTAINTY_BOUNDS = {'accel_disturbance_max': 0.5, 'position_noise_m': 0.02, 'velocity_noise_mps': 0.05,
                      'odom_latency_max_s': 0.05, 'command_latency_max_s': 0.05}
"""The bounds of the uncertainty measurement (issue 18's target)."""


def _uncertainty(tmp: Path, runs: int, clock: str, swarm_parser, run_swarm, robust: bool = True) -> list:
    """Random swaps under :data:`UNCERTAINTY_BOUNDS` through the graph: one line per run, then the tally. The drones
    are placed for the robust controller and listed; ``robust=False`` flies the same drones with ``robust: false``.
    """
    import numpy as np
    import yaml

    out = []
    kind = 'robust' if robust else 'trusting'
    for i in range(runs):
        n = int(np.random.default_rng([11, i]).integers(3, 9))
        spec = {'name': f'unc_rt_{i}', 'domain': {'type': 'cube', 'side': 8.0}, 'v_max': 2.5, 'u_max': 3.0,
                'drones': {'count': n, 'radius': 0.5, 'generator': 'random', 'seed': i}, 'run': {'time_limit_s': 40.0},
                'uncertainty': {**UNCERTAINTY_BOUNDS, 'seed': i}}
        path = tmp / f'unc_{i}.yaml'
        listed = scenario_from_dict(spec).to_dict()
        if not robust:
            listed['uncertainty'] = {**listed['uncertainty'], 'robust': False}
        path.write_text(yaml.safe_dump(listed, sort_keys=False))
        folder = tmp / f'unc_{i}'
        run_swarm(swarm_parser().parse_args([str(path), '--clock', clock, '--no-record', '--out', str(folder), '--json']))
        s = json.loads((folder / 'summary.json').read_text())
        margin = min(v for v in (s.get('min_separation_margin_ct_m'), s.get('min_clearance_margin_ct_m')) if v is not None)
        r = {'run': i, 'n': n, 'outcome': s['outcome'], 'violations': s['violations'],
             'airspace_violations': s.get('airspace_violations', 0), 'least_margin_m': margin,
             'ticks_on_time_fraction': s.get('ticks_on_time_fraction'), 'sim_time_s': s['sim_time_s']}
        out.append(r)
        print(f"uncertainty {clock} {kind} run {i}: N = {n}, {r['outcome']} at {r['sim_time_s']:.1f} s, violations "
              f"{r['violations']} + {r['airspace_violations']} airspace, least margin {margin:+.4f} m (true states), "
              f"ticks on time {100 * (r['ticks_on_time_fraction'] or 0):.1f} %", flush=True)
    bad = [r for r in out if r['violations'] or r['airspace_violations'] or r['least_margin_m'] < -1e-9]
    print(f"uncertainty {clock} {kind}: {len(out) - len(bad)} of {len(out)} runs without a "
          f"violation; least margin "
          f"{min(r['least_margin_m'] for r in out):+.4f} m; reached {sum(r['outcome'] == 'reached' for r in out)} "
          f"of {len(out)}")
    return out


def _recording(tmp: Path, n: int, limit: float, swarm_parser, run_swarm) -> dict:
    """The real-time graph with the recorder on: recorded against published odometry per drone."""
    from ..io.bag_reader import topic_summary

    path = _scenario_file(tmp, f'rec_cube8_n{n}', 8.0, n, limit)
    run_swarm(swarm_parser().parse_args([path, '--composed', '--clock', 'realtime', '--rate', '1', '--odom-rate', '50',
                                         '--out', str(tmp / 'recording'), '--json']))
    s = json.loads((tmp / 'recording' / 'summary.json').read_text())
    published = s.get('odom_published', {})
    recorded = {t: c for t, (_, c) in topic_summary(tmp / 'recording' / 'bag').items()}
    lost = {t: p - recorded.get(t, 0) for t, p in published.items() if recorded.get(t, 0) != p}
    total = sum(recorded.values())
    print(f"recording, N = {n} composed (recorder in its own process), odometry 50 Hz, {s['sim_time_s']:.1f} s simulated: "
          f"{len(published) - len(lost)} "
          f"of {len(published)} odometry topics recorded completely ({sum(published.values())} published, "
          f"{sum(recorded.get(t, 0) for t in published)} recorded); {total} messages on {len(recorded)} topics in the bag; "
          f"ticks on time {100 * s['ticks_on_time_fraction']:.1f} %" + (f'; missing {lost}' if lost else ''))
    return {'summary': s, 'published_odom': published, 'recorded': recorded, 'odom_lost': lost}


entry = main.entry

if __name__ == '__main__':
    entry()
