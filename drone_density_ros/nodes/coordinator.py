"""``coordinator``: the 10 Hz joint-MPC coordinator (paper Section 3.2) as a ROS node.

Subscribes every drone's ``/drone_<i>/odom`` and ``/drone_<i>/goal`` (goals may change
while running; the scenario's goals are published there, latched, at start), solves the
joint MPC of :mod:`..core.mpc` every control period of ROS time, and publishes each
drone's first input on ``/drone_<i>/cmd_accel`` and the certified input sequence it belongs
to (that input, then the verified stop) on ``/drone_<i>/cmd_plan`` (real time only: in lock-step the drones
step on ``cmd_accel``), the predicted plans on ``/drone_<i>/plan``
(nav_msgs/Path), and its statistics: ``/coordinator/stats`` (JSON per tick),
``/coordinator/solve_time_ms``, ``/coordinator/status``, ``/diagnostics``.

It commands nothing before it has every drone's state. A drone whose odometry is older
than the newest of the others by ``stale_timeout_s`` is reported (log and diagnostics ERROR) and kept in the problem
as a static obstacle at its last known position, never silently dropped. In lock-step
(``lockstep: true``, with ``sim_clock``) it solves once per clock tick, as soon as every
live drone's state for that tick has arrived, and then announces ``/coordinator/tick``.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, PoseStamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.metrics import stale_drones
from ..core.mpc import FALLBACKS, JointMPC
from ..core.prediction import propagate
from .common import (CLOCK_SUB, HISTORY_PUB, LATCHED, ODOM_LATEST, RELIABLE, WORLD_FRAME, DiagnosticsRate, GraphNode, Param,
                     ParameterError, base_frame, cmd_plan_topic, cmd_topic, declare_parameters, drone_sim_counters, goal_topic,
                     heard, input_plan_msg, json_default, plan_topic, run_node, s_to_stamp, stamp_to_s, subscribe_odom)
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
    Param('command_lead_s', -1.0, 'real time: commands take effect this long after the tick [s]; the MPC starts from '
          'the state predicted for then (-1 = two control periods: one to solve, one to deliver)', -1.0, 10.0),
    Param('max_command_lead_s', -1.0, 'real time: when drones report commands that reached them late, the lead grows by '
          'one period up to this [s] (-1 = five control periods)', -1.0, 10.0),
]
SUMMARY = __doc__.split('\n\n')[0].replace('``', '')

DELIVERY_WALL_S = 0.025
"""Real time: the wall time [s] the default publish margin leaves at least for commands to reach the drones."""

PUBLISH_RESERVE = 0.15
"""Real time: the part of a control period kept for publishing a tick's commands after the solve."""


class Coordinator(GraphNode):
    """The coordinator node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('coordinator', **kwargs)
        self.scenario, _ = resolve_swarm(self)
        p = declare_parameters(self, PARAMS[len(SWARM_PARAMS):])
        sc = self.scenario
        self.n, self.dt = sc.n, sc.dt
        self.lockstep = bool(p['lockstep'])
        self.stale_timeout = p['stale_timeout_s']
        self.lead = 0.0 if self.lockstep else (2 * self.dt if p['command_lead_s'] < 0 else p['command_lead_s'])
        self.margin_fixed = p['publish_margin_s'] >= 0       # else: half a period, at least DELIVERY_WALL_S of wall time
        self.publish_margin = p['publish_margin_s'] if self.margin_fixed else 0.5 * self.dt
        self.max_lead = max(self.lead, 5 * self.dt if p['max_command_lead_s'] < 0 else p['max_command_lead_s'])
        self.drone_late: dict[str, int] = {}       # late commands each drone reported (its /diagnostics)
        if not self.lockstep and self.publish_margin >= self.lead:
            raise ParameterError(f"parameter 'publish_margin_s' = {self.publish_margin:g}: must be below the command lead "
                                 f"({self.lead:g} s), or no tick could ever be published")
        self.sent: list[list] = [[] for _ in range(sc.n)]   # (t_effective, inputs (K, 3), dt) per drone: the prediction
        self.late_ticks = 0
        self.mpc = JointMPC.from_scenario(sc)
        self.goals = sc.goals.copy()
        self.states = [None] * self.n              # latest (stamp [s], state) per drone
        self.tick = 0
        self.last_tick_t: float | None = None
        self.last_cmds: list | None = None
        self.clock_t: float | None = None              # lock-step: no tick before the first /clock
        self.t_start: float | None = None
        self.stale_reported: set[int] = set()
        self.cmd_pubs = [self.create_publisher(AccelStamped, cmd_topic(i), RELIABLE) for i in range(self.n)]
        self.cmd_plan_pubs = [self.create_publisher(MultiDOFJointTrajectory, cmd_plan_topic(i), RELIABLE)
                              for i in range(self.n)]
        self.plan_pubs = [self.create_publisher(Path, plan_topic(i), 10) for i in range(self.n)]
        self.goal_pubs = [self.create_publisher(PoseStamped, goal_topic(i), LATCHED) for i in range(self.n)]
        self.stats_pub = self.create_publisher(String, '/coordinator/stats', HISTORY_PUB)
        self.status_pub = self.create_publisher(String, '/coordinator/status', 10)
        self.time_pub = self.create_publisher(Float64, '/coordinator/solve_time_ms', 10)
        self.tick_pub = self.create_publisher(Header, '/coordinator/tick', RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.diag_rate = DiagnosticsRate()
        for i in range(self.n):
            subscribe_odom(self, i, self.on_odom, ODOM_LATEST if not self.lockstep else RELIABLE)
            self.create_subscription(PoseStamped, goal_topic(i), lambda m, i=i: self.on_goal(i, m), LATCHED)
        if p['publish_goals']:
            for i in range(self.n):
                self.goal_pubs[i].publish(self._goal_msg(self.goals[i]))
        self.missing: set[int] = set()
        self.clock_seen: list[tuple[float, float]] = []   # (publication system time [s], ROS time [s]) of /clock
        self.clock_rate = 1.0                              # ROS seconds per wall second (from /clock, when simulated)
        self._clock_fit_of = None                          # the /clock sample the fit below was made with
        self._clock_fit: tuple = (0.0, None, 0.0)          # (ROS time [s], its system time [s] or None, rate)
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        if self.lockstep:
            self.create_subscription(Clock, '/clock', self.on_clock, CLOCK_SUB)
            self.create_subscription(String, '/sim_clock/missing', self.on_missing, LATCHED)
        else:
            if self.use_sim_time:
                self.create_subscription(Clock, '/clock', self.on_clock_seen, CLOCK_SUB)
            self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 100)
            self.create_timer(self.dt, self.on_timer)
        self.get_logger().info(f'{self.n} drones, {sc.domain.kind}, H = {sc.mpc.horizon}, solver {sc.mpc.solver}, '
                               f'{"lock-step" if self.lockstep else f"every {self.dt:g} s"}')

    # -- inputs ----------------------------------------------------------------------------------
    def now_s(self) -> float:
        """Current ROS time [s]."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _goal_msg(self, g) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = s_to_stamp(self.now_s())
        msg.header.frame_id = WORLD_FRAME
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in g)
        msg.pose.orientation.w = 1.0
        return msg

    def _margin(self) -> float:
        """The publish margin in force [s of ROS time]: the parameter (or the grown value) as it is; by default
        half a control period but at least ``DELIVERY_WALL_S`` of wall time at the clock's rate (delivery to
        the drones takes wall time: at 4x real time half a period is 12.5 ms, which separate processes on a
        loaded machine miss), and always a quarter period short of the command lead.
        """
        if self.margin_fixed:
            return self.publish_margin
        return min(max(self.publish_margin, DELIVERY_WALL_S * self.clock_rate), self.lead - 0.25 * self.dt)

    def on_clock_seen(self, msg: Clock, info) -> None:
        """Real time on a simulated clock: remember when (the publisher's system time, from the DDS
        source timestamp) which ROS time was published, for :meth:`ros_now_s`.
        """
        self.clock_seen.append((info['source_timestamp'] * 1e-9, stamp_to_s(msg.clock)))
        if len(self.clock_seen) > 2000:
            del self.clock_seen[:1000]

    def ros_now_s(self) -> float:
        """ROS time now, also in the middle of a long callback.

        With ``use_sim_time`` the node's clock only moves when the executor takes a /clock
        message, which it cannot do while this node is solving, and takes late when the
        machine is busy; so ROS time is extrapolated from the /clock messages' publication
        times (DDS source timestamps, this host's system clock) at the clock's rate measured
        over the last few seconds. A latency estimate for the late-tick check and the tick
        time only, never a timer: every decision stays on ROS time.
        """
        seen = self.clock_seen
        if not self.use_sim_time or len(seen) < 2:
            return self.now_s()
        if self._clock_fit_of is not seen[-1]:             # fit once per new /clock sample, not per call
            self._clock_fit_of = seen[-1]
            w = np.array([c[0] for c in seen])
            t = np.array([c[1] for c in seen])
            keep = (w >= w[-1] - 5.0) & (t > t.min())     # not the messages of a clock held before it started
            w, t = w[keep], t[keep]
            if len(w) < 2 or w[-1] - w[0] <= 0 or t[-1] <= t[0]:
                self._clock_fit = (float(t[-1]) if len(t) else 0.0, None, 0.0)
            else:
                self.clock_rate = float((t[-1] - t[0]) / (w[-1] - w[0]))
                self._clock_fit = (float(t[-1]), float(w[-1]), self.clock_rate)
        t_last, w_last, rate = self._clock_fit
        return max(self.now_s(), t_last if w_last is None else t_last + rate * (time.time() - w_last))

    def on_odom(self, i: int, t: float, x: np.ndarray) -> None:
        """Store drone i's state x (position, velocity) [m, m/s] stamped t [s]; in lock-step, try the tick."""
        if not np.all(np.isfinite(x)):
            self.get_logger().error(f'drone {i}: non-finite odometry ignored', throttle_duration_sec=1.0)
            return
        self.states[i] = (t, x)
        if self.lockstep:
            self._maybe_lockstep_tick()

    def on_goal(self, i: int, msg: PoseStamped) -> None:
        """Accept a new goal for drone i when it is world-framed, finite and its ball fits the airspace."""
        g = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        r = float(self.scenario.radii[i])
        if msg.header.frame_id != WORLD_FRAME or not np.all(np.isfinite(g)) or not self.scenario.domain.contains_ball(g, r):
            self.get_logger().error(f'drone {i}: goal {g.tolist()} in frame {msg.header.frame_id!r} refused '
                                    f'(needs frame {WORLD_FRAME!r} and the safety ball inside the airspace)')
            return
        if not np.allclose(g, self.goals[i]):
            self.get_logger().info(f'drone {i}: new goal {np.round(g, 3).tolist()}')
            self.goals[i] = g

    def on_clock(self, msg: Clock) -> None:
        """Lock-step: a clock tick (or heartbeat) arrived."""
        self.clock_t = stamp_to_s(msg.clock)
        if self.last_tick_t is not None and abs(self.clock_t - self.last_tick_t) < 1e-6 and self.last_cmds:
            for pub, m in zip(self.cmd_pubs, self.last_cmds):        # heartbeat: repeat (drones ignore duplicates)
                if m is not None:
                    pub.publish(m)
            self.tick_pub.publish(Header(stamp=s_to_stamp(self.last_tick_t), frame_id=WORLD_FRAME))
            return
        self._maybe_lockstep_tick()

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Real time: a drone reporting more late commands makes the commands take effect one period later.

        A command that reaches a drone after it was due is dropped there, and that drone then
        follows an older certified plan than the others (not certified together); a longer
        lead gives the graph more time to deliver. It only grows, up to ``max_command_lead_s``
        (commands must keep increasing stamps), and the publish margin grows with it.
        """
        grew = False
        for name, counts in drone_sim_counters(msg).items():
            late = counts.get('late_commands', 0)
            grew = grew or late > self.drone_late.get(name, 0)
            self.drone_late[name] = max(late, self.drone_late.get(name, 0))
        if grew and self.lead + self.dt <= self.max_lead + 1e-9:
            self.publish_margin = self._margin() + self.dt      # the margin in force, a period more, fixed from now
            self.margin_fixed = True
            self.lead += self.dt
            self.get_logger().warning(f'drones report {sum(self.drone_late.values())} commands that reached them late; '
                                      f'commands now take effect {self.lead:.2f} s after the tick')
        elif grew:
            self.get_logger().error(f'drones report {sum(self.drone_late.values())} late commands at the longest lead '
                                    f'({self.lead:.2f} s): they follow different plans, separation is not certified',
                                    throttle_duration_sec=5.0)

    def on_missing(self, msg: String) -> None:
        """Lock-step: the drones the clock no longer waits for (they are frozen obstacles until back)."""
        try:
            self.missing = {int(i) for i in json.loads(msg.data)}
        except (ValueError, TypeError):
            return
        self._maybe_lockstep_tick()

    def on_timer(self) -> None:
        """Real time: one control tick every dt of ROS time, on the grid t = k dt the simulators step on."""
        t = math.floor(self.ros_now_s() / self.dt + 1e-6) * self.dt      # the tick of now, not of the last /clock taken
        if self.last_tick_t is not None and t <= self.last_tick_t + 1e-9:
            return
        if any(s is None for s in self.states):
            missing = [i for i, s in enumerate(self.states) if s is None]
            self.get_logger().warning(f'waiting for odometry of drones {missing}', throttle_duration_sec=2.0)
            return
        self._control(t)

    def _maybe_lockstep_tick(self) -> None:
        t = self.clock_t
        if t is None:
            return
        if self.last_tick_t is not None and t <= self.last_tick_t + 1e-6:
            return
        if any(s is None for s in self.states):
            return
        fresh = [abs(s[0] - t) < 1e-6 for s in self.states]
        gone = [i in self.missing or t - s[0] > self.stale_timeout for i, s in enumerate(self.states)]
        if all(f or g for f, g in zip(fresh, gone)):
            self._control(t)

    # -- the tick ------------------------------------------------------------------------------------
    def _control(self, t: float) -> None:
        t_eff = t + self.lead
        stamps = np.array([s[0] for s in self.states])
        stale = stale_drones(stamps, self.stale_timeout) | np.array(
            [i in self.missing and t - s[0] > 1e-6 for i, s in enumerate(self.states)])
        if t - stamps.max() > self.stale_timeout:
            self.get_logger().warning(f'tick at t = {t:.2f} s: the newest odometry is {t - stamps.max():.2f} s old (this '
                                      'node is behind, or every drone is silent); predicting along the sent plans',
                                      throttle_duration_sec=2.0)
        if self.lead > 0:
            x = np.array([s[1] if stale[i] else propagate(s[1], s[0], t_eff, self.sent[i], self.dt, self.scenario.u_max)
                          for i, s in enumerate(self.states)])
        else:
            x = np.array([s[1] for s in self.states])
        for i in np.flatnonzero(stale):
            if i not in self.stale_reported:
                self.get_logger().error(f'drone {i}: odometry stale or missing ({t - self.states[i][0]:.2f} s old); '
                                        'kept as a static obstacle at its last position')
                self.stale_reported.add(int(i))
        for i in list(self.stale_reported):
            if not stale[i]:
                self.get_logger().info(f'drone {i}: odometry back')
                self.stale_reported.discard(i)
        deadline = None
        if self.lead > 0:
            # Real time: the optional work of the tick (the braking QP that certifies a new plan) stops when it would
            # make the tick miss its publication deadline or run into the next tick's slot (a tick that overruns its
            # period makes the timer skip the next one); the verified backup goes out on time instead (the same
            # motion a withheld tick leaves the drones to), with room for publishing.
            rate = max(self.clock_rate, 1e-6)
            due = min(t_eff - self._margin(), t + self.dt) - PUBLISH_RESERVE * self.dt
            deadline = time.perf_counter() + (due - self.ros_now_s()) / rate
        try:
            res = self.mpc.solve(x, self.goals, frozen=stale, deadline_s=deadline)
        except ValueError as exc:
            self.get_logger().error(f'tick at t = {t:.2f} s skipped: {exc}', throttle_duration_sec=1.0)
            return
        now = self.ros_now_s()
        late = self.lead > 0 and now > t_eff - self._margin() + 1e-9
        if late:
            # Too late to reach every drone before it takes effect: publish nothing, so that all drones carry on
            # along the previous certified plan together (a plan some drones got and others not is no plan).
            self.late_ticks += 1
            self.get_logger().warning(f'tick at t = {t:.2f} s finished {now - t:.3f} s after it started, too late '
                                      f'for t = {t_eff:.2f} s ({self.late_ticks} late ticks); not published, the drones '
                                      'follow the previous certified plan', throttle_duration_sec=1.0)
        stamp = s_to_stamp(t_eff)
        cmds = []
        for i in range(self.n):
            if stale[i] or late:
                cmds.append(None)
                continue
            if not self.lockstep:                          # in lock-step the drones step on cmd_accel alone
                backup = res.backup_inputs[i]
                self.sent[i] = [c for c in self.sent[i] if c[0] + len(c[1]) * c[2] > t - 2.0] + [(t_eff, backup.copy(), self.dt)]
                self.cmd_plan_pubs[i].publish(input_plan_msg(t_eff, backup, self.dt, base_frame(i)))
            m = AccelStamped()
            m.header.stamp = stamp
            m.header.frame_id = WORLD_FRAME
            m.accel.linear.x, m.accel.linear.y, m.accel.linear.z = (float(v) for v in res.u0[i])
            self.cmd_pubs[i].publish(m)
            cmds.append(m)
        self.last_cmds = cmds
        self.last_tick_t = t
        self.tick_pub.publish(Header(stamp=s_to_stamp(t), frame_id=WORLD_FRAME))
        self.tick += 1
        self._publish_plans(res, t_eff)
        self._publish_stats(res, t, stale, published=not late)

    def _publish_plans(self, res, t: float) -> None:
        for i in range(self.n):
            if not heard(self.plan_pubs[i]):
                continue
            path = Path()
            path.header.stamp = s_to_stamp(t)
            path.header.frame_id = WORLD_FRAME
            for h, xs in enumerate(res.plan_states[i]):
                ps = PoseStamped()
                ps.header.stamp = s_to_stamp(t + h * self.dt)
                ps.header.frame_id = WORLD_FRAME
                ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in xs[:3])
                ps.pose.orientation.w = 1.0
                path.poses.append(ps)
            self.plan_pubs[i].publish(path)

    def _publish_stats(self, res, t: float, stale, published: bool = True) -> None:
        if self.t_start is None:
            self.t_start = t
        stats = {'tick': self.tick, 't': t, 't_start': self.t_start, 't_effective': t + self.lead,
                 'command_lead_s': self.lead, 'status': res.status,
                 'fallback': res.fallback, 'verified': res.verified,
                 'solver_status': res.solver_status, 'solve_time_ms': res.solve_time_s * 1000.0,
                 'iterations': res.iterations, 'pairs_kept': res.pairs_kept,
                 'min_predicted_margin_m': res.min_predicted_margin_m,
                 'fallbacks_total': int(sum(self.mpc.counters[k] for k in FALLBACKS)),
                 'infeasible_streak': self.mpc.infeasible_streak, 'late_ticks': self.late_ticks, 'published': published,
                 'deadline_skips': int(self.mpc.counters['deadline']),
                 'stale': [int(i) for i in np.flatnonzero(stale)],
                 'u0': res.u0}
        self.stats_pub.publish(String(data=json.dumps(stats, default=json_default)))
        if heard(self.status_pub):
            self.status_pub.publish(String(data=res.status))
        if heard(self.time_pub):
            self.time_pub.publish(Float64(data=float(res.solve_time_s * 1000.0)))
        if stats['stale'] or not res.verified:
            level = DiagnosticStatus.ERROR
        elif res.fallback:
            level = DiagnosticStatus.WARN
        else:
            level = DiagnosticStatus.OK
        if not self.diag_rate.due(t, (level, tuple(stats['stale']))):
            return
        st = DiagnosticStatus(name='coordinator', hardware_id='joint_mpc', level=level)
        st.message = (f'stale drones {stats["stale"]}' if stats['stale'] else res.message)
        st.values = [KeyValue(key=k, value=str(stats[k])) for k in
                     ('tick', 'status', 'fallback', 'solve_time_ms', 'fallbacks_total', 'infeasible_streak', 'stale')]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = s_to_stamp(t)
        self.diag_pub.publish(arr)


def main(argv=None) -> int:
    """Entry point of ``coordinator``."""
    return run_node(Coordinator, argv, 'coordinator', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros coordinator --ros-args -p scenario:=config/default.yaml -p use_sim_time:=true')


def entry():
    """Console-script entry."""
    raise SystemExit(main())
