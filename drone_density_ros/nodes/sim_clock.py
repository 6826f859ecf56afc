"""``sim_clock``: the single ``/clock`` authority of the graph when ``use_sim_time`` is on.

Two modes:

The clock starts (at 0) once the subscribers listed in ``wait_for_subscribers`` are there,
so that the coordinator's first tick is seen by the monitor, the recorder and the bring-up.

* ``realtime``: ROS time = ``rate`` x elapsed wall time (1.0 = real time, 5.0 = five times
  faster), published every ``publish_period_s`` of wall time;
* ``lockstep``: the clock advances by one control period only after the coordinator has
  announced the commands of the current tick (``coordinator/tick``) and every drone has
  published the resulting state (odometry stamped t + dt): fully deterministic, as fast
  as the computation allows. A drone silent for ``lockstep_timeout_s`` of wall time once
  the coordinator is done is declared missing (logged, on ``/diagnostics``) and no longer
  waited for (announced on ``~/missing``, latched), so one dead simulator does
  not stop the swarm.

Names: ``/clock`` and ``/diagnostics`` are absolute, the rest relative or private (``drone_<i>/odom``,
``coordinator/tick``, ``~/missing``: ``/sim_clock/missing`` in the default graph).

This node keeps wall time itself (``use_sim_time`` must be false for it); in lock-step, when
the clock has not advanced for ``heartbeat_s`` it repeats the current time (every ``heartbeat_s``
until it advances) so late joiners and lost messages recover; a clock that keeps advancing
sends nothing else, since every message wakes every node of the graph.

Times are integer nanoseconds: lock-step time is exactly ``k dt_ns`` (the control period rounded
to the nanosecond once), real time the scaled wall time in nanoseconds, and the drones' and the
coordinator's stamps are matched against them exactly.
"""

from __future__ import annotations

import json
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty, Header, String

from ..core.limits import MAX_DRONES
from ..core.scenario import load_scenario
from ..core.timing import lockstep_step_complete, ns_to_s, s_to_ns
from .common import (LATCHED, RELIABLE, TICK_TOPIC, GraphNode, Param, ParameterError, declare_parameters, ns_to_stamp,
                     run_node, stamp_to_ns, subscribe_odom)

PARAMS = [
    Param('mode', 'realtime', 'realtime (scaled wall time) or lockstep (advance when the tick is complete)',
          choices=('realtime', 'lockstep')),
    Param('rate', 1.0, 'real-time factor in realtime mode (1.0 = real time)', 1e-3, 1e4),
    Param('scenario', '', 'scenario YAML (for the number of drones and the control period)'),
    Param('num_drones', 0, 'number of drones to wait for in lockstep (without a scenario)', 0, MAX_DRONES),
    Param('control_dt', 0.1, 'control period [s] (without a scenario)', 1e-4, 10.0),
    Param('publish_period_s', 0.005, 'wall-time period of /clock in realtime mode [s]', 1e-4, 1.0),
    Param('heartbeat_s', 0.1, 'lockstep: /clock is repeated after this much wall time without an advance, and as '
          'often while it waits [s]', 1e-3, 10.0),
    Param('lockstep_timeout_s', 5.0, 'wall time after which a silent drone is declared missing in lockstep [s]',
          1e-3, 1e6),
    Param('wait_for_subscribers', [''], 'hold the clock at 0 until each "topic:count" has that many subscribers '
          '(so every node sees the run from its first tick; relative topics resolve in this node\'s namespace)'),
    Param('start_topic', '', 'also hold the clock at 0 until a message arrives on this topic (std_msgs/Empty, latched): '
          'the bring-up sends one once its own subscriptions have matched every publisher (being in the graph is '
          'not being matched: on a busy host the two can be a second apart)'),
    Param('start_timeout_s', 60.0, 'start anyway after this much wall time of waiting [s]', 0.0, 1e6),
]
SUMMARY = __doc__.split('\n\n')[0].replace('``', '')


class SimClock(GraphNode):
    """The clock node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('sim_clock', **kwargs)
        p = declare_parameters(self, PARAMS)
        if self.get_parameter('use_sim_time').value:
            raise ParameterError("parameter 'use_sim_time': must be false for sim_clock, the clock authority")
        n, dt = p['num_drones'], p['control_dt']
        if p['scenario']:
            sc = load_scenario(p['scenario'])
            n, dt = sc.n, sc.dt
        self.mode, self.rate, self.dt, self.n = p['mode'], p['rate'], dt, n
        self.dt_ns = s_to_ns(dt)                    # the lock-step grid [ns]
        self.timeout = p['lockstep_timeout_s']
        self.heartbeat_s = p['heartbeat_s']
        self.pub = self.create_publisher(Clock, '/clock', 10)
        self.missing_pub = self.create_publisher(String, '~/missing', LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.k = 0                                  # lock-step tick index: t = k dt_ns
        self.wall0 = time.monotonic()
        self.wall0_ns = time.monotonic_ns()
        self.waits = []
        for item in p['wait_for_subscribers']:
            if not item:
                continue
            topic, _, count = item.rpartition(':')
            if not topic or not count.isdigit():
                raise ParameterError(f"parameter 'wait_for_subscribers': entries are 'topic:count', got {item!r}")
            self.waits.append((topic, int(count)))
        self.start_deadline = time.monotonic() + p['start_timeout_s']
        self.start_topic = p['start_topic']
        self.start_signal = not self.start_topic
        if self.start_topic:
            self.create_subscription(Empty, self.start_topic, self.on_start_signal, LATCHED)
        self.started = not self.waits and self.start_signal
        self.ticks_published = 0
        if self.mode == 'lockstep':
            if self.n < 1:
                raise ParameterError("parameter 'num_drones': lockstep needs the drones (a scenario or num_drones >= 1)")
            self.drone_t: list[int | None] = [None] * self.n     # each drone's latest stamp [ns]
            self.missing: set[int] = set()
            self.coord_t: int | None = None                      # the coordinator's latest tick [ns]
            self.wait_since = time.monotonic()
            for i in range(self.n):
                subscribe_odom(self, i, self.on_odom, RELIABLE)
            self.create_subscription(Header, TICK_TOPIC, self.on_tick, RELIABLE)
            self.create_timer(p['heartbeat_s'], self.on_heartbeat)
        else:
            self.create_timer(p['publish_period_s'], self.on_realtime)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(f'{self.mode} clock' + (f', rate {self.rate:g}' if self.mode == 'realtime' else
                                                      f', {self.n} drones, dt {self.dt:g} s'))

    @property
    def t_ns(self) -> int:
        """The current simulated time [ns]: k dt_ns in lock-step, ``rate`` x the wall time since the start in real time."""
        if self.mode == 'lockstep' or not self.started:
            return self.k * self.dt_ns
        return int(round(self.rate * (time.monotonic_ns() - self.wall0_ns)))

    def ready(self) -> bool:
        """Whether the subscribers waited for are there (or the start timeout passed); starts the clock once."""
        if self.started:
            return True
        missing = [(t, c, self.count_subscribers(t)) for t, c in self.waits if self.count_subscribers(t) < c]
        if not self.start_signal:
            missing.append((f'{self.start_topic} (start signal)', 1, 0))
        if missing and time.monotonic() < self.start_deadline:
            return False
        if missing:
            self.get_logger().warning(f'starting without all subscribers: {missing} (topic, wanted, seen)')
        self.started = True
        self.wall0 = time.monotonic()
        self.wall0_ns = time.monotonic_ns()
        self.wait_since = time.monotonic()
        self.get_logger().info('clock started')
        return True

    def on_start_signal(self, _msg) -> None:
        """The bring-up's subscriptions are matched: the clock may start."""
        self.start_signal = True

    def _publish(self, t_ns: int) -> None:
        self.pub.publish(Clock(clock=ns_to_stamp(t_ns)))
        self.ticks_published += 1

    def on_realtime(self) -> None:
        """Realtime mode: publish scaled wall time (0 until the clock starts)."""
        self.ready()
        self._publish(self.t_ns)

    def on_odom(self, i: int, t: int, _state) -> None:
        """Lock-step: drone i reported its state of time t [ns]."""
        self.drone_t[i] = t
        if i in self.missing and t >= self.t_ns + self.dt_ns:
            self.missing.discard(i)
            self.get_logger().info(f'drone {i} is back')
            self.missing_pub.publish(String(data=json.dumps(sorted(self.missing))))
        self._maybe_advance()

    def on_tick(self, msg: Header) -> None:
        """Lock-step: the coordinator published the commands of a tick. The drones' wait
        (``lockstep_timeout_s``) starts now: they step on these commands, so a tick that took long
        (the coordination layer's search inside it) is not charged to them.
        """
        t = stamp_to_ns(msg.stamp)
        if self.coord_t is None or t > self.coord_t:
            self.wait_since = time.monotonic()
        self.coord_t = t
        self._maybe_advance()

    def on_heartbeat(self) -> None:
        """Lock-step: when the clock has not advanced for a heartbeat, repeat the current time; declare
        silent drones missing after the timeout.
        """
        if not self.ready():
            return
        if time.monotonic() - self.wait_since < self.heartbeat_s:
            return
        coord_done = self.coord_t is not None and self.coord_t >= self.t_ns
        if coord_done and time.monotonic() - self.wait_since > self.timeout:
            target = self.t_ns + self.dt_ns
            late = [i for i in range(self.n) if i not in self.missing and (self.drone_t[i] is None or self.drone_t[i] < target)]
            for i in late:
                self.missing.add(i)
                self.get_logger().error(f'drone {i}: no state for t = {ns_to_s(target):.2f} s after '
                                        f'{self.timeout:g} s of wall time; no longer waited for')
            if late:
                self.missing_pub.publish(String(data=json.dumps(sorted(self.missing))))
            self._maybe_advance()
        self._publish(self.t_ns)

    def _maybe_advance(self) -> None:
        if not self.started or self.coord_t is None or self.coord_t < self.t_ns:
            return
        if lockstep_step_complete(self.drone_t, self.missing, self.t_ns + self.dt_ns):
            self.k += 1
            self.wait_since = time.monotonic()
            self._publish(self.t_ns)

    def publish_diagnostics(self) -> None:
        """Mode, time, and missing drones on /diagnostics."""
        st = DiagnosticStatus(name='sim_clock', hardware_id='clock')
        missing = sorted(getattr(self, 'missing', set()))
        st.level = DiagnosticStatus.ERROR if missing else DiagnosticStatus.OK
        st.message = f'missing drones {missing}' if missing else 'ok'
        wall = time.monotonic() - self.wall0
        t_ns = self.t_ns
        t = ns_to_s(t_ns)
        st.values = [KeyValue(key='mode', value=self.mode), KeyValue(key='sim_time_s', value=f'{t:.3f}'),
                     KeyValue(key='sim_per_wall', value=f'{t / wall if wall > 0 else 0.0:.3f}'),
                     KeyValue(key='missing', value=str(missing))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = ns_to_stamp(t_ns)
        self.diag_pub.publish(arr)


def main(argv=None) -> int:
    """Entry point of ``sim_clock``."""
    return run_node(SimClock, argv, 'sim_clock', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros sim_clock --ros-args -p mode:=lockstep -p scenario:=config/default.yaml')


def entry():
    """Console-script entry."""
    raise SystemExit(main())
