"""The bring-up's supervisor: collects what the run's summary needs and rebuilds the run as a ``RunResult``.

A node of its own (``swarm_supervisor``, in the bring-up's process) that subscribes every drone's
odometry with its start-up history, the coordinator's statistics, the monitor's summary (with the
goals in force, which the run's goal distances are measured by) and outcome, and the drones'
diagnostics (their clamp and command counts, which the summary reports); it gives the clock its
go on :data:`.graph.START_TOPIC` once all of them are matched. :meth:`Supervisor.result` turns what arrived into the same
:class:`..core.engine.RunResult` as the headless engine's (``simulate``), plus the graph's extras.
Stamps are integer nanoseconds of ROS time, and states are matched to ticks by equal stamps exactly
(the odometry's, the statistics' and the summaries' ``t_ns``).
"""

from __future__ import annotations

import json
import time

import numpy as np

from ..core.engine import RunResult
from ..core.metrics import closed_loop_margins
from ..core.safety import min_separation
from ..core.timing import s_to_ns
from .graph import START_TOPIC

__all__ = ['Supervisor']


MONITOR_SILENT_TICKS = 20
"""Coordinator ticks that must pass without a monitor summary before :meth:`Supervisor.monitor_silent` says so."""


class Supervisor:
    """Collects what the summary needs and waits for the monitor's outcome (a node of its own)."""

    def __init__(self, sc):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter import Parameter
        from std_msgs.msg import Empty, String

        from .common import (HISTORY_SUB, LATCHED, OUTCOME_TOPIC, STATS_TOPIC, SUMMARY_TOPIC, GraphNode, drone_sim_counters,
                             drone_sim_statuses, report_ns, state_topic, subscribe_odom)

        self.sc = sc
        self.node = GraphNode('swarm_supervisor', parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.odom: dict[int, dict[int, np.ndarray]] = {i: {} for i in range(sc.n)}   # stamp [ns] -> state, per drone
        self.stats: list[dict] = []
        # (tick, system time [s]) of the earliest tick's statistics as published (DDS source timestamp): a late
        # match gets the first ticks from the transient-local history, so their arrival time would be too late
        self.first_tick: tuple[int, float] | None = None
        self.outcome: str | None = None
        self.outcome_summary: dict | None = None
        self.last_summary: dict | None = None
        self.summaries = 0                                  # monitor summaries received
        self._monitor_heard: tuple[int, int, float] | None = None   # (summaries, ticks seen, wall time [s]) at the last change
        self.goal_changes: list[tuple[int, list]] = []      # (ROS time [ns], goals in force) as the monitor reports them
        self._counters = drone_sim_counters
        self._report_ns = report_ns

        def on_odom(i, t_ns, x):
            self.odom[i][t_ns] = x

        self.needed = [subscribe_odom(self.node, i, on_odom, HISTORY_SUB, topic=state_topic(i, sc)) for i in range(sc.n)]
        self.needed.append(self.node.create_subscription(String, STATS_TOPIC, self._on_stats, HISTORY_SUB))
        self.needed.append(self.node.create_subscription(String, SUMMARY_TOPIC, self._on_summary, 50))
        self.needed.append(self.node.create_subscription(String, OUTCOME_TOPIC, self._on_outcome, LATCHED))
        self.start_pub = self.node.create_publisher(Empty, START_TOPIC, LATCHED)
        self.start_msg = Empty()
        self.start_sent = False
        self.drone_counts: dict[str, dict[str, int]] = {}     # drone_<i>/sim -> its counters (late commands, ...)
        self.foreign_reasons: dict[str, str] = {}             # drone_<i>/sim -> why its last foreign command was dropped
        self._statuses = drone_sim_statuses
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

    def monitor_silent(self, wall_s: float, timeout_s: float, min_ticks: int = MONITOR_SILENT_TICKS) -> str | None:
        """Why the monitor has stopped working, or None: no summary from it for ``timeout_s`` of wall time while the
        coordinator published at least ``min_ticks`` new ticks (a monitor hung or starved while the run goes on would
        never decide its outcome). ``wall_s``: the caller's monotonic wall time [s]. While no tick comes (a search
        inside a lock-step tick, a stopped clock: the monitor's own cases) the monitor owes nothing.
        """
        now = (self.summaries, len(self.stats), wall_s)
        if self._monitor_heard is None or now[0] != self._monitor_heard[0]:
            self._monitor_heard = now
            return None
        silent_s, ticks = wall_s - self._monitor_heard[2], now[1] - self._monitor_heard[1]
        if timeout_s > 0 and silent_s >= timeout_s and ticks >= min_ticks:
            return (f'the monitor has published no summary for {silent_s:.0f} s of wall time while the coordinator '
                    f'published {ticks} ticks: it hangs, cannot keep up, or has not heard from every drone yet, and '
                    'would never decide the outcome')
        return None

    def run_wall_s(self, fallback: float) -> float:
        """System time from the first tick's publication until now [s] (``fallback`` before any tick)."""
        return time.time() - self.first_tick[1] if self.first_tick is not None else fallback

    def _on_summary(self, m):
        try:
            s = json.loads(m.data)
        except ValueError:
            return
        self.last_summary = s
        self.summaries += 1
        goals = s.get('goals')
        if goals is not None and (not self.goal_changes or goals != self.goal_changes[-1][1]):
            self.goal_changes.append((self._report_ns(s), goals))
        if s.get('outcome', 'running') != 'running' and self.outcome_summary is None:
            self.outcome_summary = s
            self.outcome = s['outcome']

    def _on_diagnostics(self, m):
        self.drone_counts.update(self._counters(m))
        for st in self._statuses(m):
            why = next((kv.value for kv in st.values if kv.key == 'last_foreign'), None)
            if why:
                self.foreign_reasons[st.name] = why

    def _on_outcome(self, m):
        if m.data != 'running' and self.outcome is None:
            self.outcome = m.data

    def goals_at(self, t_ns: int) -> np.ndarray:
        """The goals in force at ROS time ``t_ns`` [ns] (N, 3) [m], as the monitor reported them (the scenario's before)."""
        goals = self.sc.goals
        for t_change, g in self.goal_changes:
            if t_change > t_ns:
                break
            goals = np.asarray(g, dtype=float)
        return goals

    def drone_count(self, key: str) -> int:
        """A counter summed over the drones' last ``/diagnostics`` reports (once per second of ROS time)."""
        return int(sum(c.get(key, 0) for c in self.drone_counts.values()))

    def has_final_states(self) -> bool:
        """Whether the monitor's deciding summary and every drone's state at its time have arrived
        (the latched outcome can overtake the summary: they are separate topics).
        """
        if not self.outcome_summary:
            return False
        key = self._report_ns(self.outcome_summary)
        return all(any(k >= key for k in self.odom[i]) for i in range(self.sc.n))

    def result(self, wall_s: float, rate: float = 1.0, run_wall_s: float | None = None) -> tuple[RunResult, dict]:
        """The run as a :class:`RunResult` (same summary code as ``simulate``) plus graph extras.

        ``wall_s``: wall time of the whole bring-up until the outcome [s]; ``run_wall_s``: of the
        run itself, from the first tick to the outcome [s] (default ``wall_s``).
        """
        run_wall_s = wall_s if run_wall_s is None else run_wall_s
        sc = self.sc
        stats = sorted({s['tick']: s for s in self.stats}.values(), key=lambda s: s['tick'])
        stamp, dt_ns = self._report_ns, s_to_ns(sc.dt)
        t0 = stamp(stats[0], 't_start', 't') if stats else 0
        t_end = stamp(self.outcome_summary) if self.outcome_summary else (stamp(stats[-1]) + dt_ns if stats else t0)
        stats = [s for s in stats if stamp(s) < t_end]
        tick_times = [stamp(s) for s in stats] + [t_end]                # [ns]
        ticks_ns = np.array(tick_times, dtype=np.int64)
        step_ns = np.diff(ticks_ns)                                         # [ns] between samples
        states, exact = [], []
        for key in tick_times:
            row, hit = [], True
            for i in range(sc.n):
                keys = [k for k in self.odom[i] if k <= key]
                # Before a drone's first odometry reached us it was at rest at its start (it waits for commands).
                row.append(self.odom[i][max(keys)] if keys else sc.initial_state[i])
                hit = hit and bool(keys) and max(keys) == key
            states.append(row)
            exact.append(hit)
        st = np.array(states, dtype=float).reshape(-1, sc.n, 6)
        # Separation only where every drone's state of that very tick arrived (an overloaded supervisor misses
        # some; pairing states of different times would invent violations); NaN elsewhere.
        nan = (float('nan'), float('nan'))
        seps = [min_separation(s[:, :3], sc.radii) if ok else nan for s, ok in zip(st, exact)]
        # Between the ticks, in continuous time: the constant acceleration between two tick states (the input the
        # drones held over the period, as they do on the control grid; an average where a drone braked mid-period),
        # only between ticks one period apart: across a skipped period (an overloaded coordinator) that motion is not
        # the one flown (it invented a 0.7 mm violation in an N = 100 run, 2026-12-24); the monitor's live check
        # (bounds_live: min_margin_ct_run_m, from every odometry message) covers those steps.
        margins = closed_loop_margins(st, None, sc.radii, sc.domain, sc.dt, observed=np.array(exact, bool),
                                      steps_ok=step_ns == dt_ns)
        res = RunResult(
            scenario=sc, outcome=self.outcome or 'unknown', times=(ticks_ns - t0) / 1e9, states=st,
            inputs=np.array([s['u0'] for s in stats], dtype=float).reshape(-1, sc.n, 3),
            step_s=np.array([s['solve_time_ms'] / 1000.0 for s in stats]), statuses=[s['status'] for s in stats],
            fallbacks=[s['fallback'] or '' for s in stats], iterations=np.array([s['iterations'] for s in stats]),
            pairs_kept=np.array([s['pairs_kept'] for s in stats]),
            min_separation_m=np.array([s[0] for s in seps]), min_margin_m=np.array([s[1] for s in seps]),
            # the goals in force at each tick (changed ones, once the monitor accepted them), not the scenario's
            goal_distance_m=np.linalg.norm(st[:, :, :3] - np.array([self.goals_at(t) for t in tick_times]), axis=-1),
            violations=margins.pair_violations, wall_time_s=wall_s, margins=margins,
            clamps={'accel': self.drone_count('accel_clamps'), 'speed': self.drone_count('speed_clamps')})
        gaps = step_ns[:-1]                                                 # [ns] between ticks
        # On time: the tick took its slot (no period skipped before it), solved within a period of wall time, and
        # its commands went out (a tick finished too late for its effective time is withheld: not on time).
        on_time = sum(1 for k, s in enumerate(stats) if s['solve_time_ms'] <= sc.dt * 1000.0 / rate
                      and (k == 0 or 2 * gaps[k - 1] <= 3 * dt_ns) and s.get('published', True))
        expected = max(1, round((tick_times[-2] - t0) / dt_ns) + 1) if len(stats) else 1
        span = (tick_times[-1] - t0) / 1e9                                 # [s]
        rates = [sum(1 for k in self.odom[i] if t0 <= k <= t_end) / span for i in range(sc.n)] if span > 0 else [0.0]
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
                 # certified plan than the others, which is not certified together (last reports, 1 Hz); commands
                 # not from the coordinator's stream (dropped), malformed ones (dropped)
                 'late_commands': self.drone_count('late_commands'), 'foreign_commands': self.drone_count('foreign_commands'),
                 'rejected_commands': self.drone_count('rejected_commands'),
                 'foreign_reasons': dict(sorted(self.foreign_reasons.items()))}     # drone -> why its last was dropped
        if self.last_summary:
            extra['bounds_live'] = {k: self.last_summary.get(k) for k in (
                'packing_ratio', 'packing_finite_ratio', 'dyn_jam_ratio', 'dyn_jam_def2_ratio', 'coverage_2r',
                'coverage_rho_dyn', 'conflict_max_degree', 'kappa', 'cut_demand', 'violations', 'airspace_violations',
                'min_margin_ct_run_m', 'boundary_clearance_ct_run_m')}
        return res, extra
