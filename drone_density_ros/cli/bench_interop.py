"""``bench_graph --only interop``: the standalone coordinator against independent setpoint drones (prints numbers).

Each run brings up, in a fresh DDS domain (localhost discovery), the outsider's drone simulator
``examples/setpoint_drones.py`` (it imports nothing of this package: plain autopilots that apply
the latest ``cmd_accel`` on receipt after a random delay, brake when commands stop, publish world-
frame odometry on the wall clock) and then the coordinator exactly as a user starts it::

    ros2 run drone_density_ros coordinator --ros-args -p scenario:=FILE -p use_sim_time:=false

and waits until every drone has arrived (the simulator exits ``--after-arrival-s`` later) or until
``--time-limit-s`` after the first command the simulator received. Both are stopped (SIGINT, SIGKILL
after 10 s), the simulator first. The safety numbers are the simulator's own: the minimum over its
1 kHz physics steps of ``||p_i - p_j|| - (r_i + r_j)``. Beside them: the coordinator's
``/coordinator/stats`` (ticks published / withheld, fallbacks, unverified ticks), its WARN/ERROR
``coordinator*`` statuses on ``/diagnostics`` and WARN/ERROR lines of its log.

``--busy B`` starts B busy-loop processes for the whole benchmark (killed at the end), to see the
timing margins under load. The machine is shared: compare numbers only with runs on the same machine
(the ``uptime`` load is printed). Exit status 1 when some run overlapped (margin < -1e-6 m) or
produced no simulator report.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

from ..core.config_checks import ConfigError
from ..nodes.background import BackgroundNode
from .common import EXIT_STATUS_HELP, OneLineParser, cli_main, dump_json

REPO = Path(__file__).resolve().parents[2]
SIMULATOR = REPO / 'examples' / 'setpoint_drones.py'
"""The outsider's simulator (in the source tree; ``--simulator`` for another copy)."""

DEFAULT_SCENARIOS = ('config/paper_cube5_n4.yaml', 'config/default.yaml')
VIOLATION_M = -1e-6
"""A margin below this [m] is an overlap."""
STOP_TIMEOUT_S = 10.0
LOG_ALERT = re.compile(r'\[(WARN|ERROR|FATAL)\]')


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``bench_graph --only interop``."""
    p = OneLineParser(prog='bench_graph --only interop', description=__doc__.split('\n\n')[0].replace('``', ''),
                      epilog=EXIT_STATUS_HELP)
    p.add_argument('--scenarios', nargs='+', default=list(DEFAULT_SCENARIOS), metavar='FILE',
                   help='scenario files (default: %(default)s)')
    p.add_argument('--runs', type=int, default=10, help='runs per scenario, seeds 0..K-1 (default 10)')
    p.add_argument('--busy', type=int, default=0, help='busy-loop processes to start for the benchmark (default 0)')
    p.add_argument('--delay-min', type=float, default=0.0, help="simulator's least applied delay [s] (default 0)")
    p.add_argument('--delay-max', type=float, default=0.05, help="simulator's largest applied delay [s] (default 0.05)")
    p.add_argument('--odom-hz', type=float, default=20.0, help="simulator's odometry rate [Hz] (default 20)")
    p.add_argument('--odom-latency-s', type=float, default=0.0, help="simulator's odometry latency [s] (default 0)")
    p.add_argument('--time-limit-s', type=float, default=60.0,
                   help='wall seconds after the first command before a run is stopped (default 60)')
    p.add_argument('--startup-timeout-s', type=float, default=60.0,
                   help='a run without any command this long after the coordinator started is stopped (default 60)')
    p.add_argument('--after-arrival-s', type=float, default=2.0,
                   help='keep measuring this long after every drone has arrived (default 2)')
    p.add_argument('--coordinator-param', action='append', default=[], metavar='KEY:=VALUE',
                   help='a parameter for the coordinator (-p KEY:=VALUE), repeatable')
    p.add_argument('--simulator', default=str(SIMULATOR), metavar='FILE', help='the drone simulator script')
    p.add_argument('--out', metavar='DIR', help='logs and reports here (default: a new temporary folder)')
    p.add_argument('--json', metavar='FILE', help='write every run and the summaries to FILE')
    p.add_argument('--quick', action='store_true', help='one run per scenario, 40 s time limit')
    return p


# -- set-up ----------------------------------------------------------------------------------------
def _scenario_path(name: str) -> Path:
    for candidate in (Path(name), REPO / name):
        if candidate.is_file():
            return candidate.resolve()
    try:
        from ament_index_python.packages import get_package_share_directory
        candidate = Path(get_package_share_directory('drone_density_ros')) / name
        if candidate.is_file():
            return candidate.resolve()
    except (ImportError, LookupError):         # no ament index, or the package not in it: the plain error below
        pass
    raise ConfigError('--scenarios', f'{name}: no such file')


def fleet_json(scenario_path: Path, out: Path) -> tuple[Path, str]:
    """Write the simulator's ``--scenario-json`` for a scenario YAML; returns (path, scenario name)."""
    from ..core.scenario import load_scenario

    sc = load_scenario(scenario_path)
    data = {'radii': sc.radii.tolist(), 'starts': sc.starts.tolist(), 'goals': sc.goals.tolist(),
            'v_max': sc.v_max, 'u_max': sc.u_max, 'goal_tolerance_m': sc.run.goal_tolerance_m,
            'rest_speed_mps': sc.run.rest_speed_mps}
    path = out / f'{scenario_path.stem}_fleet.json'
    path.write_text(json.dumps(data, indent=2) + '\n')
    return path, sc.name


def _domain_in_use(domain: int) -> bool:
    """Whether some DDS participant holds one of the domain's first unicast discovery ports (RTPS port mapping:
    7410 + 250 d + 2 k for participant k); a port bound by another process cannot be bound again.
    """
    for k in range(8):
        port = 7410 + 250 * domain + 2 * k
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(('127.0.0.1', port))
            except OSError:
                return True
    return False


def pick_domain(index: int, taken: set[int]) -> int:
    """A ROS_DOMAIN_ID in 100..232 not in ``taken`` and without participants: from 100 + pid % 50 + index on."""
    start = os.getpid() % 50 + index
    for off in range(133):
        d = 100 + (start + off) % 133
        if d not in taken and not _domain_in_use(d):
            return d
    raise RuntimeError('no free ROS_DOMAIN_ID in 100..232')


def _coordinator_params(items: list[str]) -> list[str]:
    out = []
    for item in items:
        key, sep, value = item.partition(':=')
        if not sep or not key:
            raise ConfigError('--coordinator-param', f'{item!r}: must be KEY:=VALUE')
        if key in ('scenario', 'use_sim_time'):
            raise ConfigError('--coordinator-param', f'{key}: set by the benchmark')
        out += ['-p', f'{key}:={value}']
    return out


class Listener:
    """The benchmark's rclpy node in the run's domain: ``/coordinator/stats`` and coordinator ``/diagnostics``."""

    KEEP = ('tick', 't', 'status', 'fallback', 'verified', 'published', 'late_ticks', 'solve_time_ms', 'fallbacks_total',
            'deadline_skips', 'infeasible_streak', 'stale', 'command_lead_s', 'overloaded')

    def __init__(self, domain: int):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        history = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        self.stats: list[dict] = []
        self.bad_stats = 0
        self.alerts: list[dict] = []
        self.lock = threading.Lock()
        self.spinner = BackgroundNode('bench_interop_listener', domain_id=domain)
        self.node = self.spinner.node
        self.node.create_subscription(String, '/coordinator/stats', self._on_stats, history)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, deep)

    def _on_stats(self, msg) -> None:
        try:
            s = json.loads(msg.data)
        except ValueError:
            self.bad_stats += 1
            return
        with self.lock:
            self.stats.append({k: s.get(k) for k in self.KEEP})

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, 'little')
            if st.name.startswith('coordinator') and level in (1, 2):
                with self.lock:
                    self.alerts.append({'name': st.name, 'level': 'WARN' if level == 1 else 'ERROR',
                                        'message': st.message[:300]})

    def close(self) -> None:
        """Stop spinning, destroy the node, shut the context down."""
        self.spinner.close()


def _stop(proc: subprocess.Popen) -> int:
    """SIGINT to the process group (started with a new session), SIGKILL after STOP_TIMEOUT_S; the return code."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    return proc.returncode


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


# -- one run ---------------------------------------------------------------------------------------
def run_once(scenario: Path, fleet: Path, index: int, out: Path, *, domain: int, delay_min: float = 0.0,
             delay_max: float = 0.05, time_limit_s: float = 60.0, startup_timeout_s: float = 60.0,
             after_arrival_s: float = 2.0, odom_hz: float = 20.0, odom_latency_s: float = 0.0,
             coordinator_params: list[str] = (), simulator: str = str(SIMULATOR), listen: bool = True) -> dict:
    """One run of the simulator (seed ``index``) and the coordinator in ``domain``; everything measured.

    ``coordinator_params`` are ``-p KEY:=VALUE`` arguments. The logs and the simulator's report go to ``out``.
    """
    tag = f'{scenario.stem}_run{index}'
    report_path, sim_log, coord_log = out / f'{tag}_report.json', out / f'{tag}_sim.log', out / f'{tag}_coordinator.log'
    report_path.unlink(missing_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               RCUTILS_COLORIZED_OUTPUT='0')
    listener = Listener(domain) if listen else None
    sim = coord = None
    why = None
    t_first = None
    t0 = time.monotonic()
    try:
        with open(sim_log, 'w') as fp:
            sim = subprocess.Popen([sys.executable, simulator, '--scenario-json', str(fleet), '--report', str(report_path),
                                    '--seed', str(index), '--delay-min', repr(delay_min), '--delay-max', repr(delay_max),
                                    '--odom-hz', repr(odom_hz), '--odom-latency-s', repr(odom_latency_s),
                                    '--exit-on-arrival-s', repr(after_arrival_s),
                                    '--duration-s', repr(30.0 + startup_timeout_s + time_limit_s + after_arrival_s)],
                                   stdout=fp, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        while 'running' not in _read(sim_log):
            if sim.poll() is not None or time.monotonic() - t0 > 60.0:
                why = 'simulator did not start'
                break
            time.sleep(0.1)
        if why is None:
            with open(coord_log, 'w') as fp:
                coord = subprocess.Popen(['ros2', 'run', 'drone_density_ros', 'coordinator', '--ros-args',
                                          '-p', f'scenario:={scenario}', '-p', 'use_sim_time:=false',
                                          *coordinator_params], stdout=fp, stderr=subprocess.STDOUT, env=env,
                                         start_new_session=True)
            t_coord = time.monotonic()
            while why is None:
                time.sleep(0.2)
                now = time.monotonic()
                if t_first is None and 'first command' in _read(sim_log):
                    t_first = now
                if sim.poll() is not None:
                    why = 'arrival' if 'arrived' in _read(sim_log) else f'simulator exited ({sim.returncode})'
                elif coord.poll() is not None:
                    why = f'coordinator exited ({coord.returncode})'
                elif t_first is None and now - t_coord > startup_timeout_s:
                    why = 'no command'
                elif t_first is not None and now - t_first > time_limit_s:
                    why = 'time limit'
    finally:
        sim_rc = _stop(sim) if sim is not None else None          # the simulator first: it measures to the end
        coord_rc = _stop(coord) if coord is not None else None
        if listener is not None:
            time.sleep(0.2)
            listener.close()
    report = json.loads(report_path.read_text()) if report_path.is_file() else None
    text = _read(coord_log)
    alerts_log = [line.strip()[:300] for line in text.splitlines() if LOG_ALERT.search(line)]
    stats = listener.stats if listener is not None else []
    alerts = listener.alerts if listener is not None else []
    published = sum(1 for s in stats if s.get('published', True))
    return {
        'scenario': str(scenario), 'run': index, 'domain': domain, 'stop': why,
        'reached': bool(report and report['reached']),
        'arrival_s': report and report['arrival_after_first_command_s'],
        'min_margin_m': report and report['min_margin_m'],
        'worst_pair': report and report['worst_pair'],
        't_worst_s': (report['t_worst_s'] - report['first_command_s'])
        if report and report['t_worst_s'] is not None and report['first_command_s'] is not None else None,
        'report': report, 'simulator_returncode': sim_rc, 'coordinator_returncode': coord_rc,
        'ticks': {'total': len(stats), 'published': published, 'withheld': len(stats) - published,
                  'unverified': sum(1 for s in stats if s.get('verified') is False),
                  'fallback': sum(1 for s in stats if s.get('fallback')),
                  'late_ticks': max((s.get('late_ticks') or 0 for s in stats), default=0),
                  'status': dict(Counter(str(s.get('status')) for s in stats)),
                  'solve_ms_max': max((s.get('solve_time_ms') or 0.0 for s in stats), default=None),
                  'command_lead_s': stats[-1].get('command_lead_s') if stats else None,
                  'overloaded': sum(1 for s in stats if s.get('overloaded'))},
        'diagnostics_alerts': {'count': len(alerts), 'by': dict(Counter(f"{a['name']} {a['level']}" for a in alerts)),
                               'first': alerts[:5]},
        'log_alerts': {'count': len(alerts_log), 'first': alerts_log[:10]},
        'logs': {'simulator': str(sim_log), 'coordinator': str(coord_log), 'report': str(report_path)},
        'wall_s': time.monotonic() - t0,
    }


def run_line(r: dict) -> str:
    """One line per run."""
    rep = r['report'] or {}
    tot = rep.get('totals', {})
    m = r['min_margin_m']
    margin = 'n/a' if m is None else (f'{m:+.4f} m' + (f" (pair {r['worst_pair'][0]}-{r['worst_pair'][1]} at "
                                                       f"{r['t_worst_s']:.2f} s)" if r['worst_pair'] and r['t_worst_s']
                                                       is not None else ''))
    arrival = f" at {r['arrival_s']:.2f} s" if r['arrival_s'] is not None else ''
    t = r['ticks']
    return (f"interop {Path(r['scenario']).stem} run {r['run']}: reached {'yes' if r['reached'] else 'no'}{arrival}, "
            f"min margin {margin}, ticks published {t['published']}/{t['total']}, {t['withheld']} withheld, "
            f"{t['unverified']} unverified, {t['fallback']} fallbacks; coordinator warnings {r['log_alerts']['count']} "
            f"(log) {r['diagnostics_alerts']['count']} (diagnostics); drone failsafes {tot.get('failsafe_activations', 'n/a')}, "
            f"accel clamps {tot.get('accel_clamps', 'n/a')}; said overloaded in {t['overloaded']} ticks; stop: {r['stop']}")


def summarise(runs: list[dict]) -> dict:
    """Per-scenario summary of ``runs``."""
    margins = [r['min_margin_m'] for r in runs if r['min_margin_m'] is not None]
    arrivals = sorted(r['arrival_s'] for r in runs if r['arrival_s'] is not None)
    return {'runs': len(runs), 'reached': sum(r['reached'] for r in runs),
            'min_margin_m': min(margins) if margins else None,
            'violations': sum(1 for m in margins if m < VIOLATION_M),
            'no_report': sum(1 for r in runs if r['report'] is None),
            'arrival_s_median': arrivals[len(arrivals) // 2] if arrivals else None,
            'log_alerts': sum(r['log_alerts']['count'] for r in runs),
            'diagnostics_alerts': sum(r['diagnostics_alerts']['count'] for r in runs),
            'withheld_ticks': sum(r['ticks']['withheld'] for r in runs),
            'runs_overloaded': sum(1 for r in runs if r['ticks']['overloaded'])}


def _load() -> str:
    try:
        return subprocess.run(['uptime'], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return 'load average: ' + ', '.join(f'{x:.2f}' for x in os.getloadavg())


@cli_main
def main(argv) -> int:
    """Run ``bench_graph --only interop`` with ``argv``; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.quick:
        args.runs, args.time_limit_s = 1, min(args.time_limit_s, 40.0)
    if args.runs < 1 or args.busy < 0:
        raise ConfigError('--runs/--busy', f'need --runs >= 1 and --busy >= 0, got {args.runs}, {args.busy}')
    for name in ('delay_min', 'delay_max', 'odom_latency_s', 'time_limit_s', 'startup_timeout_s', 'after_arrival_s'):
        x = getattr(args, name)
        if not (math.isfinite(x) and x >= 0):
            raise ConfigError(f'--{name.replace("_", "-")}', f'must be a finite number >= 0, got {x}')
    if args.delay_min > args.delay_max:
        raise ConfigError('--delay-min', f'{args.delay_min} > --delay-max {args.delay_max}')
    if not Path(args.simulator).is_file():
        raise ConfigError('--simulator', f'{args.simulator}: no such file')
    params = _coordinator_params(args.coordinator_param)
    scenarios = [_scenario_path(s) for s in args.scenarios]
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='bench_interop_'))
    out.mkdir(parents=True, exist_ok=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'      # this process's listener too
    fleets = [fleet_json(s, out) for s in scenarios]
    print(f'interop: {len(scenarios)} scenarios x {args.runs} runs, delay [{args.delay_min:g}, {args.delay_max:g}] s, '
          f'time limit {args.time_limit_s:g} s, {args.busy} busy processes; logs in {out}; {_load()}', flush=True)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(args.busy)]
    runs: list[dict] = []
    try:
        taken: set[int] = set()
        for scenario, (fleet, _name) in zip(scenarios, fleets):
            for k in range(args.runs):
                domain = pick_domain(len(runs), taken)
                taken.add(domain)
                r = run_once(scenario, fleet, k, out, domain=domain, delay_min=args.delay_min, delay_max=args.delay_max,
                             time_limit_s=args.time_limit_s, startup_timeout_s=args.startup_timeout_s,
                             after_arrival_s=args.after_arrival_s, odom_hz=args.odom_hz,
                             odom_latency_s=args.odom_latency_s, coordinator_params=params, simulator=args.simulator)
                runs.append(r)
                print(run_line(r), flush=True)
    finally:
        for p in busy:
            p.kill()
        for p in busy:
            p.wait()
    summaries = {}
    for scenario, (_fleet, name) in zip(scenarios, fleets):
        s = summarise([r for r in runs if r['scenario'] == str(scenario)])
        summaries[str(scenario)] = s
        m, arrival = s['min_margin_m'], s['arrival_s_median']
        print(f"interop {scenario.stem} ({name}): reached {s['reached']}/{s['runs']}, min of min margins "
              + ('n/a' if m is None else f'{m:+.4f} m')
              + f", {s['violations']} runs with margin < {VIOLATION_M:g} m, median arrival "
              + ('n/a' if arrival is None else f'{arrival:.2f} s')
              + f", {s['withheld_ticks']} ticks withheld, coordinator warnings {s['log_alerts']} (log) "
                f"{s['diagnostics_alerts']} (diagnostics), said overloaded in {s['runs_overloaded']} runs"
              + (f", {s['no_report']} runs without a report" if s['no_report'] else ''), flush=True)
    load = _load()
    print(f'interop: {load}', flush=True)
    if args.json:
        with open(args.json, 'w') as fp:
            dump_json({'args': vars(args), 'load': load, 'summaries': summaries, 'runs': runs}, fp)
    bad = any(s['violations'] or s['no_report'] for s in summaries.values())
    return 1 if bad else 0


entry = main.entry

if __name__ == '__main__':
    entry()
