"""``coordinator``: the 10 Hz joint-MPC coordinator (paper Section 3.2) as a ROS node.

Subscribes every drone's ``drone_<i>/odom`` and ``drone_<i>/goal`` (goals may change
while running, from transient-local and volatile publishers alike, and are taken when
:class:`..core.goals.GoalsInForce` accepts them, the monitor's check too; the scenario's goals
are published there, latched, at start), calls the
scenario's controller (:func:`..core.controller.make_controller`: the joint MPC of
:mod:`..core.mpc`) every control period of ROS time, and publishes each
drone's first input on ``drone_<i>/cmd_accel`` and the certified input sequence it belongs
to (that input, then the verified stop) on ``drone_<i>/cmd_plan`` (real time only: in lock-step the drones
step on ``cmd_accel``), the predicted plans on ``drone_<i>/plan``
(nav_msgs/Path), and its statistics: ``~/stats`` (JSON per tick),
``~/solve_time_ms``, ``~/status``, ``/diagnostics``. Names are relative and private (in the
default graph ``/drone_<i>/odom``, ``/coordinator/stats``, ...), so a namespace or a remap moves them.
The real-time timing policy (command lead, publish margin, solve deadline, ROS time from the
/clock messages) is :mod:`..core.timing`; this node does the I/O.

It commands nothing before it has every drone's state. A drone whose odometry is older
than the newest of the others by ``stale_timeout_s`` is reported (log and diagnostics ERROR) and kept in the problem
as a static obstacle at its last known position, never silently dropped. In lock-step
(``lockstep: true``, with ``sim_clock``) it solves once per clock tick, as soon as every
live drone's state for that tick has arrived, and then announces ``~/tick``; after its first tick
it plans tick k + 1 as soon as every drone's state of (k + 1) dt is in
(:func:`..core.timing.lockstep_step_complete`, the clock's own rule for advancing), without waiting
for that /clock message: the same inputs, so the same tick, one message hop sooner (while a drone
is missing, the clock's advance decides, as before). Never more than that one step ahead of /clock,
so a clock that died or hung stops the graph (the monitor's ``clock_stopped``) instead of leaving
every other node's ROS time behind a swarm that flies on.

Times that are stamped or compared are integer nanoseconds of ROS time: the odometry stamps, the
schedules sent (the prediction), the ticks (``k dt_ns``) and their commands (``k dt_ns + lead_ns``),
stale detection, the lock-step match of states to the clock (exact equality). Float seconds are
left for the logs and the statistics' seconds fields (beside which ``t_ns``, ``t_start_ns`` give the
same instants exactly).
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, Pose, PoseArray, PoseStamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.metrics import stale_drones
from ..core.controller import FALLBACKS, make_controller
from ..core.goals import GoalsInForce
from ..core.load import LoadMonitor
from ..core.prediction import NS_PER_S, braking_inputs, command_in_force, propagate, rollout
from ..core.setpoint import DelayEstimator, SetpointContract, schedule_errors, setpoint_settings
from ..core.timing import (ClockEstimate, CommandTiming, Tick, grid_phase_error_ns, lockstep_step_complete, ns_to_s, s_to_ns,
                           whole_periods)
from .common import (CLOCK_SUB, HEARTBEAT_PERIOD_S, HISTORY_PUB, LATCHED, MISSING_TOPIC, ODOM_LATEST, RELIABLE, WORLD_FRAME,
                     DiagnosticsRate, GraphNode, Param, ParameterError, base_frame, cmd_plan_topic, cmd_topic, declare_parameters,
                     drone_sim_counters, drone_sim_statuses, goal_topic, heard, input_plan_bytes, json_default, ns_to_stamp,
                     plan_topic, run_node, stamp_to_ns, subscribe_goal, subscribe_odom, take_goal, warn_without_clock)
from .rclpy_adapter import on_clock_message
from .swarm_config import SWARM_PARAMS, resolve_swarm

PARAMS = SWARM_PARAMS + [
    Param('lockstep', False, 'solve once per /clock tick when every state of that tick is in (with sim_clock lock-step)'),
    Param('stale_timeout_s', 0.5, 'odometry this much older [s of ROS time] than the newest of any drone marks a drone '
          'stale (static obstacle)',
          1e-3, 1e6),
    Param('publish_goals', True, 'publish the scenario goals on /drone_<i>/goal (latched) at start'),
    Param('publish_margin_s', -1.0, 'real time: a tick finished later than this before its commands take effect is '
          'not published (every drone then carries on along the previous certified plan, together) [s]; the slack '
          'the commands have to reach every drone (-1 = half a control period, at least 25 ms of wall time)', -1.0, 10.0),
    Param('command_lead_s', -1.0, 'real time: commands take effect this long after the tick [s], a whole number of '
          'control periods (the drones take commands stamped on the control grid only); the MPC starts from '
          'the state predicted for then (-1 = two control periods: one to solve, one to deliver)', -1.0, 10.0),
    Param('max_command_lead_s', -1.0, 'real time: when drones report commands that reached them late, the lead grows by '
          'one period up to this [s] (-1 = five control periods)', -1.0, 10.0),
    Param('drone_contract', 'auto', "what the drones do with commands (README, Connect your own drones): 'plan' (apply "
          "each at its stamp, follow cmd_plan, brake when none is in force: drone_sim) or 'setpoint' (apply the latest "
          'cmd_accel on receipt, late by up to latency_max_s, brake to rest after failsafe_timeout_s without one: '
          "autopilots; real time only; core/setpoint.py; plan-following drones are safe under it too); 'auto' "
          '(default): setpoint in real time, plan in lock-step (lock-step drones step on the command for their time)',
          choices=('auto', 'plan', 'setpoint')),
    Param('latency_max_s', 0.05, "setpoint drones: longest delay from a command's publication to its application [s]",
          0.0, 1.0),
    Param('failsafe_timeout_s', 0.3, 'setpoint drones: they brake to rest after this long without a command [s]',
          1e-3, 10.0),
    Param('publish_jitter_s', 0.01, 'setpoint drones: a tick published later than this after its publication time '
          '(its effective time less latency_max_s / 2) is withheld [s]', 0.0, 1.0),
]
SUMMARY = __doc__.split('\n\n')[0].replace('``', '')

REPUBLISH_AFTER_S = 0.05
"""Lock-step: a /clock repeating the last tick's time re-sends that tick's commands (lost-message insurance) only
once they went out this long ago [s of wall time]: a repeat sooner (the clock's heartbeat that came due during a
long tick) cannot mean that they were lost. Measured 2026-12-24, composed lock-step N = 100: 2.3 repeats a tick,
each of all 100 commands, ~6 % of the run."""

TIMER_PHASE_NS = 2_000_000
"""Setpoint drones: the control timer runs this long after each grid point [ns] (:meth:`Coordinator._align_timer`)."""
TIMER_PHASE_SLACK_NS = 10_000_000
"""... and is aligned again when its schedule is further off than this [ns]."""


class Coordinator(GraphNode):
    """The coordinator node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('coordinator', **kwargs)
        self.scenario, _ = resolve_swarm(self)
        p = declare_parameters(self, PARAMS[len(SWARM_PARAMS):])
        sc = self.scenario
        self.n, self.dt = sc.n, sc.dt
        self.lockstep = bool(p['lockstep'])
        self.stale_timeout_ns = s_to_ns(p['stale_timeout_s'])
        self.contract = None                          # setpoint drones: their contract (core/setpoint.py)
        if p['drone_contract'] == 'auto':
            p['drone_contract'] = 'plan' if self.lockstep else 'setpoint'
        if p['drone_contract'] == 'setpoint':
            if self.lockstep:
                raise ParameterError("parameter 'drone_contract' = setpoint: real time only (lock-step drones step on "
                                     'the command for their time)')
            try:
                self.contract = SetpointContract(p['latency_max_s'], p['failsafe_timeout_s'], p['publish_jitter_s'])
            except ValueError as exc:
                raise ParameterError(f'parameter {exc}') from None
            if p['command_lead_s'] < 0:
                p['command_lead_s'] = self.dt              # one period: published L / 2 before it, due before the next tick
        if p['command_lead_s'] >= 0 and whole_periods(p['command_lead_s'], self.dt) is None:
            raise ParameterError(f"parameter 'command_lead_s' = {p['command_lead_s']:g}: must be a whole number of control "
                                 f"periods ({self.dt:g} s): the drones take commands stamped on the control grid only")
        try:
            self.timing = CommandTiming(self.dt, lockstep=self.lockstep, command_lead_s=p['command_lead_s'],
                                        publish_margin_s=p['publish_margin_s'], max_command_lead_s=p['max_command_lead_s'])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.dt_ns = self.timing.dt_ns                        # the control grid [ns]
        self.sent: list[list] = [[] for _ in range(sc.n)]   # (t_effective [ns], inputs (K, 3), dt [ns]) per drone
        self.late_ticks = 0
        self.coordination_mode = None                 # the layer's last mode and failed searches (log lines)
        self.coordination_failed_logged = 0
        self.load = None if self.lockstep else LoadMonitor(self.dt)   # real time: is this node keeping up? (core/load.py)
        self.deadlines_seen = 0
        self.contract_warned: set[str] = set()        # drones named for declaring a contract we do not run
        if self.contract is None:
            self.controller = make_controller(sc)
        else:
            self.controller = make_controller(sc, **setpoint_settings(sc, self.contract))
            self.controller.safety_filter.configure(self.contract)
            self.delta_ns = s_to_ns(self.contract.switch_offset_max_s())
            self.delays = [DelayEstimator(sc.v_max) for _ in range(sc.n)]   # measured from the odometry
            self.delay_warned = 0.0
        self.goals_in_force = GoalsInForce.for_scenario(sc)   # the goals the MPC steers to: checked as the monitor does
        self.goals = self.goals_in_force.goals                 # (N, 3) [m; world], changed in place
        self.states = [None] * self.n              # latest (stamp [ns], state) per drone
        self.tick = 0
        self.last_tick_ns: int | None = None       # ROS time of the last tick [ns] (lock-step: of its /clock)
        self.last_tick_k: int | None = None        # real time: index of the last tick begun (its send may wait)
        self.last_cmds: list | None = None
        self.last_sent_wall = -math.inf                # time.monotonic() [s] when the last tick's commands went out
        self.clock_ns: int | None = None               # lock-step: no tick before the first /clock
        self.t_start_ns: int | None = None
        self.stale_reported: set[int] = set()
        self.cmd_pubs = [self.create_publisher(AccelStamped, cmd_topic(i), RELIABLE) for i in range(self.n)]
        self.cmd_plan_pubs = [self.create_publisher(MultiDOFJointTrajectory, cmd_plan_topic(i), RELIABLE)
                              for i in range(self.n)]
        self.plan_pubs = [self.create_publisher(Path, plan_topic(i), 10) for i in range(self.n)]
        self.goal_pubs = [self.create_publisher(PoseStamped, goal_topic(i), LATCHED) for i in range(self.n)]
        self.stats_pub = self.create_publisher(String, '~/stats', HISTORY_PUB)
        self.intermediate_pub = self.create_publisher(PoseArray, '~/intermediate_goals', 10)
        self.status_pub = self.create_publisher(String, '~/status', 10)
        self.time_pub = self.create_publisher(Float64, '~/solve_time_ms', 10)
        self.tick_pub = self.create_publisher(Header, '~/tick', RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.diag_rate = DiagnosticsRate()
        for i in range(self.n):
            subscribe_odom(self, i, self.on_odom, ODOM_LATEST if not self.lockstep else RELIABLE)
            subscribe_goal(self, i, self.on_goal)
        if p['publish_goals']:
            for i in range(self.n):
                self.goal_pubs[i].publish(self._goal_msg(self.goals[i]))
        self.missing: set[int] = set()
        self.clock_estimate = ClockEstimate()              # ROS time from the /clock messages' publication times
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        if self.lockstep:
            on_clock_message(self, self.on_clock, CLOCK_SUB)
            self.create_subscription(String, MISSING_TOPIC, self.on_missing, LATCHED)
            if sc.coordination.enabled:                   # only the coordination layer searches inside a tick
                self.heartbeat_pub = self.create_publisher(Header, '~/heartbeat', 10)
                self._heartbeat_stop = threading.Event()
                threading.Thread(target=self._heartbeat, name='coordinator-heartbeat', daemon=True).start()
        else:
            if self.use_sim_time:
                self.create_subscription(Clock, '/clock', self.on_clock_seen, CLOCK_SUB)
            self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 100)
            self.control_timer = None
            self.timer_realigned = 0
            if self.contract is None:
                self.create_timer(self.dt, self.on_timer)
            else:
                self._align_timer()
        warn_without_clock(self, self.diag_pub, 'coordinator/clock')
        self.get_logger().info(f'{self.n} drones, {sc.domain.kind}, H = {sc.mpc.horizon}, solver {sc.mpc.solver}, '
                               f'{"lock-step" if self.lockstep else f"every {self.dt:g} s"}')

    def _heartbeat(self) -> None:
        """Lock-step, a thread of its own: while the controller is inside a tick's budgeted search (ROS time waits for
        the tick), a Header on ``~/heartbeat`` every HEARTBEAT_PERIOD_S of wall time, stamped with the last tick's
        time, so the monitor does not take the search's silence for a lost coordinator (a search of more than 3 s
        ended runs as ``controller_lost``). Only during the search: a solver that hangs elsewhere stays detected.
        """
        while not self._heartbeat_stop.wait(HEARTBEAT_PERIOD_S):
            if not self.controller.searching:
                continue
            msg = Header(stamp=ns_to_stamp(self.last_tick_ns or 0), frame_id='searching')
            try:
                self.heartbeat_pub.publish(msg)
            except Exception:                                # noqa: BLE001 -- the node is being destroyed
                return

    def destroy_node(self):
        """Stop the heartbeat thread, then destroy the node."""
        stop = getattr(self, '_heartbeat_stop', None)
        if stop is not None:
            stop.set()
        return super().destroy_node()

    # -- inputs ----------------------------------------------------------------------------------
    def _goal_msg(self, g) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = WORLD_FRAME
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in g)
        msg.pose.orientation.w = 1.0
        return msg

    def on_clock_seen(self, msg: Clock, info) -> None:
        """Real time on a simulated clock: remember when (the publisher's system time, from the DDS
        source timestamp) which ROS time was published, for :meth:`ros_now_ns`.
        """
        self.clock_estimate.add(info['source_timestamp'], stamp_to_ns(msg.clock))

    def ros_now_ns(self) -> int:
        """ROS time now [ns], also in the middle of a long callback.

        With ``use_sim_time`` the node's clock only moves when the executor takes a /clock
        message, which it cannot do while this node is solving, and takes late when the
        machine is busy; so ROS time is extrapolated from the /clock messages' publication
        times (:class:`..core.timing.ClockEstimate`). A latency estimate for the late-tick check
        and the tick time only, never a timer: every decision stays on ROS time.
        """
        now = self.get_clock().now().nanoseconds
        estimate = self.clock_estimate.now_ns(time.time_ns()) if self.use_sim_time else None
        return now if estimate is None else max(now, estimate)

    def on_odom(self, i: int, t: int, x: np.ndarray) -> None:
        """Store drone i's state x (position, velocity) [m, m/s] stamped t [ns]; in lock-step, try the tick."""
        if not np.all(np.isfinite(x)):
            self.get_logger().error(f'drone {i}: non-finite odometry ignored', throttle_duration_sec=1.0)
            return
        self.states[i] = (t, x)
        if self.lockstep:
            self._maybe_lockstep_tick()
        elif self.contract is not None:
            self._measure_delay(i, t, x)

    def _measure_delay(self, i: int, t: int, x: np.ndarray) -> None:
        """Setpoint drones: the delay of drone i's last command, from its odometry (:class:`..core.setpoint.
        DelayEstimator`); one above ``latency_max_s`` (plus 2 ms) is outside what is certified: ERROR, log and
        /diagnostics.
        """
        delay = self.delays[i].odometry(t, x[3:])
        limit = self.contract.latency_max_s + 0.002
        if delay is None or delay <= limit:
            return
        worst = max(d.max_s for d in self.delays)
        self.get_logger().error(f'drone {i}: a command took effect {delay * 1e3:.1f} ms after it was published, more '
                                f'than latency_max_s = {self.contract.latency_max_s * 1e3:.0f} ms: separation is not '
                                f'certified for it (largest measured {worst * 1e3:.1f} ms)', throttle_duration_sec=2.0)
        if time.monotonic() - self.delay_warned >= 1.0:
            self.delay_warned = time.monotonic()
            st = DiagnosticStatus(name='coordinator/latency', hardware_id='joint_mpc', level=DiagnosticStatus.ERROR,
                                  message=f'measured command delay {delay * 1e3:.1f} ms > latency_max_s '
                                          f'{self.contract.latency_max_s * 1e3:.0f} ms',
                                  values=[KeyValue(key='drone', value=str(i)),
                                          KeyValue(key='delay_ms', value=f'{delay * 1e3:.1f}'),
                                          KeyValue(key='largest_ms', value=f'{worst * 1e3:.1f}')])
            arr = DiagnosticArray(status=[st])
            arr.header.stamp = ns_to_stamp(t)
            self.diag_pub.publish(arr)

    def on_goal(self, i: int, g: np.ndarray, frame: str) -> None:
        """A goal [m] for drone i, taken when :class:`..core.goals.GoalsInForce` accepts it (else logged and
        reported as a WARN ``coordinator/goals`` on /diagnostics); a taken one is republished on the latched
        goal topic, so a node that joins later (a monitor, a recorder) gets the goal in force.
        """
        if take_goal(self, self.goals_in_force, i, g, frame, self.diag_pub, 'coordinator/goals'):
            self.goal_pubs[i].publish(self._goal_msg(self.goals[i]))

    def on_clock(self, msg: Clock) -> None:
        """Lock-step: a clock tick (or heartbeat) arrived."""
        self.clock_ns = stamp_to_ns(msg.clock)
        if self.clock_ns == self.last_tick_ns and self.last_cmds:
            if time.monotonic() - self.last_sent_wall < REPUBLISH_AFTER_S:
                return                                     # just sent: the repeat is the clock's heartbeat, no loss
            for pub, m in zip(self.cmd_pubs, self.last_cmds):        # heartbeat: repeat (drones ignore duplicates)
                if m is not None:
                    pub.publish(m)
            self.tick_pub.publish(Header(stamp=ns_to_stamp(self.last_tick_ns), frame_id=WORLD_FRAME))
            return
        self._maybe_lockstep_tick()

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Real time: a drone reporting more late commands makes the commands take effect one period later
        (:meth:`..core.timing.CommandTiming.report_late_commands`: up to ``max_command_lead_s``, the publish
        margin growing with it). Only ``late_commands`` count: the drones' ``foreign_commands`` (commands not
        from this node's stream, :mod:`..core.commands`) say nothing about its timing.
        """
        if self.contract is None:
            self._check_declared_contracts(msg)
        late = {name: counts.get('late_commands', 0) for name, counts in drone_sim_counters(msg).items()}
        grown = self.timing.report_late_commands(late, self.clock_estimate.rate)
        total = self.timing.late_commands_total
        if grown == 'grown':
            self.get_logger().warning(f'drones report {total} commands that reached them late; '
                                      f'commands now take effect {self.timing.lead_s:.2f} s after the tick')
        elif grown == 'at_max':
            self.get_logger().error(f'drones report {total} late commands at the longest lead '
                                    f'({self.timing.lead_s:.2f} s): they follow different plans, separation is not certified',
                                    throttle_duration_sec=5.0)

    def _check_declared_contracts(self, msg: DiagnosticArray) -> None:
        """Plan contract: a drone whose ``drone_<i>/sim`` status declares ``contract: setpoint`` applies commands on
        receipt, which the plan contract's certificates do not cover; name it once (ERROR). (Plan-following drones
        under the setpoint contract are safe: nothing to say.)
        """
        for st in drone_sim_statuses(msg):
            if st.name in self.contract_warned:
                continue
            if any(kv.key == 'contract' and kv.value == 'setpoint' for kv in st.values):
                self.contract_warned.add(st.name)
                self.get_logger().error(f'{st.name} declares contract setpoint, but drone_contract is plan: its commands '
                                        'are not certified for a drone that applies them on receipt (drone_contract:='
                                        'setpoint, or auto in real time)')

    def on_missing(self, msg: String) -> None:
        """Lock-step: the drones the clock no longer waits for (they are frozen obstacles until back)."""
        try:
            self.missing = {int(i) for i in json.loads(msg.data)}
        except (ValueError, TypeError):
            return
        self._maybe_lockstep_tick()

    def on_timer(self) -> None:
        """Real time: one control tick every dt of ROS time, on the grid t = k dt the simulators step on."""
        if self.contract is not None:
            self._check_timer_phase()
        k = self.timing.tick_index(self.ros_now_ns())      # the tick of now, not of the last /clock taken
        if self.last_tick_k is not None and k <= self.last_tick_k:
            return
        if any(s is None for s in self.states):
            missing = [i for i, s in enumerate(self.states) if s is None]
            self.get_logger().warning(f'waiting for odometry of drones {missing}', throttle_duration_sec=2.0)
            return
        # Taken now, not when sent: for setpoint drones the send waits (L / 2 before the effective time, a period or
        # more ahead), and a second timer call within the same period (a late call and its catch-up) would otherwise
        # plan tick k again and send the drones a second, different command for one time (seen 2026-12-24: the
        # drones dropped it as foreign).
        self.last_tick_k = k
        self._control(self.timing.tick(k))

    def _maybe_lockstep_tick(self) -> None:
        t = self.clock_ns
        if t is None:
            return
        if t == self.last_tick_ns:
            # The step the clock advances to next, complete with every drone (with one missing, the clock decides).
            # One step ahead of /clock at most: a clock that hung stops the graph, and the monitor says so.
            nxt = t + self.dt_ns
            if lockstep_step_complete([None if s is None else s[0] for s in self.states], (), nxt):
                t = nxt
        if self.last_tick_ns is not None and t <= self.last_tick_ns:
            return
        if any(s is None for s in self.states):
            return
        fresh = [s[0] == t for s in self.states]
        gone = [i in self.missing or t - s[0] > self.stale_timeout_ns for i, s in enumerate(self.states)]
        if all(f or g for f, g in zip(fresh, gone)):
            self._control(self.timing.tick_at(t))

    # -- the tick ------------------------------------------------------------------------------------
    def _control(self, tick: Tick) -> None:
        t = tick.t_s                                          # [s]: for the logs
        t_ns, eff_ns = tick.stamp_ns, tick.effective_ns
        stamps = np.array([s[0] for s in self.states], dtype=np.int64)
        newest = int(stamps.max())
        stale = stale_drones(stamps, self.stale_timeout_ns) | np.array(
            [i in self.missing and t_ns > s[0] for i, s in enumerate(self.states)])
        if t_ns - newest > self.stale_timeout_ns:
            self.get_logger().warning(f'tick at t = {t:.2f} s: the newest odometry is {ns_to_s(t_ns - newest):.2f} s old '
                                      '(this node is behind, or every drone is silent); predicting along the sent plans',
                                      throttle_duration_sec=2.0)
        if self.timing.lead_ns > 0:
            x = np.array([s[1] if stale[i] else propagate(s[1], s[0], eff_ns, self.sent[i], self.dt_ns, self.scenario.u_max)
                          for i, s in enumerate(self.states)])
        else:
            x = np.array([s[1] for s in self.states])
        for i in np.flatnonzero(stale):
            if i not in self.stale_reported:
                age = ns_to_s(t_ns - self.states[i][0])
                self.get_logger().error(f'drone {i}: odometry stale or missing ({age:.2f} s old); '
                                        'kept as a static obstacle at its last position')
                self.stale_reported.add(int(i))
        for i in list(self.stale_reported):
            if not stale[i]:
                self.get_logger().info(f'drone {i}: odometry back')
                self.stale_reported.discard(i)
        # Real time: the optional work of the tick (the braking QP that certifies a new plan) stops at the solve
        # deadline; the verified backup goes out on time instead (the same motion a withheld tick leaves the drones to).
        deadline = None
        if self.timing.lead_ns > 0:
            deadline = self.timing.solve_deadline(tick, self.ros_now_ns(), time.perf_counter(), self.clock_estimate.rate)
        if self.contract is not None:
            self._setpoint_context(x, eff_ns)
        try:
            res = self.controller.solve(x, self.goals, frozen=stale, deadline_s=deadline)
        except ValueError as exc:
            self.get_logger().error(f'tick at t = {t:.2f} s skipped: {exc}', throttle_duration_sec=1.0)
            return
        now_ns = self.ros_now_ns()
        if self.contract is None:
            self._send(tick, res, stale, self.timing.withheld(tick, now_ns, self.clock_estimate.rate), now_ns)
            return
        # Setpoint drones apply a command on receipt: publish it L / 2 before it is due (core/setpoint.py), not sooner.
        at_ns = eff_ns - s_to_ns(self.contract.publish_lead_s())
        if not res.verified:
            # No certified command: send none, so that every drone keeps flying its last certificate (the command it
            # holds, then its failsafe), which was certified together with the others'.
            self.get_logger().error(f'tick at t = {tick.t_s:.2f} s: no certified command ({res.message}); none sent, the '
                                    'drones fly their last certificates', throttle_duration_sec=1.0)
            self._send(tick, res, stale, True, now_ns, quiet=True)
            return
        by_ns = at_ns + s_to_ns(self.contract.publish_jitter_s)

        def send():
            t = self.ros_now_ns()
            self._send(tick, res, stale, t > by_ns, t)
        if now_ns >= at_ns:
            send()
        else:
            self._once(at_ns - now_ns, send)

    def _once(self, delay_ns: int, callback) -> None:
        """Call ``callback`` once, ``delay_ns`` [ns of ROS time] from now (a timer that removes itself)."""
        def fire():
            timer.cancel()
            self.destroy_timer(timer)
            callback()
        timer = self.create_timer(delay_ns * 1e-9, fire)

    def _align_timer(self) -> None:
        """Setpoint drones: start the control timer 2 ms after a point of the control grid, so that each tick runs
        right after its stamp k dt and its publication, L / 2 before k dt + lead, is still ahead (a timer started at
        any phase could run a tick up to a period after its stamp, past that time). The start itself can run late on a
        busy machine (measured: once in ten runs beside two busy loops, every tick of the run was then withheld), so
        :meth:`_check_timer_phase` checks the timer's schedule every tick and aligns it again when it is off.
        """
        if self.control_timer is not None:
            self.control_timer.cancel()
            self.destroy_timer(self.control_timer)
            self.control_timer = None

        def start():
            self.control_timer = self.create_timer(self.dt, self.on_timer)
            self.on_timer()
        self._once(self.dt_ns - self.ros_now_ns() % self.dt_ns + TIMER_PHASE_NS, start)

    def _check_timer_phase(self) -> None:
        """Setpoint drones: the control timer's next call should fall TIMER_PHASE_NS after a grid point; when its
        schedule is off by more than TIMER_PHASE_SLACK_NS (it was started late), align it again (logged).
        """
        if self.control_timer is None:
            return
        off = grid_phase_error_ns(self.ros_now_ns() + int(self.control_timer.time_until_next_call() or 0), self.dt_ns,
                                  TIMER_PHASE_NS)
        if off > TIMER_PHASE_SLACK_NS:
            self.timer_realigned += 1
            self.get_logger().warning(f'control timer {off / 1e6:.1f} ms off the grid (started late); aligning it again '
                                      f'({self.timer_realigned} so far)', throttle_duration_sec=1.0)
            self._align_timer()

    def _setpoint_context(self, x: np.ndarray, eff_ns: int) -> None:
        """Setpoint drones: tell the safety filter the input each drone holds until t_e and the error bounds of the
        predicted states (:func:`..core.setpoint.schedule_errors`, from the commands sent and the odometry stamps).
        """
        u = self.scenario.u_max
        in_force, dp, dv = np.zeros((self.n, 3)), np.zeros(self.n), np.zeros(self.n)
        for i, (stamp, _) in enumerate(self.states):
            held, dp[i], dv[i] = schedule_errors(self.sent[i], stamp, eff_ns, self.dt_ns, self.delta_ns, u)
            in_force[i] = held if held is not None else braking_inputs(x[i, 3:], u, self.dt)[0]
        self.controller.safety_filter.set_context(in_force, dp, dv)

    def _send(self, tick: Tick, res, stale, late: bool, now_ns: int, quiet: bool = False) -> None:
        """Publish a tick's commands (or withhold them all when ``late``), its plans and its statistics; ``quiet``:
        the caller said why it withholds.
        """
        t, t_eff, t_ns, eff_ns = tick.t_s, tick.effective_s, tick.stamp_ns, tick.effective_ns
        if late and not quiet:
            # Too late to reach every drone before it takes effect: publish nothing, so that all drones carry on
            # along the previous certified plan together (a plan some drones got and others not is no plan).
            self.late_ticks += 1
            self.get_logger().warning(f'tick at t = {t:.2f} s finished {ns_to_s(now_ns - t_ns):.3f} s after it '
                                      'started, too late '
                                      f'for t = {t_eff:.2f} s ({self.late_ticks} late ticks); not published, the drones '
                                      'follow the previous certified plan', throttle_duration_sec=1.0)
        stamp = ns_to_stamp(eff_ns)
        cmds = []
        # the states along the sequences to rest (N, K + 1, 6), from the predicted state the tick planned from
        planned = None if self.lockstep or late else rollout(res.plan_states[:, 0], res.backup_inputs, self.dt)
        for i in range(self.n):
            if stale[i] or late:
                cmds.append(None)
                continue
            if not self.lockstep:                          # in lock-step the drones step on cmd_accel alone
                backup = res.backup_inputs[i]
                self.sent[i] = ([c for c in self.sent[i] if c[0] + len(c[1]) * c[2] > t_ns - 2 * NS_PER_S]
                                + [(eff_ns, backup.copy(), self.dt_ns)])
                self.cmd_plan_pubs[i].publish(input_plan_bytes(eff_ns, backup, self.dt_ns, base_frame(i), states=planned[i]))
                if self.contract is not None:
                    before = command_in_force(self.sent[i][:-1], eff_ns - 1)
                    self.delays[i].publish(now_ns, before, res.u0[i])
            m = AccelStamped()
            m.header.stamp = stamp
            m.header.frame_id = WORLD_FRAME
            m.accel.linear.x, m.accel.linear.y, m.accel.linear.z = (float(v) for v in res.u0[i])
            self.cmd_pubs[i].publish(m)
            cmds.append(m)
        self.last_cmds = cmds
        self.last_sent_wall = time.monotonic()
        self.last_tick_ns = t_ns
        self.tick_pub.publish(Header(stamp=ns_to_stamp(t_ns), frame_id=WORLD_FRAME))
        self.tick += 1
        self._publish_plans(res, eff_ns)
        self._publish_stats(res, tick, stale, published=not late)

    def _record_load(self, res, tick: Tick, published: bool) -> bool:
        """Real time: count the tick in the load verdict (core/load.py: skipped, withheld, cut short by its deadline)
        and say so when it changes (ERROR: overloaded, INFO: keeping up again); whether overloaded now.
        """
        if self.load is None:
            return False
        deadlines = int(self.controller.counters['deadline'])
        change = self.load.record(tick.index, withheld=not published and res.verified,
                                  cut_short=deadlines > self.deadlines_seen, solve_s=res.solve_time_s)
        self.deadlines_seen = deadlines
        if change == 'overloaded':
            self.get_logger().error(f'overloaded: {self.load.message()}; the drones fly certified plans, but late ones '
                                    '(give this node a core of its own, or lower the rate)')
        elif change == 'recovered':
            self.get_logger().info(f'keeping up again: {self.load.message()}')
        return self.load.overloaded

    def _publish_plans(self, res, t_ns: int) -> None:
        for i in range(self.n):
            if not heard(self.plan_pubs[i]):
                continue
            path = Path()
            path.header.stamp = ns_to_stamp(t_ns)
            path.header.frame_id = WORLD_FRAME
            for h, xs in enumerate(res.plan_states[i]):
                ps = PoseStamped()
                ps.header.stamp = ns_to_stamp(t_ns + h * self.dt_ns)
                ps.header.frame_id = WORLD_FRAME
                ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in xs[:3])
                ps.pose.orientation.w = 1.0
                path.poses.append(ps)
            self.plan_pubs[i].publish(path)

    def _log_coordination(self, c: dict) -> None:
        """One log line per change of the coordination layer's mode: a search begun (real time), a plan taken (its
        steps and search time), a plan flown, a search without a plan (with the layer's reason).
        """
        mode, last = c['mode'], self.coordination_mode
        failed = c['failed_plans']
        self.coordination_mode = mode
        log = self.get_logger()
        if failed > self.coordination_failed_logged:
            self.coordination_failed_logged = failed
            log.warning(f"coordination: no joint plan ({failed} so far): {c['reason']}")
        if mode == last:
            return
        if mode == 'planning':
            log.info('coordination: the swarm stalled; searching a joint plan (the MPC steers to the goals meanwhile)')
        elif mode == 'executing':
            log.info(f"coordination: flying a joint plan of {c['steps']} steps (plan {c['plans']}, searched in "
                     f"{c['plan_s']:.2f} s)")
        elif mode == 'released':
            log.info('coordination: the plan is flown; the MPC alone takes the drones to their goals')

    def _publish_stats(self, res, tick: Tick, stale, published: bool = True) -> None:
        if self.t_start_ns is None:
            self.t_start_ns = tick.stamp_ns
        t = tick.t_s
        overloaded = self._record_load(res, tick, published)
        stats = {'tick': self.tick, 't': t, 't_start': ns_to_s(self.t_start_ns), 't_effective': tick.effective_s,
                 't_ns': tick.stamp_ns, 't_start_ns': self.t_start_ns,
                 'command_lead_s': self.timing.lead_s, 'status': res.status,
                 'fallback': res.fallback, 'verified': res.verified,
                 'solver_status': res.solver_status, 'solve_time_ms': res.solve_time_s * 1000.0,
                 'iterations': res.iterations, 'pairs_kept': res.pairs_kept,
                 'min_predicted_margin_m': res.min_predicted_margin_m,
                 'fallbacks_total': int(sum(self.controller.counters[k] for k in FALLBACKS)),
                 'infeasible_streak': self.controller.infeasible_streak, 'late_ticks': self.late_ticks, 'published': published,
                 'deadline_skips': int(self.controller.counters['deadline']),
                 'stale': [int(i) for i in np.flatnonzero(stale)],
                 'measured_delay_max_ms': (max(d.max_s for d in self.delays) * 1e3 if self.contract is not None
                                           else None),
                 'overloaded': overloaded,
                 'coordination': res.coordination,       # the layer's mode, plan clock, goals (None without one)
                 # the robust controller's nominal swarm after this tick, which the run is judged on (else None)
                 'judged_states': getattr(self.controller, 'judged_states', None),
                 'u0': res.u0}
        self.stats_pub.publish(String(data=json.dumps(stats, default=json_default)))
        if res.coordination is not None:
            self._log_coordination(res.coordination)
        if res.coordination is not None and heard(self.intermediate_pub):
            self.intermediate_pub.publish(_pose_array(res.coordination['targets'], tick.stamp_ns))
        if heard(self.status_pub):
            self.status_pub.publish(String(data=res.status))
        if heard(self.time_pub):
            self.time_pub.publish(Float64(data=float(res.solve_time_s * 1000.0)))
        if stats['stale'] or not res.verified:
            level = DiagnosticStatus.ERROR
        elif res.fallback or stats['overloaded']:
            level = DiagnosticStatus.WARN
        else:
            level = DiagnosticStatus.OK
        if not self.diag_rate.due(t, (level, tuple(stats['stale']), stats['overloaded'])):
            return
        st = DiagnosticStatus(name='coordinator', hardware_id='joint_mpc', level=level)
        st.message = (f'stale drones {stats["stale"]}' if stats['stale'] else
                      f'overloaded: {self.load.message()}' if stats['overloaded'] else res.message)
        st.values = [KeyValue(key=k, value=str(stats[k])) for k in
                     ('tick', 'status', 'fallback', 'solve_time_ms', 'fallbacks_total', 'infeasible_streak', 'stale',
                      'overloaded')]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = ns_to_stamp(tick.stamp_ns)
        self.diag_pub.publish(arr)


def _pose_array(points, stamp_ns: int) -> PoseArray:
    """Positions (N, 3) [m; world] as a geometry_msgs/PoseArray stamped ``stamp_ns`` [ns]."""
    msg = PoseArray()
    msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp_ns), WORLD_FRAME
    for x in np.asarray(points, float).reshape(-1, 3):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in x)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def main(argv=None) -> int:
    """Entry point of ``coordinator``."""
    return run_node(Coordinator, argv, 'coordinator', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros coordinator --ros-args -p scenario:=config/default.yaml -p use_sim_time:=true')


def entry():
    """Console-script entry."""
    raise SystemExit(main())

