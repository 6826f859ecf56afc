"""``monitor``: checks separation and computes the paper's bounds live on the current configuration.

Subscribes all ``drone_<i>/odom`` and ``drone_<i>/goal`` and ``coordinator/stats``, and
publishes, at ``rate_hz`` of ROS time (or once per complete tick in lock-step):

* separation: minimum distance and margin, violations (which pair, when, how deep), the
  boundary clearance of the safety balls, at the samples and in continuous time between
  them (every interval between consecutive stamps that all drones share, with the constant
  acceleration between the two states: :func:`..core.safety.step_margins`);
* density margins: N against the packing number (Thm 1, asymptotic, and the verified
  finite-domain lower bound), against the dynamic jamming number (Tables 1-2 convention
  and Definition 2's theta3 version); the fraction of the airspace covered by balls of
  radius 2r (Thm 2) and rho_dyn (Thm 3) around the current positions;
* the conflict graph's maximum degree against kappa(H) (Lemma 3, Thm 5);
* cut-set demand (drones that still have to cross the configured plane) against its
  capacity (Thm 4), as the least time needed to clear it;
* progress and the run outcome, with the core's definitions (:mod:`..core.metrics`), judged by the
  goals in force: a goal changed on ``drone_<i>/goal`` counts once :class:`..core.goals.GoalsInForce`
  accepts it, the check the coordinator makes (a refused one: a log line and a WARN ``monitor/goals``);
* the coordinator itself: when its statistics stop (:class:`..core.metrics.ControllerWatch`, on
  wall time, since a stopped ROS clock is one of the faults) an ERROR ``monitor/controller``, and
  the outcome ``controller_lost`` when they stay away; a clock that stands still at the coordinator's
  last tick (or one period before it) for ``clock_stopped_s`` an ERROR and the outcome ``clock_stopped``; no
  drone reporting any more (all declared missing by the lock-step clock, or silent for ``drones_lost_s`` of ROS
  time) the outcome ``drones_lost``.

Outputs: ``/diagnostics`` (OK/WARN/ERROR with key-values), ``~/markers``
(safety spheres coloured by margin, the airspace), plain ``std_msgs/Float64`` topics under
``~/`` for plotting, ``~/summary`` (JSON) and ``~/outcome`` (latched): in the default graph
``/monitor/markers``, ``/monitor/<margin>``, ... (names are relative or private, so a namespace
or a remap moves them).

Stamps are integer nanoseconds of ROS time, kept and matched exactly (states of one stamp, the
ticks of the coordinator's statistics by their ``t_ns``); the summary's ``t`` is seconds, ``t_ns``
the same instant exactly.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Float64, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from ..core import bounds as B
from ..core.goals import GoalsInForce
from ..core.metrics import ControllerWatch, ProgressTracker, classify, stale_drones
from ..core.safety import SEPARATION_TOL_M, step_margins
from ..core.timing import ns_to_s, s_to_ns
from .common import (HEARTBEAT_TOPIC, HISTORY_SUB, LATCHED, MISSING_TOPIC, RELIABLE_DEEP, STATS_TOPIC, WORLD_FRAME,
                     DiagnosticsRate, GraphNode, Param, declare_parameters, heard, json_default, ns_to_stamp, report_ns,
                     run_node, stamp_to_ns, subscribe_goal, state_topic, subscribe_odom, take_goal, warn_without_clock)
from .swarm_config import SWARM_PARAMS, resolve_swarm

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
"""The node name rmw gives a discovered endpoint whose node it does not know yet."""

HEARTBEAT_TRUST_S = 1.0
"""How often [s of wall time] the monitor looks up who publishes the heartbeat (:meth:`Monitor.heartbeat_trusted`)."""

PARAMS = SWARM_PARAMS + [
    Param('rate_hz', 10.0, 'evaluation rate [Hz of ROS time] (real time)', 1e-3, 1000.0),
    Param('lockstep', False, 'evaluate once per complete tick (all states with the same stamp) instead of on a timer'),
    Param('history_qos', False, 'subscribe odometry and the coordinator statistics transient-local, with their '
          'publishers\' start-up history: no state is lost to a subscription that matched after the first samples '
          '(the graph sets it: its drone_sim and coordinator publish that history; a volatile publisher, e.g. a '
          'drone of your own, then does not match)'),
    Param('stale_timeout_s', 0.5, 'odometry this much older [s of ROS time] than the newest of any drone is reported '
          'stale', 1e-3, 1e6),
    Param('cut_axis', 0, 'axis of the cut-set plane (0 = x, 1 = y, 2 = z)', 0, 2),
    Param('cut_position', float('nan'), 'position of the cut-set plane along cut_axis [m]; NaN = domain centre'),
    Param('coverage_grid', 16, 'grid points per axis for the coverage fractions', 4, 64),
    Param('finite_packing', True, 'compute the verified finite-domain packing at start (about a second)'),
    Param('controller_timeout_s', 1.0, 'coordinator/stats silent this long [s of wall time] while it owes ticks (ROS time 5 '
          'control periods past its last tick, or past it and stopped) make the coordinator missing: ERROR on '
          '/diagnostics', 0.05, 1e6),
    Param('controller_lost_s', 2.0, 'a coordinator missing this much longer [s of wall time] is lost: the outcome '
          'controller_lost', 0.0, 1e6),
    Param('clock_stopped_s', 15.0, 'ROS time standing still at the coordinator\'s last tick (or one period before it) '
          'this long [s of wall time] '
          '(nothing owed: the clock stopped, or waits for drones that never answer; longer than sim_clock\'s '
          'lockstep_timeout_s) is the outcome clock_stopped; 0: never', 0.0, 1e6),
    Param('drones_lost_s', 5.0, 'real time: no odometry from any drone for this long [s of ROS time] once the run '
          'started is the outcome drones_lost (lock-step: every drone declared missing by the clock); 0: never',
          0.0, 1e6),
]
SUMMARY = __doc__.split('\n\n')[0].replace('``', '')

HISTORY_TICKS = 100
"""States kept per drone (by stamp) for pairing and lock-step evaluation (at least 2 s at 50 Hz)."""


FLOAT_TOPICS = ('min_separation_m', 'min_margin_m', 'boundary_clearance_m', 'min_margin_ct_m', 'boundary_clearance_ct_m',
                'packing_ratio', 'packing_finite_ratio',
                'dyn_jam_ratio', 'dyn_jam_def2_ratio', 'coverage_2r', 'coverage_rho_dyn', 'coverage_rho_dyn_jam',
                'conflict_max_degree', 'kappa', 'cut_demand', 'cut_capacity_per_s', 'cut_min_clear_time_s', 'progress_m',
                'violations')


class Monitor(GraphNode):
    """The monitor node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('monitor', **kwargs)
        self.scenario, _ = resolve_swarm(self)
        p = declare_parameters(self, PARAMS[len(SWARM_PARAMS):])
        sc = self.scenario
        self.n, self.r = sc.n, sc.radii
        self.lockstep = bool(p['lockstep'])
        self.stale_timeout_ns = s_to_ns(p['stale_timeout_s'])
        r_max = float(self.r.max())
        self.report = B.bounds_report(sc.domain, r_max, sc.v_max, sc.u_max, sc.mpc.horizon, sc.dt, n_drones=sc.n,
                                      finite_packing=bool(p['finite_packing']))
        self.cover = B.cover_points(sc.domain, int(p['coverage_grid']))
        self.cut_axis = int(p['cut_axis'])
        cut = p['cut_position']
        self.cut_pos = float(sc.domain.center[self.cut_axis]) if not math.isfinite(cut) else float(cut)
        self.goals_in_force = GoalsInForce.for_scenario(sc)   # the goals the run is judged by: checked as the coordinator does
        self.goals = self.goals_in_force.goals                 # (N, 3) [m; world], changed in place
        self.seen = np.zeros(self.n, dtype=bool)            # whether a state of each drone arrived
        self.odom_received = 0                               # odometry messages taken, of any drone
        self.odom_heard: tuple[int, int] | None = None       # (odom_received, ROS time [ns]) when that count last grew
        self.lag_warned_ns = 0                               # the lag last warned about [ns] (0: keeping up)
        self.latest_t = np.zeros(self.n, dtype=np.int64)    # latest stamp [ns] per drone (where seen)
        self.latest_x = np.zeros((self.n, 6))               # ... and its state [m, m/s]
        self.history: list[dict[int, np.ndarray]] = [{} for _ in range(self.n)]   # stamp [ns] -> state
        self.unchecked: list[tuple] = []                   # (drone, stamp [ns], state) taken since the last check_odometry
        self.verified_at: dict[int, bool] = {}             # lock-step: tick [ns] -> controller verified
        self.dt_ns = s_to_ns(sc.dt)
        self.period = 1.0 / p['rate_hz'] if not self.lockstep else sc.dt
        self.tracker = ProgressTracker(self.goals, sc.run, self.period)
        self.moves_at: dict[int, int] = {}                 # lock-step: tick [ns] -> plan steps the layer passed
        # the robust controller's nominal swarm, which the run is judged on (core/uncertainty/robust.py judged_run):
        # tick [ns] -> (N, 6), from the statistics of the tick before
        self.judged_at: dict[int, np.ndarray] = {}
        self.coordination: dict | None = None               # the layer's last report (coordinator/stats)
        self.violation_events: list[dict] = []
        self.violating = np.zeros((self.n, self.n), dtype=bool)   # pairs in an open violation event (symmetric)
        self.ct_key: int | None = None                      # the last stamp [ns] checked in continuous time
        self.ct = {'min_margin_ct_m': float('inf'), 'boundary_clearance_ct_m': float('inf'),
                   'min_margin_ct_run_m': float('inf'), 'boundary_clearance_ct_run_m': float('inf')}
        self.airspace_violations = 0                        # intervals in which a ball left the airspace
        self.no_plan_streak = 0
        self.t0_ns: int | None = None                       # the coordinator's first tick [ns]
        self.outcome = 'running'
        self.watch = ControllerWatch(sc.dt, p['controller_timeout_s'], p['controller_lost_s'])
        self.controller_state = 'waiting'                   # ControllerWatch.state: waiting, ok, missing, lost
        self.clock_stopped_s = float(p['clock_stopped_s'])
        self.drones_lost_ns = s_to_ns(p['drones_lost_s'])
        self.controller_message = 'waiting for the first coordinator tick'
        self.last_out: dict | None = None                    # the last evaluation
        self.last_eval_ns: int | None = None
        self.pubs = {k: self.create_publisher(Float64, f'~/{k}', 100) for k in FLOAT_TOPICS}
        self.summary_pub = self.create_publisher(String, '~/summary', 100)
        self.outcome_pub = self.create_publisher(String, '~/outcome', LATCHED)
        self.marker_pub = self.create_publisher(MarkerArray, '~/markers', 100)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.diag_rate = DiagnosticsRate()
        record_qos = HISTORY_SUB if p['history_qos'] else RELIABLE_DEEP
        for i in range(self.n):                         # the true states (ground truth under an uncertainty: section)
            subscribe_odom(self, i, self.on_odom, record_qos, topic=state_topic(i, sc), after_batch=self.check_odometry)
            subscribe_goal(self, i, self.on_goal)
        self.create_subscription(String, STATS_TOPIC, self.on_stats, record_qos)
        self.create_subscription(Header, HEARTBEAT_TOPIC, self.on_heartbeat, 10)
        self.heartbeat_logged_ns: int | None = None     # the tick of the last search logged
        self.heartbeat_checked_at = -math.inf              # wall time [s] of the last look at the heartbeat's publishers
        self.heartbeat_ok, self.heartbeat_foreign = True, []
        self.missing: set[int] = set()
        self.stale: set[int] = set()                       # as last evaluated (logged when it changes)
        self.create_subscription(String, MISSING_TOPIC, self.on_missing, LATCHED)
        if not self.lockstep:
            self.create_timer(self.period, self.on_timer)
        from rclpy.clock import Clock, ClockType
        self.create_timer(0.1, self.on_watch, clock=Clock(clock_type=ClockType.STEADY_TIME))   # wall time: see on_watch
        warn_without_clock(self, self.diag_pub, 'monitor/clock')
        self.outcome_pub.publish(String(data=self.outcome))
        rep = self.report
        self.get_logger().info(f'N = {self.n}: packing {rep.packing_number:.2f} (finite >= {rep.packing_finite_lower_bound}), '
                               f'dynamic jam {rep.dynamic_jamming_number:.2f}, kappa(H) = {rep.kappa}')

    def now_ns(self) -> int:
        """Current ROS time [ns]."""
        return self.get_clock().now().nanoseconds

    # -- inputs ----------------------------------------------------------------------------------
    def on_odom(self, i: int, t: int, x: np.ndarray) -> None:
        """Store drone i's state x (position, velocity) [m, m/s] stamped t [ns]; its separation to every other drone
        at the same stamp is checked with the rest of its batch (:meth:`check_odometry`).

        Messages of different drones arrive in any order (one DDS reader each), so states are
        kept per stamp (the last ``HISTORY_TICKS`` of each drone).
        """
        self.odom_received += 1
        if not np.all(np.isfinite(x)):
            return
        hist = self.history[i]
        hist[t] = x
        if len(hist) > 2 * HISTORY_TICKS:
            for k in sorted(hist)[:-HISTORY_TICKS]:
                del hist[k]
        if not self.seen[i] or t >= self.latest_t[i]:
            self.seen[i], self.latest_t[i], self.latest_x[i] = True, t, x
        self.unchecked.append((i, t, x))

    def check_odometry(self) -> None:
        """Check the states taken since the last call -- one executor callback's odometry (``subscribe_odom``'s
        ``after_batch``) -- against every other drone at their stamps, then (lock-step) evaluate the ticks they
        complete.

        Per stamp t with new states: every other drone j at t is its own state of that stamp when in, else its
        latest carried to t at constant velocity (drones on other physics grids); the double integrator deviates
        from that by at most u_max gap^2 / 2, so only a violation deeper than that counts (none is invented from
        states of different times). States more than half a period from t are not compared. A pair of two new
        states is checked once. One vector pass per stamp (the new drones against all), Python only for pairs
        that violate or were violating. Once per batch instead of once per message: at 50 Hz x 25 drones a
        message's check, about a dozen numpy calls, was the composed graph's largest cost after the controller.
        """
        if not self.unchecked:
            return
        batch, self.unchecked = self.unchecked, []
        stamps: dict[int, dict[int, np.ndarray]] = {}
        for i, t, x in batch:
            stamps.setdefault(t, {})[i] = x                         # a drone's stamp given twice: the last state
        for t, new in stamps.items():
            self._check_stamp(t, np.fromiter(new, dtype=np.int64, count=len(new)), np.array(list(new.values())))
        if self.lockstep:
            self._lockstep_eval()

    def _check_stamp(self, t: int, new: np.ndarray, states: np.ndarray) -> None:
        """Separation at stamp t [ns] of the drones ``new`` (indices) in the states just taken at t (``states``
        (len(new), 6) [m, m/s]) against every other drone (:meth:`check_odometry`).
        """
        gap_ns = t - self.latest_t
        gap = gap_ns / 1e9                                            # [s]
        others = self.latest_x[:, :3] + gap[:, None] * self.latest_x[:, 3:]
        slack = 0.5 * self.scenario.u_max * gap * gap
        usable = self.seen & (2 * np.abs(gap_ns) < self.dt_ns)        # False where there is no state yet
        for j in range(self.n):
            same = self.history[j].get(t) if gap_ns[j] != 0 else None
            if same is not None:
                others[j], slack[j], usable[j] = same[:3], 0.0, True
        others[new], slack[new], usable[new] = states[:, :3], 0.0, True    # the new states are at t
        depth = self.r[new, None] + self.r - np.linalg.norm(others - states[:, None, :3], axis=2)     # (new, N) [m]
        flagged = (depth > SEPARATION_TOL_M + slack) | self.violating[new]
        flagged &= usable
        flagged[np.arange(len(new)), new] = False
        if len(new) > 1:                                              # a pair of two new states: once
            is_new = np.zeros(self.n, dtype=bool)
            is_new[new] = True
            flagged &= ~(is_new & (new[:, None] > np.arange(self.n)))
        ts = ns_to_s(t)
        for a, j in zip(*np.nonzero(flagged)):
            self._pair_depth(int(new[a]), int(j), float(depth[a, j]), ts, float(slack[j]))

    def _pair_depth(self, i: int, j: int, depth: float, t: float, slack: float = 0.0) -> None:
        """Record a violation event when drones i and j at time t overlap by ``depth`` = r_i + r_j - distance
        [m] beyond the tolerance (plus ``slack``), follow its deepest point, and close it once they are apart.
        """
        pair = (min(i, j), max(i, j))
        if depth > SEPARATION_TOL_M + slack:
            if not self.violating[i, j]:
                self.violating[i, j] = self.violating[j, i] = True
                self.violation_events.append({'pair': pair, 't': t, 'depth_m': depth})
                self.get_logger().error(f'separation violated: drones {pair} at t = {t:.2f} s, {depth:.4f} m deep')
            else:
                ev = [e for e in self.violation_events if e['pair'] == pair][-1]
                ev['depth_m'] = max(ev['depth_m'], depth)
        elif self.violating[i, j] and depth <= 0:
            self.violating[i, j] = self.violating[j, i] = False

    def _continuous_check(self) -> None:
        """Separation and airspace between the samples, over every interval between consecutive stamps that all
        drones have, since the last check (at most two control periods long): the constant acceleration between
        the two states of each drone (exact when the plant held one input over the interval, as it does between
        the physics steps), :func:`..core.safety.step_margins`. A violation there is an event like any other.
        """
        common = set(self.history[0])
        for h in self.history[1:]:
            common &= set(h)
        keys = sorted(k for k in common if self.ct_key is None or k >= self.ct_key)
        sc = self.scenario
        for a, b in zip(keys, keys[1:]):
            if b - a > 2 * self.dt_ns:
                continue
            span = ns_to_s(b - a)
            x0 = np.array([h[a] for h in self.history])
            x1 = np.array([h[b] for h in self.history])
            m = step_margins(x0, (x1[:, 3:] - x0[:, 3:]) / span, x1, self.r, sc.domain, span)
            self.ct.update(min_margin_ct_m=m.separation_ct_m, boundary_clearance_ct_m=m.clearance_ct_m)
            self.ct['min_margin_ct_run_m'] = min(self.ct['min_margin_ct_run_m'], m.separation_ct_m)
            self.ct['boundary_clearance_ct_run_m'] = min(self.ct['boundary_clearance_ct_run_m'], m.clearance_ct_m)
            for i, j, depth in m.pair_violations:
                if not self.violating[i, j]:                # an overlap the samples show is already an event
                    self.violation_events.append({'pair': (i, j), 't': ns_to_s(a), 'depth_m': depth,
                                                  'between_samples': True})
                    self.get_logger().error(f'separation violated between the samples: drones {(i, j)} in '
                                            f't = [{ns_to_s(a):.2f}, {ns_to_s(b):.2f}] s, {depth:.6f} m deep')
            for i, depth in m.airspace_violations:
                self.airspace_violations += 1
                self.get_logger().error(f'drone {i} left the airspace in t = [{ns_to_s(a):.2f}, {ns_to_s(b):.2f}] s, '
                                        f'{depth:.6f} m deep', throttle_duration_sec=1.0)
        if keys:
            self.ct_key = keys[-1]

    def _tick_complete(self, key: int) -> bool:
        """Lock-step: every drone not declared missing has its state at this stamp, and the
        controller's verdict on the previous tick is in (once a controller is running).
        """
        for j in range(self.n):
            if key in self.history[j]:
                continue
            if not (j in self.missing and self.seen[j] and self.latest_t[j] < key):
                return False
        prev = key - self.dt_ns
        return self.t0_ns is None or prev < self.t0_ns or prev in self.verified_at

    def _lockstep_eval(self) -> None:
        """Lock-step: evaluate, in tick order, every complete tick not evaluated yet."""
        last = self.last_eval_ns
        live = [j for j in range(self.n) if j not in self.missing]
        if not live:
            self._fault('drones_lost', f'drones lost: the lock-step clock declared all {self.n} drones missing (none '
                        'answered within its lockstep_timeout_s)')
            return
        for k in sorted(k for k in self.history[live[0]] if last is None or k > last):   # a tick has every live state
            if not self._tick_complete(k):
                continue
            if self.t0_ns is not None and k - self.dt_ns >= self.t0_ns:
                self.no_plan_streak = 0 if self.verified_at.get(k - self.dt_ns, True) else self.no_plan_streak + 1
                self.tracker.credit(self.moves_at.get(k - self.dt_ns))
            self.evaluate(k, [(k, self.history[j][k]) if k in self.history[j]
                              else (int(self.latest_t[j]), self.latest_x[j]) for j in range(self.n)])

    def on_missing(self, msg: String) -> None:
        """Drones the lock-step clock no longer waits for."""
        try:
            self.missing = {int(i) for i in json.loads(msg.data)}
        except (ValueError, TypeError):
            return
        if self.lockstep:
            self._lockstep_eval()

    def on_goal(self, i: int, g: np.ndarray, frame: str) -> None:
        """A goal [m] for drone i, in force when :class:`..core.goals.GoalsInForce` accepts it (as the coordinator
        does): it restarts the progress window. A refused one is logged and reported (WARN ``monitor/goals``).
        """
        if take_goal(self, self.goals_in_force, i, g, frame, self.diag_pub, 'monitor/goals'):
            self.tracker.reset(self.goals)

    def on_heartbeat(self, msg: Header) -> None:
        """The coordinator is inside a tick's budgeted search (lock-step): alive, though silent; logged once per search.

        Taken only while every publisher of the heartbeat also publishes the statistics (:meth:`heartbeat_trusted`):
        a node that sends heartbeats alone cannot keep a dead coordinator "alive".
        """
        if not self.heartbeat_trusted():
            return
        self.watch.alive(time.monotonic())
        t_ns = stamp_to_ns(msg.stamp)
        if t_ns != self.heartbeat_logged_ns:
            self.heartbeat_logged_ns = t_ns
            self.get_logger().info(f'coordinator searching a joint plan inside the tick after t = {ns_to_s(t_ns):.2f} s '
                                   '(lock-step: ROS time waits for it)')

    def heartbeat_trusted(self) -> bool:
        """Whether the heartbeat's publishers are the coordinator's: every node publishing ``coordinator/heartbeat``
        also publishes ``coordinator/stats`` (no node name is assumed: the coordinator may be renamed). Looked up
        in the ROS graph at most once per :data:`HEARTBEAT_TRUST_S` of wall time; a foreign publisher is logged
        once, with its name, and its presence stops every heartbeat from counting (rclpy does not tell which
        publisher sent a message). A node that also imitates the statistics is not caught: that needs SROS2.
        """
        wall = time.monotonic()
        if wall - self.heartbeat_checked_at < HEARTBEAT_TRUST_S:
            return self.heartbeat_ok

        def publishers(topic):
            return {f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                    for i in self.get_publishers_info_by_topic(self.resolve_topic_name(topic))}

        foreign = sorted(publishers(HEARTBEAT_TOPIC) - publishers(STATS_TOPIC))
        self.heartbeat_ok = not foreign
        if any(UNKNOWN_NODE in name for name in foreign):
            return False                                    # discovery has the endpoint, not yet its node: ask again
        self.heartbeat_checked_at = wall
        if foreign and foreign != self.heartbeat_foreign:
            self.get_logger().error(f'{HEARTBEAT_TOPIC}: published by {", ".join(foreign)}, which does not publish '
                                    f'{STATS_TOPIC}: heartbeats are ignored while it is there')
        self.heartbeat_foreign = foreign
        return self.heartbeat_ok

    def on_stats(self, msg: String) -> None:
        """Coordinator statistics: the first tick starts the run clock; unverified ticks count."""
        try:
            st = json.loads(msg.data)
        except ValueError:
            return
        t_ns = report_ns(st)
        self.watch.heard(time.monotonic(), t_ns)
        if self.t0_ns is None:
            self.t0_ns = report_ns(st, 't_start', 't')
        judged = st.get('judged_states')
        if isinstance(judged, list) and np.shape(judged) == (self.n, 6) and np.all(np.isfinite(judged)):
            self.judged_at[t_ns + self.dt_ns] = np.array(judged, dtype=float)
            if len(self.judged_at) > 2 * HISTORY_TICKS:
                for k in sorted(self.judged_at)[:-HISTORY_TICKS]:
                    del self.judged_at[k]
        coordination = st.get('coordination')
        moves = coordination.get('moves_completed') if isinstance(coordination, dict) else None
        if isinstance(coordination, dict):
            self._report_coordination(coordination)
        if self.lockstep:                 # counted in tick order when the tick is evaluated
            self.verified_at[t_ns] = bool(st.get('verified', True))
            if isinstance(moves, int):
                self.moves_at[t_ns] = moves
            for table in (self.verified_at, self.moves_at):
                if len(table) > 2 * HISTORY_TICKS:
                    for k in sorted(table)[:-HISTORY_TICKS]:
                        del table[k]
            self._lockstep_eval()
            return
        self.no_plan_streak = 0 if st.get('verified', True) else self.no_plan_streak + 1
        self.tracker.credit(moves)

    def _report_coordination(self, c: dict) -> None:
        """Keep the layer's last report; log each stall of a plan's flight and each stall it found no plan for."""
        last = self.coordination or {}
        if (c.get('stalls') or 0) > (last.get('stalls') or 0):
            self.get_logger().warning('coordination: the plan stalled (no progress toward its goals); replanning')
        if (c.get('failed_plans') or 0) > (last.get('failed_plans') or 0):
            self.get_logger().warning(f"coordination: the swarm stalled and no plan was found: {c.get('reason')}")
        self.coordination = c

    def on_timer(self) -> None:
        """Real time: evaluate at rate_hz; no odometry from any drone for ``drones_lost_s`` once the run started is
        the outcome ``drones_lost``.

        Silence is counted from the last odometry message *taken* (the ROS time at which the count of messages last
        grew), not from the newest stamp: a monitor that cannot keep up takes its reliable, deep odometry queue late
        and its newest stamp falls behind ROS time while the drones fly and publish (the N = 25 composed graph at
        50 Hz: 5 s behind after 12 s, which the stamp rule took for a swarm gone silent). That lag is reported
        instead (:meth:`_report_lag`).
        """
        now = self.now_ns()
        if self.odom_heard is None or self.odom_received != self.odom_heard[0]:
            self.odom_heard = (self.odom_received, now)
        if self.drones_lost_ns > 0 and self.t0_ns is not None and self.seen.any():
            silent_ns = now - self.odom_heard[1]
            if silent_ns > self.drones_lost_ns and self.outcome == 'running':
                self._fault('drones_lost', f'drones lost: no odometry from any drone for {ns_to_s(silent_ns):.1f} s of '
                            'ROS time')
                return                                     # _fault published the outcome's evaluation
            self._report_lag(now - int(self.latest_t[self.seen].max()))
        if self.seen.all():
            self.evaluate(now)

    def _report_lag(self, lag_ns: int) -> None:
        """A WARN when the newest odometry taken is more than a second behind ROS time while messages keep coming (this
        node cannot keep up: its checks and verdicts are that late), again at each further second, and an INFO when
        it is back within a control period.
        """
        if lag_ns > self.lag_warned_ns + 1_000_000_000:
            self.lag_warned_ns = lag_ns
            self.get_logger().warning(f'the monitor is behind: the newest odometry it has taken is {ns_to_s(lag_ns):.1f} s '
                                      'old; it cannot keep up with the odometry (its checks and its outcome come that '
                                      'late; give it a core of its own, or lower the drones\' odometry rate)')
        elif self.lag_warned_ns and lag_ns <= self.dt_ns:
            self.lag_warned_ns = 0
            self.get_logger().info('the monitor has caught up with the odometry')

    def _fault(self, outcome: str, message: str) -> None:
        """Decide a fault outcome (:data:`..core.metrics.FAULT_OUTCOMES`) while the run is running: an ERROR line
        with ``message``, the outcome published, the summary and diagnostics of it.
        """
        if self.outcome != 'running':
            return
        self.get_logger().error(f'{message}; outcome {outcome}')
        self.outcome = outcome
        self.outcome_pub.publish(String(data=outcome))
        if self.seen.all():
            self.evaluate(self.now_ns())

    def on_watch(self) -> None:
        """Every 0.1 s of wall time: whether the coordinator's statistics stopped (:class:`..core.metrics.ControllerWatch`).

        Missing: an ERROR ``monitor/controller`` on /diagnostics at once (and no outcome is decided
        while it lasts: a run without its controller is neither reached nor deadlocked); back: OK again;
        lost: the outcome ``controller_lost``. A wall-clock timer, as the one thing that must work when
        ROS time stops.
        """
        wall, ros_ns = time.monotonic(), self.get_clock().now().nanoseconds
        state = self.watch.state(wall, ros_ns)
        stood = self.watch.clock_stopped_for(wall, ros_ns)
        if self.clock_stopped_s > 0 and stood >= self.clock_stopped_s:
            last = self.watch.last_tick_ns
            ahead = last is not None and last > ros_ns            # ticked on the states, before /clock
            self._fault('clock_stopped', f'clock stopped: ROS time has stood at t = {ns_to_s(ros_ns):.2f} s, '
                        + ('one period before ' if ahead else '') + f'the coordinator\'s last tick, for {stood:.1f} s '
                        'of wall time (the clock died or hung, or waits for drones that never answer)')
        if state == self.controller_state:
            return
        prev, self.controller_state = self.controller_state, state
        silent_wall, owed, stopped = self.watch.silence(wall, ros_ns)
        if state in ('missing', 'lost'):
            self.controller_message = (f'no statistics from the coordinator for {silent_wall:.1f} s of wall time, ROS time '
                                       f'{owed:.2f} s past its last tick' +
                                       (f' and stopped at {ns_to_s(ros_ns):.2f} s' if stopped else ''))
        else:
            self.controller_message = 'coordinator ticking'
        if state == 'missing':
            self.get_logger().error(f'coordinator missing: {self.controller_message}; the drones follow their last '
                                    'certified plans to rest')
        elif state == 'lost':
            self.get_logger().error(f'coordinator lost: {self.controller_message}; outcome controller_lost')
            if self.outcome == 'running':
                self.outcome = 'controller_lost'
                self.outcome_pub.publish(String(data=self.outcome))
        elif prev in ('missing', 'lost'):
            self.get_logger().info('coordinator statistics back')
        if state == 'lost' and self.seen.all():
            self.evaluate(self.now_ns())                   # the summary and diagnostics of the outcome
        elif self.last_out is not None:
            self.diag_pub.publish(self._diagnostics(self.last_out))

    # -- evaluation ------------------------------------------------------------------------------------
    def evaluate(self, t_ns: int, states: list | None = None) -> dict:
        """Compute every live margin for the configuration at ROS time ``t_ns`` [ns] and publish it.

        ``states``: (stamp [ns], state) per drone; default the latest of each.
        """
        self.last_eval_ns = t_ns
        t = ns_to_s(t_ns)
        states = list(zip(self.latest_t, self.latest_x)) if states is None else states
        sc, rep = self.scenario, self.report
        x = np.array([s[1] for s in states])
        p = x[:, :3]
        old = stale_drones(np.array([s[0] for s in states], dtype=np.int64), self.stale_timeout_ns)
        stale = [i for i, s in enumerate(states) if old[i] or (i in self.missing and s[0] < t_ns)]
        out = {'t': t, 't_ns': int(t_ns), 'n_drones': self.n, 'stale': stale}
        gone, back = set(stale) - self.stale, self.stale - set(stale)
        if gone:
            self.get_logger().error(f'drones {sorted(gone)}: odometry stale at t = {t:.2f} s (older than the newest '
                                    f'by more than {self.stale_timeout_ns / 1e9:g} s, or no longer waited for by the '
                                    'lock-step clock)')
        if back:
            self.get_logger().info(f'drones {sorted(back)}: odometry back at t = {t:.2f} s')
        self.stale = set(stale)
        if self.n > 1:
            i, j = np.triu_indices(self.n, 1)
            d = np.linalg.norm(p[i] - p[j], axis=1)
            m = d - (self.r[i] + self.r[j])
            k = int(np.argmin(m))
            out.update(min_separation_m=float(d.min()), min_margin_m=float(m[k]), closest_pair=[int(i[k]), int(j[k])])
        else:
            out.update(min_separation_m=float('inf'), min_margin_m=float('inf'), closest_pair=None)
        out['boundary_clearance_m'] = float((sc.domain.clearance(p) - self.r).min())
        self._continuous_check()
        out.update({k: (v if math.isfinite(v) else None) for k, v in self.ct.items()})
        out['packing_ratio'] = self.n / rep.packing_number
        out['packing_finite_ratio'] = (self.n / rep.packing_finite_lower_bound) if rep.packing_finite_lower_bound else None
        out['dyn_jam_ratio'] = self.n / rep.dynamic_jamming_number
        out['dyn_jam_def2_ratio'] = self.n / rep.dynamic_jamming_number_definition2
        out['coverage_2r'], out['coverage_rho_dyn'], out['coverage_rho_dyn_jam'] = B.covered_fraction(
            self.cover, p, 2.0 * self.r, rep.rho_dyn_m, rep.rho_dyn_jam_m)
        adj = B.conflict_graph(p, self.goals, self.r, sc.v_max, sc.mpc.horizon, sc.dt)
        out['conflict_max_degree'] = B.max_degree(adj)
        out['kappa'] = rep.kappa
        out['horizon_infeasible'] = B.horizon_infeasible(adj, rep.kappa)
        side_now = np.sign(p[:, self.cut_axis] - self.cut_pos)
        side_goal = np.sign(self.goals[:, self.cut_axis] - self.cut_pos)
        demand = int(np.sum(side_now * side_goal < 0))
        out['cut_demand'] = demand
        out['cut_capacity_per_s'] = rep.throughput_bound_per_s
        out['cut_min_clear_time_s'] = demand / rep.throughput_bound_per_s
        judged = self.judged_at.get(t_ns) if self.lockstep else (
            self.judged_at[max(self.judged_at)] if self.judged_at else None)
        judged = x if judged is None else judged         # the nominal swarm of a robust controller, else the drones
        self.tracker.update(judged)
        prog = self.tracker.progress()
        out['progress_m'] = prog if math.isfinite(prog) else None
        out['violations'] = len(self.violation_events)
        out['airspace_violations'] = self.airspace_violations
        out['violation_events'] = self.violation_events[-10:]
        out['max_violation_depth_m'] = max((e['depth_m'] for e in self.violation_events), default=0.0)
        run_t = ns_to_s(t_ns - self.t0_ns) if self.t0_ns is not None else 0.0
        if self.t0_ns is not None and self.outcome == 'running' and self.controller_state not in ('missing', 'lost'):
            decided = classify(judged, self.goals, run_t, sc.run, self.tracker, self.no_plan_streak, sc.domain, sc.radii)
            if decided is not None:
                self.outcome = decided
                self.get_logger().info(f'outcome: {decided} at t = {run_t:.1f} s')
                self.outcome_pub.publish(String(data=decided))
        out['outcome'] = self.outcome
        out['run_time_s'] = run_t
        out['goals'] = self.goals.tolist()                 # in force (the supervisor measures the run by them)
        c = self.coordination
        out['coordination'] = None if c is None else {k: c.get(k) for k in ('mode', 'step', 'steps', 'plans', 'stalls',
                                                                             'failed_plans', 'reason')}
        out['controller'] = self.controller_state
        self.last_out = out
        self._publish(out, x)
        return out

    def _publish(self, out: dict, x: np.ndarray) -> None:
        for k in FLOAT_TOPICS:
            v = out.get(k)
            if v is not None and heard(self.pubs[k]):
                self.pubs[k].publish(Float64(data=float(v)))
        self.summary_pub.publish(String(data=json.dumps(out, default=json_default)))
        if heard(self.marker_pub):
            self.marker_pub.publish(self._markers(x, out['t_ns']))
        key = (out['violations'], tuple(out['stale']), out['outcome'], out['horizon_infeasible'],
               out['packing_ratio'] > 1, out['dyn_jam_ratio'] > 1, self.controller_state)
        if self.diag_rate.due(out['t'], key):
            self.diag_pub.publish(self._diagnostics(out))

    def _diagnostics(self, out: dict) -> DiagnosticArray:
        rep = self.report
        ok, warn, err = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

        def status(name, level, message, **values):
            return DiagnosticStatus(name=f'monitor/{name}', hardware_id='swarm', level=level, message=message,
                                    values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])

        viol = out['violations']
        sts = [
            status('separation', err if viol else ok, f'{viol} violations' if viol else 'separated',
                   min_separation_m=f"{out['min_separation_m']:.4f}", min_margin_m=f"{out['min_margin_m']:.4f}",
                   closest_pair=out['closest_pair'], violations=viol, max_depth_m=f"{out['max_violation_depth_m']:.4f}",
                   boundary_clearance_m=f"{out['boundary_clearance_m']:.4f}",
                   min_margin_between_samples_m=out['min_margin_ct_run_m'],
                   boundary_clearance_between_samples_m=out['boundary_clearance_ct_run_m']),
            status('density', err if out['packing_ratio'] > 1 else (warn if out['dyn_jam_ratio'] > 1 else ok),
                   f"N = {self.n}: {out['dyn_jam_ratio']:.2f} x dynamic jam number, {out['packing_ratio']:.2f} x packing",
                   n=self.n, packing_number=f'{rep.packing_number:.2f}', packing_finite=rep.packing_finite_lower_bound,
                   dynamic_jamming_number=f'{rep.dynamic_jamming_number:.2f}',
                   dynamic_jamming_number_def2=f'{rep.dynamic_jamming_number_definition2:.3f}',
                   coverage_2r=f"{out['coverage_2r']:.3f}", coverage_rho_dyn=f"{out['coverage_rho_dyn']:.3f}"),
            status('horizon', warn if out['horizon_infeasible'] else ok,
                   f"conflict degree {out['conflict_max_degree']} vs kappa(H) = {rep.kappa}",
                   conflict_max_degree=out['conflict_max_degree'], kappa=rep.kappa),
            status('cut_set', ok, f"{out['cut_demand']} drones to cross, >= {out['cut_min_clear_time_s']:.2f} s",
                   cut_demand=out['cut_demand'], cut_capacity_per_s=f"{out['cut_capacity_per_s']:.3f}"),
            status('progress', warn if out['outcome'] == 'deadlock' else ok, f"outcome {out['outcome']}",
                   progress_m=out['progress_m'], outcome=out['outcome']),
            status('odometry', err if out['stale'] else ok, f"stale drones {out['stale']}" if out['stale'] else 'fresh',
                   stale=out['stale']),
            status('controller', err if self.controller_state in ('missing', 'lost') else ok, self.controller_message,
                   state=self.controller_state),
        ]
        arr = DiagnosticArray(status=sts)
        arr.header.stamp = ns_to_stamp(out['t_ns'])
        return arr

    def _markers(self, x: np.ndarray, t_ns: int) -> MarkerArray:
        arr = MarkerArray()
        stamp = ns_to_stamp(t_ns)
        p = x[:, :3]
        for i in range(self.n):
            others = np.delete(np.arange(self.n), i)
            margin = float((np.linalg.norm(p[others] - p[i], axis=1) - self.r[others] - self.r[i]).min()) \
                if self.n > 1 else 10.0
            level = min(max(margin / max(float(self.r[i]), 1e-6), 0.0), 1.0)     # 0 touching .. 1 one radius free
            mk = Marker(ns='safety_spheres', id=i, type=Marker.SPHERE, action=Marker.ADD)
            mk.header.stamp, mk.header.frame_id = stamp, WORLD_FRAME
            mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = (float(v) for v in p[i])
            mk.pose.orientation.w = 1.0
            mk.scale.x = mk.scale.y = mk.scale.z = float(2 * self.r[i])
            mk.color = ColorRGBA(r=float(1.0 - level), g=float(level), b=0.2, a=0.35)
            arr.markers.append(mk)
        dom = self.scenario.domain
        mk = Marker(ns='airspace', id=0, action=Marker.ADD)
        mk.header.stamp, mk.header.frame_id = stamp, WORLD_FRAME
        mk.pose.orientation.w = 1.0
        mk.color = ColorRGBA(r=0.6, g=0.6, b=0.9, a=0.8)
        if dom.kind == 'sphere':
            mk.type = Marker.SPHERE
            mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = (float(v) for v in dom.center)
            mk.scale.x = mk.scale.y = mk.scale.z = float(2 * dom.radius)
            mk.color.a = 0.08
        else:
            mk.type = Marker.LINE_LIST
            mk.scale.x = 0.03
            lo, hi = dom.bounding_box
            corners = [np.array([a, b, c]) for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]
            for a in range(8):
                for b in range(a + 1, 8):
                    if np.count_nonzero(corners[a] != corners[b]) == 1:
                        mk.points += [Point(x=float(corners[a][0]), y=float(corners[a][1]), z=float(corners[a][2])),
                                      Point(x=float(corners[b][0]), y=float(corners[b][1]), z=float(corners[b][2]))]
        arr.markers.append(mk)
        targets = (self.coordination or {}).get('targets')
        if targets is not None and np.shape(targets) == (self.n, 3):
            for i, g in enumerate(np.asarray(targets, float)):   # where the coordination layer sends each drone
                mk = Marker(ns='intermediate_goals', id=i, type=Marker.SPHERE, action=Marker.ADD)
                mk.header.stamp, mk.header.frame_id = stamp, WORLD_FRAME
                mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = (float(v) for v in g)
                mk.pose.orientation.w = 1.0
                mk.scale.x = mk.scale.y = mk.scale.z = 0.15
                mk.color = ColorRGBA(r=1.0, g=0.8, b=0.1, a=0.9)
                arr.markers.append(mk)
        return arr


def main(argv=None) -> int:
    """Entry point of ``monitor``."""
    return run_node(Monitor, argv, 'monitor', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros monitor --ros-args -p scenario:=config/default.yaml -p use_sim_time:=true')


def entry():
    """Console-script entry."""
    raise SystemExit(main())
