"""``swarm SCENARIO.yaml``: bring up the whole graph, run it until the outcome is decided, summarise.

Starts one ``drone_sim`` per drone, the ``coordinator``, the ``monitor``, the ``sim_clock``
and (with recording on) the ``recorder``: by default each node in its own process (real
DDS between them), with ``--composed`` all in this process on one executor (for large N;
DDS discovery degrades past about 100 participants on one host) except the recorder, which
keeps a process of its own so that it does not compete with the controller for the executor. It stops on its own when
the monitor decides the outcome (reached, deadlock, infeasible, time limit), shuts every
node down cleanly and prints a summary; ``--out DIR`` puts the bag (when recording),
``summary.json`` (the keys of ``simulate --json`` plus ``ticks_on_time_fraction``),
``trajectory.npz`` and the node logs there. A malformed scenario stops the bring-up
before any node starts.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..core.engine import RunResult
from ..core.safety import min_separation, violations
from ..core.scenario import SOLVERS, load_scenario
from ..core.validation import ConfigError

CLOCK_MODES = ('lockstep', 'realtime')


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``swarm``."""
    p = argparse.ArgumentParser(prog='swarm', description=__doc__.split('\n\n')[0].replace('``', ''),
                                epilog='Example: swarm config/default.yaml --clock lockstep --out runs/default')
    p.add_argument('scenario', help='scenario YAML file')
    p.add_argument('--composed', action='store_true', help='all nodes in this process on one executor')
    p.add_argument('--clock', choices=CLOCK_MODES, default='lockstep', help='sim_clock mode (default lockstep)')
    p.add_argument('--rate', type=float, default=1.0, help='real-time factor for --clock realtime (default 1.0)')
    rec = p.add_mutually_exclusive_group()
    rec.add_argument('--record', dest='record', action='store_true', default=True, help='record an MCAP bag (default)')
    rec.add_argument('--no-record', dest='record', action='store_false', help='do not record')
    p.add_argument('--out', metavar='DIR', help='output folder: bag/, summary.json, trajectory.npz, logs/ '
                   '(default runs/<scenario>_<date-time>)')
    p.add_argument('--solver', choices=SOLVERS, help="override the scenario's MPC back-end")
    p.add_argument('--time-limit', type=float, help='override run.time_limit_s [s of simulated time]')
    p.add_argument('--odom-rate', type=float, help='odometry rate [Hz] in realtime mode (physics step 1/rate)')
    p.add_argument('--startup-timeout', type=float, default=90.0, help='wall seconds to wait for the first tick')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    return p


START_TOPIC = '/swarm/start'
"""The bring-up's go for the clock (std_msgs/Empty, latched), once its supervisor is matched to every publisher."""


def node_specs(scenario_path: str, sc, args) -> list[dict]:
    """(executable, name, namespace, parameters) of every node of the graph."""
    lock = args.clock == 'lockstep'
    physics_dt = sc.dt if (lock or not args.odom_rate) else 1.0 / args.odom_rate
    common = {'scenario': scenario_path, 'use_sim_time': True}
    specs = [{'exe': 'drone_sim', 'name': 'drone_sim', 'ns': f'/drone_{i}',
              'params': {**common, 'drone_id': i, 'lockstep': lock, 'physics_dt': physics_dt, 'control_dt': sc.dt}}
             for i in range(sc.n)]
    extra = {}
    if args.solver:
        extra['solver'] = args.solver
    specs.append({'exe': 'coordinator', 'name': 'coordinator', 'ns': '/', 'params': {**common, **extra, 'lockstep': lock}})
    specs.append({'exe': 'monitor', 'name': 'monitor', 'ns': '/', 'params': {**common, **extra, 'lockstep': lock}})
    # Start the clock only when every node listens (the monitor, this supervisor, the recorder when recording),
    # so that the first tick is seen and recorded like every other.
    rec = int(bool(getattr(args, 'record', False)))
    waits = [f'/coordinator/stats:{2 + rec}', f'/monitor/summary:{1 + rec}', f'/monitor/outcome:{1 + rec}']
    odom_listeners = 3 + int(lock) + rec      # coordinator, monitor, supervisor (+ sim_clock in lock-step, recorder)
    waits += [f'/drone_{i}/odom:{odom_listeners}' for i in range(sc.n)] + [f'/drone_{i}/cmd_accel:{1 + rec}' for i in range(sc.n)]
    waits += [f'/drone_{i}/cmd_plan:{1 + rec}' for i in range(sc.n)]
    if rec:
        from .monitor import FLOAT_TOPICS
        waits += ['/monitor/markers:1', '/tf:1', '/coordinator/solve_time_ms:1', '/coordinator/status:1']
        waits += [f'/drone_{i}/plan:1' for i in range(sc.n)] + [f'/monitor/{k}:1' for k in FLOAT_TOPICS]
    specs.append({'exe': 'sim_clock', 'name': 'sim_clock', 'ns': '/',
                  'params': {'scenario': scenario_path, 'use_sim_time': False, 'mode': args.clock, 'rate': args.rate,
                             'wait_for_subscribers': waits,
                             # /clock twice per physics step of ROS time: every node wakes for each clock message,
                             # so a faster clock only burns the CPU the controller needs
                             'publish_period_s': max(1e-4, min(1.0, physics_dt / (2.0 * args.rate)))}})
    return specs


def _param_arg(k, v) -> str:
    if isinstance(v, bool):
        return f'{k}:={"true" if v else "false"}'
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], str):
        return f'{k}:=[{",".join(repr(x) for x in v)}]'
    if isinstance(v, (list, tuple)):
        return f'{k}:=[{",".join(repr(float(x)) for x in v)}]'
    return f'{k}:={v}'


class ProcessGraph:
    """Each node in its own process (the installed executables, real DDS between them)."""

    def __init__(self, specs, log_dir: Path):
        from ament_index_python.packages import get_package_prefix

        self.lib = Path(get_package_prefix('drone_density_ros')) / 'lib' / 'drone_density_ros'
        self.procs = {}
        self.logs = []
        for s in specs:
            label = s['ns'].strip('/') + ('/' if s['ns'] != '/' else '') + s['name']
            cmd = [str(self.lib / s['exe']), '--ros-args', '-r', f"__node:={s['name']}", '-r', f"__ns:={s['ns']}"]
            for k, v in s['params'].items():
                cmd += ['-p', _param_arg(k, v)]
            log = open(log_dir / (label.replace('/', '_') + '.log'), 'w')
            self.logs.append(log)
            self.procs[label] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def dead(self) -> dict:
        """Processes that exited, with their return codes."""
        return {k: p.returncode for k, p in self.procs.items() if p.poll() is not None}

    def stop(self, grace_s: float = 8.0) -> dict:
        """Stop every process: the publishers first, the recorder last (after a moment to drain), each by
        SIGINT, then SIGTERM and SIGKILL if it does not stop; returns the exit codes.
        """
        first = {k: p for k, p in self.procs.items() if not k.endswith('recorder')}
        last = {k: p for k, p in self.procs.items() if k.endswith('recorder')}
        for group in (first, last):
            if group is last and last:
                time.sleep(0.5)
            for p in group.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            deadline = time.monotonic() + grace_s
            for sig in (signal.SIGTERM, signal.SIGKILL):
                for p in group.values():
                    try:
                        p.wait(timeout=max(0.0, deadline - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.send_signal(sig)
                deadline = time.monotonic() + 3.0
        for log in self.logs:
            log.close()
        return {k: p.wait() for k, p in self.procs.items()}


COMPOSED_ORDER = ('coordinator', 'sim_clock', 'drone_sim', 'monitor')
"""The order the composed executor serves ready nodes in: the coordinator's tick first (it decides
whether the next commands are on time), the supervisor last."""


def ordered_executor():
    """A SingleThreadedExecutor that serves ready nodes in the order they were added.

    rclpy keeps an executor's nodes in a set, so when the coordinator's timer comes due in
    the same wake-up as 25 simulators' physics timers and their odometry, it may wait for all
    of them; in order, its tick runs first and the others after it.
    """
    from rclpy.executors import SingleThreadedExecutor

    class OrderedExecutor(SingleThreadedExecutor):
        def __init__(self):
            super().__init__()
            self._order = []

        def add_node(self, node) -> bool:
            added = super().add_node(node)
            if node not in self._order:
                self._order.append(node)
            return added

        def remove_node(self, node) -> None:
            super().remove_node(node)
            if node in self._order:
                self._order.remove(node)

        def get_nodes(self):
            with self._nodes_lock:
                return [n for n in self._order if n in self._nodes]

    return OrderedExecutor()


def _make_composed(specs, executor):
    """Instantiate every node in this process and add it to ``executor``, in :data:`COMPOSED_ORDER`.

    The simulators get no parameter and type-description services here (seven services per
    node that the one executor would poll on every wake-up; their parameters all come from the
    scenario file, which the bag records); the coordinator, monitor and clock keep theirs.
    """
    from rclpy.parameter import Parameter

    from .coordinator import Coordinator
    from .drone_sim import DroneSim
    from .monitor import Monitor
    from .sim_clock import SimClock

    classes = {'drone_sim': DroneSim, 'coordinator': Coordinator, 'monitor': Monitor, 'sim_clock': SimClock}
    nodes = []
    for s in sorted(specs, key=lambda s: COMPOSED_ORDER.index(s['exe'])):
        overrides = [Parameter(k, value=v) for k, v in s['params'].items()]
        quiet = {}
        if s['exe'] == 'drone_sim':
            overrides.append(Parameter('start_type_description_service', value=False))
            quiet = {'start_parameter_services': False}
        node = classes[s['exe']](namespace=s['ns'], parameter_overrides=overrides, **quiet)
        executor.add_node(node)
        nodes.append(node)
    return nodes


def share_clock_subscription(nodes) -> int:
    """Feed every sim-time node's clock in this process from the first one's /clock subscription.

    rclpy gives each node with ``use_sim_time`` a /clock subscription of its own, so in one
    process every clock message is taken once per node (18 takes per lock-step tick with
    N = 7). The first node's time source now sets all the clocks; put it first in the
    executor's order so the clocks are set before any other callback of that wake-up. Uses
    rclpy's ``Node._time_source`` (no public handle): a node without one keeps its own
    subscription. Returns the number of subscriptions removed.
    """
    sim = [n for n in nodes if n.get_parameter('use_sim_time').value and getattr(n, '_time_source', None) is not None]
    for n in sim[1:]:
        n._time_source.detach_node()                  # destroys its /clock subscription
        sim[0]._time_source.attach_clock(n.get_clock())
    return max(0, len(sim) - 1)


def _stop_composed(nodes, executor) -> dict:
    """Stop and destroy composed nodes.

    Returns the odometry messages each drone published, ``{'/drone_<i>/odom': count}``
    (what a complete recording must hold).
    """
    published = {}
    for n in nodes:
        counts = getattr(n, 'counts', None)
        if isinstance(counts, dict) and 'odom_published' in counts:
            published[f'{n.get_namespace().rstrip("/")}/odom'] = int(counts['odom_published'])
        close = getattr(n, 'close', None)
        if close is not None:
            close()
        executor.remove_node(n)
        n.destroy_node()
    return published


class Supervisor:
    """Collects what the summary needs and waits for the monitor's outcome (a node of its own)."""

    def __init__(self, sc):
        from rclpy.parameter import Parameter
        from std_msgs.msg import Empty, String

        from .common import HISTORY_SUB, LATCHED, GraphNode, drone_sim_counters, subscribe_odom

        self.sc = sc
        self.node = GraphNode('swarm_supervisor', parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.odom: dict[int, dict[int, np.ndarray]] = {i: {} for i in range(sc.n)}
        self.stats: list[dict] = []
        # (tick, system time [s]) of the earliest tick's statistics as published (DDS source timestamp): a late
        # match gets the first ticks from the transient-local history, so their arrival time would be too late
        self.first_tick: tuple[int, float] | None = None
        self.outcome: str | None = None
        self.outcome_summary: dict | None = None
        self.last_summary: dict | None = None
        self._counters = drone_sim_counters

        def on_odom(i, t, x):
            self.odom[i][int(round(t * 1e6))] = x

        self.needed = [subscribe_odom(self.node, i, on_odom, HISTORY_SUB) for i in range(sc.n)]
        self.needed.append(self.node.create_subscription(String, '/coordinator/stats', self._on_stats, HISTORY_SUB))
        self.needed.append(self.node.create_subscription(String, '/monitor/summary', self._on_summary, 50))
        self.needed.append(self.node.create_subscription(String, '/monitor/outcome', self._on_outcome, LATCHED))
        self.start_pub = self.node.create_publisher(Empty, START_TOPIC, LATCHED)
        self.start_msg = Empty()
        self.start_sent = False
        from diagnostic_msgs.msg import DiagnosticArray
        self.drone_counts: dict[str, dict[str, int]] = {}     # drone_<i>/sim -> its counters (late commands, ...)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_stats(self, m, info):
        try:
            st = json.loads(m.data)
        except ValueError:
            return
        self.stats.append(st)
        tick = int(st.get('tick', 0))
        if self.first_tick is None or tick < self.first_tick[0]:
            self.first_tick = (tick, info['source_timestamp'] * 1e-9)

    def send_start_when_matched(self) -> bool:
        """Give the clock its go once every subscription the summary needs is matched to a publisher
        (odometry of every drone, the coordinator's statistics, the monitor's summary and outcome);
        returns whether it has been given.
        """
        if not self.start_sent and all(sub.get_publisher_count() > 0 for sub in self.needed):
            self.start_pub.publish(self.start_msg)
            self.start_sent = True
        return self.start_sent

    def run_wall_s(self, fallback: float) -> float:
        """System time from the first tick's publication until now [s] (``fallback`` before any tick)."""
        return time.time() - self.first_tick[1] if self.first_tick is not None else fallback

    def _on_summary(self, m):
        try:
            s = json.loads(m.data)
        except ValueError:
            return
        self.last_summary = s
        if s.get('outcome', 'running') != 'running' and self.outcome_summary is None:
            self.outcome_summary = s
            self.outcome = s['outcome']

    def _on_diagnostics(self, m):
        self.drone_counts.update(self._counters(m))

    def _on_outcome(self, m):
        if m.data != 'running' and self.outcome is None:
            self.outcome = m.data

    def has_final_states(self) -> bool:
        """Whether the monitor's deciding summary and every drone's state at its time have arrived
        (the latched outcome can overtake the summary: they are separate topics).
        """
        if not self.outcome_summary:
            return False
        key = int(round(float(self.outcome_summary['t']) * 1e6))
        return all(any(k >= key - 1 for k in self.odom[i]) for i in range(self.sc.n))

    def result(self, wall_s: float, rate: float = 1.0, run_wall_s: float | None = None) -> tuple[RunResult, dict]:
        """The run as a :class:`RunResult` (same summary code as ``simulate``) plus graph extras.

        ``wall_s``: wall time of the whole bring-up until the outcome [s]; ``run_wall_s``: of the
        run itself, from the first tick to the outcome [s] (default ``wall_s``).
        """
        run_wall_s = wall_s if run_wall_s is None else run_wall_s
        sc = self.sc
        stats = sorted({s['tick']: s for s in self.stats}.values(), key=lambda s: s['tick'])
        t0 = stats[0].get('t_start', stats[0]['t']) if stats else 0.0
        t_end = self.outcome_summary['t'] if self.outcome_summary else (stats[-1]['t'] + sc.dt if stats else t0)
        stats = [s for s in stats if s['t'] < t_end - 1e-6]
        tick_times = [s['t'] for s in stats] + [t_end]
        states, exact = [], []
        for t in tick_times:
            row, key, hit = [], int(round(t * 1e6)), True
            for i in range(sc.n):
                keys = [k for k in self.odom[i] if k <= key + 1]
                # Before a drone's first odometry reached us it was at rest at its start (it waits for commands).
                row.append(self.odom[i][max(keys)] if keys else sc.initial_state[i])
                hit = hit and bool(keys) and max(keys) >= key - 1
            states.append(row)
            exact.append(hit)
        st = np.array(states, dtype=float).reshape(-1, sc.n, 6)
        # Separation only where every drone's state of that very tick arrived (an overloaded supervisor misses
        # some; pairing states of different times would invent violations); NaN elsewhere.
        nan = (float('nan'), float('nan'))
        seps = [min_separation(s[:, :3], sc.radii) if ok else nan for s, ok in zip(st, exact)]
        viol = [(k, a, b, d) for k, (s, ok) in enumerate(zip(st, exact)) if ok for a, b, d in violations(s[:, :3], sc.radii)]
        res = RunResult(
            scenario=sc, outcome=self.outcome or 'unknown', times=np.array(tick_times) - t0, states=st,
            inputs=np.array([s['u0'] for s in stats], dtype=float).reshape(-1, sc.n, 3),
            step_s=np.array([s['solve_time_ms'] / 1000.0 for s in stats]), statuses=[s['status'] for s in stats],
            fallbacks=[s['fallback'] or '' for s in stats], iterations=np.array([s['iterations'] for s in stats]),
            pairs_kept=np.array([s['pairs_kept'] for s in stats]),
            min_separation_m=np.array([s[0] for s in seps]), min_margin_m=np.array([s[1] for s in seps]),
            goal_distance_m=np.linalg.norm(st[:, :, :3] - sc.goals, axis=-1), violations=viol,
            clamps={'accel': 0, 'speed': 0}, wall_time_s=wall_s)
        gaps = np.diff(tick_times[:-1]) if len(stats) > 1 else np.zeros(0)
        # On time: the tick took its slot (no period skipped before it), solved within a period of wall time, and
        # its commands went out (a tick finished too late for its effective time is withheld: not on time).
        on_time = sum(1 for k, s in enumerate(stats) if s['solve_time_ms'] <= sc.dt * 1000.0 / rate
                      and (k == 0 or gaps[k - 1] <= 1.5 * sc.dt) and s.get('published', True))
        expected = max(1, int(round((tick_times[-2] - t0) / sc.dt)) + 1) if len(stats) else 1
        span = tick_times[-1] - t0
        rates = [sum(1 for k in self.odom[i] if t0 * 1e6 - 1 <= k <= t_end * 1e6 + 1) / span for i in range(sc.n)] \
            if span > 0 else [0.0]
        extra = {'ticks_on_time_fraction': on_time / expected, 'ticks': len(stats),
                 'odom_rate_hz_median': float(np.median(rates)), 'odom_rate_hz_min': float(np.min(rates)),
                 # throughput of the running graph (start-up, i.e. process launch and discovery, is reported apart)
                 'sim_seconds_per_wall_second': span / run_wall_s if run_wall_s > 0 else 0.0,
                 'run_wall_s': run_wall_s, 'startup_wall_s': wall_s - run_wall_s,
                 'stale_drones': sorted({i for s in stats for i in s.get('stale', [])}),
                 'late_ticks': int(stats[-1].get('late_ticks', 0)) if stats else 0,
                 # real time: nominal plans not certified because the braking QP would have made the tick late
                 'deadline_skips': int(stats[-1].get('deadline_skips', 0)) if stats else 0,
                 'tick_states_complete_fraction': float(np.mean(exact)) if exact else 0.0,
                 # commands that reached a drone after they were due (real time): that drone then followed an older
                 # certified plan than the others, which is not certified together (last reports, 1 Hz)
                 'late_commands': int(sum(c.get('late_commands', 0) for c in self.drone_counts.values()))}
        if self.last_summary:
            extra['bounds_live'] = {k: self.last_summary.get(k) for k in (
                'packing_ratio', 'packing_finite_ratio', 'dyn_jam_ratio', 'dyn_jam_def2_ratio', 'coverage_2r',
                'coverage_rho_dyn', 'conflict_max_degree', 'kappa', 'cut_demand', 'violations')}
        return res, extra


def run_swarm(args) -> int:
    """Bring up, run and summarise (see the module docstring)."""
    import rclpy

    from ..cli.common import dump_json
    from ..cli.simulate import format_summary

    scenario_path = str(Path(args.scenario).resolve())
    sc = load_scenario(scenario_path)              # a bad file stops us here, before any node starts
    if args.time_limit is not None:
        if not args.time_limit > 0:
            raise ConfigError('--time-limit', f'must be positive, got {args.time_limit}')
        patched = sc.to_dict()
        patched['run']['time_limit_s'] = args.time_limit
        tmp = tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False)
        import yaml
        yaml.safe_dump(patched, tmp)
        tmp.close()
        scenario_path = tmp.name
        sc = load_scenario(scenario_path)
    if not args.rate > 0:
        raise ConfigError('--rate', f'must be positive, got {args.rate}')
    out = Path(args.out) if args.out else Path('runs') / f"{sc.name}_{time.strftime('%Y%m%d-%H%M%S')}"
    if args.record and (out / 'bag').exists() and any((out / 'bag').iterdir()):
        raise ConfigError('--out', f'{out / "bag"} already holds a bag; choose another output folder')
    try:
        (out / 'logs').mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError('--out', f'cannot create {out}: {exc.strerror or exc}') from None
    specs = node_specs(scenario_path, sc, args)
    for spec in specs:
        if spec['exe'] == 'sim_clock':              # and wait for the supervisor's go (Supervisor.send_start_when_matched)
            spec['params']['start_topic'] = START_TOPIC
    if args.record:
        specs.append({'exe': 'recorder', 'name': 'recorder', 'ns': '/',
                      'params': {'use_sim_time': True, 'output_dir': str(out.resolve()), 'bag_name': 'bag',
                                 'scenario': scenario_path}})
    rclpy.init(args=['swarm'])
    executor = ordered_executor()
    sup = Supervisor(sc)
    graph, nodes = None, []
    t_start = time.monotonic()
    error = None
    try:
        if args.composed:
            # The recorder gets a process of its own even then: its takes and disk writes would otherwise compete
            # with the controller and the simulators for the one executor (and lose messages at 50 Hz x N = 25).
            nodes = _make_composed([s for s in specs if s['exe'] != 'recorder'], executor)
            recorder = [s for s in specs if s['exe'] == 'recorder']
            graph = ProcessGraph(recorder, out / 'logs') if recorder else None
        else:
            graph = ProcessGraph(specs, out / 'logs')
        executor.add_node(sup.node)                 # served last
        if args.composed:
            share_clock_subscription(nodes + [sup.node])
        wall_guard = t_start + args.startup_timeout
        while sup.outcome is None:
            executor.spin_once(timeout_sec=0.05)
            sup.send_start_when_matched()
            if not sup.stats and time.monotonic() > wall_guard:
                error = f'no coordinator tick within {args.startup_timeout:g} s of wall time (see {out / "logs"})'
                break
            if graph is not None:
                dead = {k: c for k, c in graph.dead().items() if not k.startswith('drone_')}
                if dead:
                    error = f'node process(es) exited: {dead} (see {out / "logs"})'
                    break
        wall = time.monotonic() - t_start
        run_wall = sup.run_wall_s(wall)
        drain_until = time.monotonic() + 2.0       # let the last messages of the deciding tick arrive
        while not sup.has_final_states() and time.monotonic() < drain_until:
            executor.spin_once(timeout_sec=0.01)
    except KeyboardInterrupt:
        error = 'interrupted'
        wall = time.monotonic() - t_start
        run_wall = sup.run_wall_s(wall)
    finally:
        published = _stop_composed(nodes, executor)     # composed publishers first, then the processes (recorder last)
        codes = graph.stop() if graph is not None else {}
    result, extra = sup.result(wall, args.rate if args.clock == 'realtime' else 1.0, run_wall)
    sup.node.destroy_node()
    rclpy.try_shutdown()
    summary = result.summary()
    summary.update(extra, clock=args.clock, composed=bool(args.composed), rate=args.rate,
                   bag=str(out / 'bag') if args.record else None, exit_codes=codes, error=error)
    if published:
        summary['odom_published'] = published
    (out / 'summary.json').write_text(dump_json(summary) + '\n')
    result.save_npz(out / 'trajectory.npz')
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
        return 1
    return 0


def main(argv=None) -> int:
    """Entry point of ``swarm``."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    try:
        return run_swarm(args)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2


def entry():
    """Console-script entry."""
    os.environ.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    raise SystemExit(main())
