"""``drone_sim``: one simulated drone, the paper's double integrator (Section 3.1) as a ROS node.

Run it in namespace ``drone_<i>`` (``--ros-args -r __ns:=/drone_<i>``): its topic names are
relative, so the namespace (and any ``-r`` remap) places them. Subscribes ``cmd_accel``
(geometry_msgs/AccelStamped, frame ``world``) and ``cmd_plan``
(trajectory_msgs/MultiDOFJointTrajectory: a certified input sequence, the coordinator's first
input followed by its verified stop), publishes ``odom`` (nav_msgs/Odometry, frame ``world``,
child ``drone_<i>/base_link``, stamped with ROS time) and TF ``world -> drone_<i>/base_link``
on ``/tf``; ``drone_id`` names the frame (tf2 has no tf_prefix) and the diagnostics.
It enforces its physical limits itself (clamps ||u|| to u_max and ||v|| to v_max, counting
clamps), ignores non-finite or wrongly framed commands with a throttled error (counted as
``rejected_commands``), takes commands from the coordinator's stream only (within its limits,
stamped on the control grid, each newer than the last: :mod:`..core.commands`; any other is
dropped, never applied, and counted as ``foreign_commands``), and, when no command is in
force (a single acceleration command lasts ``cmd_timeout_s``; a plan lasts until its last
input), brakes straight to rest. A drone that gets no newer
command thus carries on along the last certified plan, like every other drone of the
swarm, which keeps them separated while the coordinator is late.

That is the *plan-following* contract (``contract: plan``, the default). With ``contract: setpoint``
the drone behaves as autopilots do (:class:`..core.setpoint.SetpointReceiver`): it takes ``cmd_accel``
only, applies the latest on receipt (after a delay drawn in [0, ``apply_delay_max_s``]), holds it,
and brakes to rest ``failsafe_timeout_s`` after the last one took effect; the stamp only orders the
commands. The coordinator drives either (``drone_contract``), so the graph tests both.

Two stepping modes:

* real time (``lockstep: false``): a ROS-time timer integrates every ``physics_dt`` with the
  input in force (:func:`..core.prediction.command_in_force`) and publishes odometry;
* lock-step (``lockstep: true``, with ``sim_clock`` in lock-step): the drone integrates one
  control period when the command for its current time arrives and publishes the
  resulting state stamped t + dt, which lets the clock advance. Bit-for-bit the
  headless engine's plant step.

Under the scenario's ``uncertainty:`` section (:mod:`..core.uncertainty.world`) the drone flies in the
same wind as the headless engine's plant (gust of drone ``drone_id`` over each control period, from the
same seed) and publishes on ``odom`` what its odometry says, on ``ground_truth`` its true state. In
lock-step ``odom`` is the engine's estimate exactly (noise, age and loss drawn by tick, the newest message
propagated to the tick with the inputs it was commanded), so the graph still equals the engine; in real
time the odometry is the true state at its stamp plus the noise (its age and loss are the network's).

Times are integer nanoseconds of ROS time (the state's time, the physics grid, the command queue,
timeouts, lock-step matching: exact equality): the parameters in seconds are converted once, here,
and a ``physics_dt`` that does not divide ``control_dt`` in whole nanoseconds is refused (commands
take effect on the control grid, which must be a point of the physics grid).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, TransformStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.commands import CommandGate
from ..core.dynamics import DoubleIntegrator
from ..core.prediction import NS_PER_S, brake_straight, braking_inputs, command_in_force
from ..core.scenario import load_scenario
from ..core.setpoint import SetpointReceiver
from ..core.timing import ns_to_s, s_to_ns
from ..core.uncertainty.world import GustProcess, OdometryChannel, OdometryProcess, state_at
from ..io.odom_cdr import OdomEncoder
from ..io.plan_cdr import decode_plan
from .common import (CLOCK_SUB, CMD_ACCEL, CMD_PLAN, GROUND_TRUTH, HISTORY_PUB, ODOM, RELIABLE, WORLD_FRAME, GraphNode, Param,
                     ParameterError, base_frame, declare_parameters, heard, ns_to_stamp, plan_from_wire, run_node,
                     stamp_to_ns, warn_without_clock)
from .rclpy_adapter import on_clock_message

PARAMS = [
    Param('drone_id', 0, 'index i of this drone: frame drone_<i>/base_link, diagnostics drone_<i>/sim (run it in '
          'namespace drone_<i>: its topics are relative)', 0, 100000),
    Param('scenario', '', 'scenario YAML: start, radius and limits of drone_id are taken from it'),
    Param('start', [0.0, 0.0, 0.0], 'initial position [m; world] (without a scenario)'),
    Param('radius', 1.0, 'safety radius [m] (reported in diagnostics)', 1e-6, 1e6),
    Param('v_max', 2.5, 'speed limit, 2-norm [m/s]', 1e-6, 1e6),
    Param('u_max', 3.0, 'acceleration limit, 2-norm [m/s^2]', 1e-6, 1e6),
    Param('physics_dt', 0.1, 'physics step [s]; odometry is published every step; must divide control_dt in whole '
          'nanoseconds', 1e-4, 10.0),
    Param('control_dt', 0.1, 'control period [s] (lock-step: one step of this length per command)', 1e-4, 10.0),
    Param('cmd_timeout_s', 0.1, 'a command is in force this long after its stamp [s of ROS time]; without a newer '
          'one the drone then brakes to rest (default: one control period, the safety filter\'s backup)', 1e-3, 1e6),
    Param('max_command_ahead_s', 1.0, 'real time: a command stamped further ahead of the drone\'s time than this [s] '
          'is foreign (the coordinator\'s take effect at most its max_command_lead_s after the tick)', 1e-3, 1e6),
    Param('lockstep', False, 'step on each command (for sim_clock lock-step) instead of on a timer'),
    Param('contract', 'plan', "how the drone takes commands (README, Connect your own drones): 'plan' (each at its "
          "stamp, follows cmd_plan, brakes when none is in force) or 'setpoint' (the latest cmd_accel on receipt, "
          'after a delay drawn in [0, apply_delay_max_s], held until failsafe_timeout_s after it, then braking to '
          'rest: what autopilots do; real time only)', choices=('plan', 'setpoint')),
    Param('failsafe_timeout_s', 0.3, 'setpoint: brake to rest this long after the last command took effect [s]',
          1e-3, 10.0),
    Param('apply_delay_max_s', 0.0, 'setpoint: each command takes effect after a delay drawn uniformly in [0, this] '
          '[s] from its receipt (seeded by drone_id)', 0.0, 1.0),
    Param('publish_tf', True, 'publish TF world -> drone_<i>/base_link'),
]

SUMMARY = __doc__.split('\n\n')[0].replace('``', '')


class DroneSim(GraphNode):
    """The drone simulator node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('drone_sim', **kwargs)
        p = declare_parameters(self, PARAMS)
        self.i = int(p['drone_id'])
        start = np.asarray(p['start'], float)
        v_max, u_max, radius = p['v_max'], p['u_max'], p['radius']
        sc = None
        if p['scenario']:
            sc = load_scenario(p['scenario'])
            if self.i >= sc.n:
                raise ParameterError(f"parameter 'drone_id' = {self.i}: the scenario has only {sc.n} drones")
            start, radius, v_max, u_max = sc.starts[self.i], float(sc.radii[self.i]), sc.v_max, sc.u_max
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ParameterError("parameter 'start': must be three finite numbers [m]")
        self.radius = radius
        self.plant = DoubleIntegrator(v_max, u_max, p['physics_dt'])
        self.physics_ns, self.control_ns = s_to_ns(p['physics_dt']), s_to_ns(p['control_dt'])   # the grids [ns]
        if self.control_ns % self.physics_ns:
            raise ParameterError(f"parameter 'physics_dt' = {p['physics_dt']:g}: must divide control_dt = "
                                 f"{p['control_dt']:g} s in whole nanoseconds ({self.physics_ns} ns into {self.control_ns} "
                                 'ns): commands take effect on the control grid, which must lie on the physics grid')
        self.cmd_timeout_ns = s_to_ns(p['cmd_timeout_s'])
        self.lockstep = bool(p['lockstep'])
        self.setpoint = None                          # contract 'setpoint': what it does with commands (core/setpoint.py)
        if p['contract'] == 'setpoint':
            if self.lockstep:
                raise ParameterError("parameter 'contract' = setpoint: real time only (lock-step drones step on the "
                                     'command for their time)')
            self.setpoint = SetpointReceiver(s_to_ns(p['failsafe_timeout_s']))
            self.delay_max_ns = s_to_ns(p['apply_delay_max_s'])
            self.rng = np.random.default_rng(self.i)
        self.publish_tf = bool(p['publish_tf'])
        self.state = np.concatenate([start, np.zeros(3)])
        self.t_state: int | None = None              # ROS time of self.state [ns]
        self.clock_t: int | None = None              # lock-step: the last /clock time seen [ns]
        self.u = np.zeros(3)
        self.counts = {'accel_clamps': 0, 'speed_clamps': 0, 'rejected_commands': 0, 'foreign_commands': 0,
                       'late_commands': 0, 'braking_timeouts': 0, 'odom_published': 0}
        self.last_foreign = ''                      # why the last foreign command was dropped
        self.gate = CommandGate(self.control_ns, u_max, lockstep=self.lockstep,
                                max_ahead_ns=s_to_ns(p['max_command_ahead_s']))
        self.queue: list = []                       # (stamp [ns], inputs (K, 3), step [ns]) by stamp, real time
        self.child = base_frame(self.i)
        self.odom_pub = self.create_publisher(Odometry, ODOM, HISTORY_PUB)
        self.tf_pub = self.create_publisher(TFMessage, '/tf', 100)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(AccelStamped, CMD_ACCEL, self.on_cmd, RELIABLE)
        if self.setpoint is None:                     # a setpoint drone takes cmd_accel only, as autopilots do
            self.create_subscription(MultiDOFJointTrajectory, CMD_PLAN, self.on_plan, RELIABLE, raw=True)
        self.physics_timer = None                    # real time: the timer that steps the physics
        if self.lockstep:
            on_clock_message(self, self.on_clock, CLOCK_SUB)
        else:
            self.physics_timer = self.create_timer(self.plant.dt, self.on_physics)
        self.create_timer(1.0, self.publish_diagnostics)
        warn_without_clock(self, self.diag_pub, f'drone_{self.i}/clock')
        self.odom_encoder = OdomEncoder(WORLD_FRAME, self.child)
        self.world = None
        if sc is not None and sc.uncertainty.enabled:
            self._start_world(sc)
        t0 = self.now_ns()
        self._publish(self._on_physics_grid(t0) if not self.lockstep else t0)
        self.get_logger().info(f'drone {self.i} at {np.round(start, 3).tolist()} m, odometry on {self.odom_pub.topic_name}, '
                               f'{"lock-step" if self.lockstep else f"physics every {self.plant.dt:g} s"}')

    def _start_world(self, sc) -> None:
        """The wind and odometry of the scenario's ``uncertainty:`` section (module docstring)."""
        u = sc.uncertainty
        self.world = {
            'gusts': GustProcess(u, sc.n, sc.dt, sc.goals - sc.starts), 'odometry': OdometryProcess(u, sc.n, sc.dt),
            'channel': OdometryChannel(u.max_consecutive_drops), 'history': [self.state.copy()], 'applied': [],
            'commanded': [], 'control': DoubleIntegrator(self.plant.v_max, self.plant.u_max, ns_to_s(self.control_ns)),
            'published': self.state.copy()}
        self.truth_pub = self.create_publisher(Odometry, GROUND_TRUTH, HISTORY_PUB)

    def _odometry_says(self, t: int) -> np.ndarray:
        """What the odometry published for time ``t`` [ns] says (the true state without an ``uncertainty:`` section)."""
        w = self.world
        if w is None:
            return self.state
        k, odo = t // self.control_ns, w['odometry']
        if self.lockstep:                          # the engine's estimate of tick k, exactly
            noise_p, noise_v = odo.noise(k)
            w['published'] = w['channel'].estimate(
                t, self.control_ns, bool(odo.dropped(k)[self.i]), int(odo.age_ns(k)[self.i]), noise_p[self.i],
                noise_v[self.i], lambda stamp: state_at(w['history'], w['applied'], stamp, self.control_ns),
                lambda j: w['commanded'][j], self.plant.u_max)
        else:                                      # the true state plus this physics step's noise
            noise_p, noise_v = odo.noise(t // self.physics_ns)
            w['published'] = np.concatenate([self.state[:3] + noise_p[self.i], self.state[3:] + noise_v[self.i]])
        return w['published']

    def _step_in_wind(self, u: np.ndarray, plant: DoubleIntegrator) -> None:
        """One step of ``plant.dt`` under the gust of the control period the drone is in."""
        w = self.world
        gust = w['gusts'].at(self.t_state // self.control_ns)[self.i]
        self.state, commanded, u_over, v_over = plant.step_in_wind(self.state, u, gust)
        self.counts['accel_clamps'] += int(u_over)
        self.counts['speed_clamps'] += int(v_over)
        if plant is w['control']:
            w['commanded'].append(commanded)
            w['applied'].append(commanded + gust)
            w['history'].append(self.state.copy())

    # -- helpers ---------------------------------------------------------------------------------
    def now_ns(self) -> int:
        """Current ROS time [ns]."""
        return self.get_clock().now().nanoseconds

    def _on_physics_grid(self, t_ns: int) -> int:
        """The point of the physics grid (k physics_dt [ns]) nearest to ``t_ns`` [ns]."""
        return (t_ns + self.physics_ns // 2) // self.physics_ns * self.physics_ns

    def _publish(self, t: int, again: bool = False) -> None:
        self.t_state = t
        says = self.world['published'] if again and self.world is not None else self._odometry_says(t)
        self.odom_pub.publish(self.odom_encoder.encode(t, says))
        if self.world is not None:
            self.truth_pub.publish(self.odom_encoder.encode(t, self.state))
        self.counts['odom_published'] += 1
        if self.publish_tf and heard(self.tf_pub):
            stamp = ns_to_stamp(t)
            tf = TransformStamped()
            tf.header.stamp = stamp
            tf.header.frame_id = WORLD_FRAME
            tf.child_frame_id = self.child
            tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = \
                (float(v) for v in self.state[:3])
            tf.transform.rotation.w = 1.0
            self.tf_pub.publish(TFMessage(transforms=[tf]))

    def _integrate(self, u: np.ndarray, duration_ns: int) -> None:
        if self.world is not None and duration_ns == self.control_ns and self.lockstep:
            self._step_in_wind(u, self.world['control'])
            return
        for _ in range(max(1, duration_ns // self.physics_ns)):
            self._step(u, self.plant)

    def _step(self, u: np.ndarray, plant: DoubleIntegrator) -> None:
        """One step of ``plant.dt`` with the input ``u`` [m/s^2] (in the wind, if any), its clamps counted."""
        if self.world is not None:
            self._step_in_wind(u, plant)
            return
        self.state, u_over, v_over = plant.step(self.state, u)
        self.counts['accel_clamps'] += int(u_over)
        self.counts['speed_clamps'] += int(v_over)

    def _brake(self, plant: DoubleIntegrator) -> None:
        """One step of ``plant.dt`` braking at full deceleration: straight to rest, or in the wind along the velocity."""
        if self.world is not None:
            self._step_in_wind(braking_inputs(self.state[3:], plant.u_max, plant.dt)[0], plant)
        else:
            self.state = brake_straight(self.state, plant.dt, plant.u_max)

    # -- callbacks -----------------------------------------------------------------------------------
    def _reject(self, why: str) -> None:
        self.counts['rejected_commands'] += 1
        self.get_logger().error(f'drone {self.i}: ignored command with {why} '
                                f'({self.counts["rejected_commands"]} rejected so far)', throttle_duration_sec=1.0)

    def _from_coordinator(self, stamp_ns: int, inputs: np.ndarray, step_ns: int) -> bool:
        """Whether a well-formed command may be the coordinator's (:class:`..core.commands.CommandGate`); a
        foreign one is dropped here, counted and logged (throttled), before it can touch the plan in force.
        """
        now_ns = self.t_state if self.t_state is not None else self.now_ns()
        why = self.gate.foreign(stamp_ns, inputs, step_ns, now_ns)
        if why is None:
            self.gate.accept(stamp_ns, inputs)
            return True
        self.counts['foreign_commands'] += 1
        self.last_foreign = why
        self.get_logger().warning(f'drone {self.i}: foreign command dropped: {why} '
                                  f'({self.counts["foreign_commands"]} foreign so far)', throttle_duration_sec=1.0)
        return False

    def on_cmd(self, msg: AccelStamped) -> None:
        """Accept a finite, world-framed acceleration command from the coordinator's stream; it takes effect at its stamp.

        Real time: in force from its stamp for ``cmd_timeout_s`` (a plan of one input).
        Lock-step: the command for our current time is applied at once, for one period.
        """
        u = np.array([msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z])
        bad = self.gate.malformed(msg.header.frame_id, u)
        if bad is not None:
            self._reject(bad)
            return
        t_cmd = stamp_to_ns(msg.header.stamp)
        if not self._from_coordinator(t_cmd, u[None, :], 0):
            return
        if self.lockstep:
            if t_cmd == self.t_state:
                self.u = u
                self._integrate(u, self.control_ns)
                self._publish(self.t_state + self.control_ns)
            return
        if self.setpoint is not None:                 # on receipt, after its delay; the stamp only orders commands
            delay = int(self.rng.integers(0, self.delay_max_ns + 1)) if self.delay_max_ns else 0
            self.setpoint.receive(self.now_ns() + delay, u)
            return
        self._schedule(t_cmd, u[None, :], self.cmd_timeout_ns)

    def on_plan(self, buf: bytes) -> None:
        """Accept a certified input plan (real time): input k is in force over
        [stamp + k step, stamp + (k+1) step), then the drone brakes. Ignored in lock-step
        (where the acceleration command of each tick is the step). Read from the serialized
        MultiDOFJointTrajectory (:mod:`..io.plan_cdr`; bytes that are not one are a bad plan).
        """
        if self.lockstep:
            return
        try:
            t_cmd, inputs, step_ns, _ = plan_from_wire(decode_plan(buf), False)
        except ValueError as exc:
            self._reject(f'a bad plan: {exc}')
            return
        if not self._from_coordinator(t_cmd, inputs, step_ns):
            return
        self._schedule(t_cmd, inputs, step_ns if step_ns > 0 else self.control_ns)

    def _schedule(self, t_cmd: int, inputs: np.ndarray, step_ns: int) -> None:
        """Queue a command by stamp [ns], its inputs held ``step_ns`` [ns] each; one that arrives after it was due
        is dropped and counted.

        Applying a late command would follow neither its plan nor the one in force (the drone
        already carries on along the previous certified plan). For one stamp, the longer of
        an acceleration command and a plan is kept (a plan starts with the same input).
        """
        if self.t_state is not None and t_cmd < self.t_state:
            self.counts['late_commands'] += 1
            self.get_logger().warning(f'drone {self.i}: command for t = {ns_to_s(t_cmd):.2f} s arrived at '
                                      f'{ns_to_s(self.t_state):.2f} s, dropped ({self.counts["late_commands"]} late so far)',
                                      throttle_duration_sec=1.0)
            return
        same = [c for c in self.queue if c[0] == t_cmd]
        if same and len(same[0][1]) > len(inputs):
            return
        self.queue = [c for c in self.queue if c[0] < t_cmd] + [(t_cmd, inputs, step_ns)]

    def active_command(self, t: int) -> np.ndarray | None:
        """The input in force at ROS time t [ns] (:func:`..core.prediction.command_in_force`), or None."""
        u = command_in_force(self.queue, t)
        due = [c for c in self.queue if c[0] <= t]
        if len(due) > 1:
            self.queue = self.queue[len(due) - 1:]
        return u

    def on_clock(self, msg: Clock) -> None:
        """Lock-step: when the clock repeats a time (sim_clock's heartbeat: it is waiting), repeat our state
        of that time (lost-message insurance); the first message of a time needs no answer.
        """
        t = stamp_to_ns(msg.clock)
        repeat = self.clock_t == t
        self.clock_t = t
        if repeat and self.t_state == t:
            self._publish(self.t_state, again=True)

    def on_physics(self) -> None:
        """Real time: integrate every whole physics step up to now, each with the command due at its start,
        and publish the state after each (a late timer catches up, the odometry keeps its declared rate in
        ROS time: one message per physics step, stamped on the physics grid).
        """
        now = self.sync_physics_clock()
        while self.t_state + self.physics_ns <= now:
            if self.setpoint is not None:
                self._fly_setpoint(self.t_state, self.t_state + self.physics_ns)
                self._publish(self.t_state + self.physics_ns)
                continue
            u = self.physics_input()
            if u is None:
                self._brake(self.plant)
            else:
                self._integrate(u, self.physics_ns)
            self._publish(self.t_state + self.physics_ns)

    def sync_physics_clock(self) -> int:
        """Real time: ROS now [ns], the state's time put on the physics grid at the first call or when the clock
        jumped back (more than a second: then the command order starts afresh).
        """
        now = self.now_ns()
        if self.t_state is None or now < self.t_state - NS_PER_S:      # first call, or the clock jumped back
            self.t_state = self._on_physics_grid(now)
            self.gate.reset()
        return now

    @property
    def steps_alone(self) -> bool:
        """Whether a physics step needs this drone's own integration (a setpoint drone's pieces, the wind); if not,
        it is ``plant.step`` with :meth:`physics_input`, which :class:`.drone_group.DroneGroup` does for many.
        """
        return self.setpoint is not None or self.world is not None

    def physics_input(self) -> np.ndarray | None:
        """Plan contract, real time: the input [m/s^2] in force over the physics step from ``t_state``, or None
        when none is (then the drone brakes; counted as a braking timeout unless its plan ended at rest).
        """
        u = self.active_command(self.t_state)
        if u is None and self.queue and np.linalg.norm(self.state[3:]) > 1e-6:   # a plan that ended at rest is no timeout
            self.counts['braking_timeouts'] += 1
            self.get_logger().warning(f'drone {self.i}: no command in force, braking', throttle_duration_sec=2.0)
        return u

    def take_step(self, state: np.ndarray, accel_clamped: bool, speed_clamped: bool) -> None:
        """Take the state after one physics step integrated elsewhere (:class:`.drone_group.DroneGroup`, with
        ``plant.step`` of this drone's :meth:`physics_input`), count its clamps and publish it.
        """
        self.state = state
        self.counts['accel_clamps'] += int(accel_clamped)
        self.counts['speed_clamps'] += int(speed_clamped)
        self._publish(self.t_state + self.physics_ns)

    def _fly_setpoint(self, t0_ns: int, t1_ns: int) -> None:
        """Setpoint drone, real time: integrate [t0_ns, t1_ns) [ns] exactly, each command from the time it was
        applied and the failsafe braking from its start (:meth:`..core.setpoint.SetpointReceiver.pieces`), as an
        autopilot whose inner loop is much faster than the physics step; the wind, if any, of the step's control
        period over every piece.
        """
        for duration_ns, u in self.setpoint.pieces(t0_ns, t1_ns):
            plant = DoubleIntegrator(self.plant.v_max, self.plant.u_max, ns_to_s(duration_ns))
            if u is None:
                self._brake(plant)
            else:
                self._step(u, plant)

    def publish_diagnostics(self) -> None:
        """Counts of clamps, rejected, foreign and late commands and braking timeouts on /diagnostics."""
        st = DiagnosticStatus(name=f'drone_{self.i}/sim', hardware_id=self.child)
        c = self.counts
        bad = c['rejected_commands'] or c['foreign_commands'] or c['accel_clamps'] or c['speed_clamps']
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = 'commands rejected or foreign, or limits clamped' if bad else 'ok'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in self.counts.items()]
        st.values.append(KeyValue(key='contract', value='plan' if self.setpoint is None else 'setpoint'))
        if self.setpoint is not None:
            st.values.append(KeyValue(key='failsafe_activations', value=str(self.setpoint.failsafes)))
        if self.last_foreign:
            st.values.append(KeyValue(key='last_foreign', value=self.last_foreign))
        st.values.append(KeyValue(key='speed_mps', value=f'{np.linalg.norm(self.state[3:]):.4f}'))
        st.values.append(KeyValue(key='radius', value=repr(float(self.radius))))
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = ns_to_stamp(self.now_ns())
        self.diag_pub.publish(arr)


def main(argv=None) -> int:
    """Entry point of ``drone_sim``."""
    return run_node(DroneSim, argv, 'drone_sim', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros drone_sim --ros-args -r __ns:=/drone_0 -p drone_id:=0 -p start:=[1.0,1.0,1.0]')


def entry():
    """Console-script entry."""
    raise SystemExit(main())
