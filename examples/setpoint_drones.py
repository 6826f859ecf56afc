#!/usr/bin/env python3
"""Setpoint drones: N simulated drones that behave like a plain autopilot, for any coordinator.

A minimal example drone that users can copy. It imports nothing from ``drone_density_ros`` (only
rclpy, ROS message packages, numpy and the standard library), so it is an outsider's check of a
coordinator: it shares none of the package's assumptions.

Contract (what every simulated drone ``i`` of this process implements)
----------------------------------------------------------------------
Topics, one set per drone, in the root namespace:

* ``/drone_<i>/cmd_accel`` (geometry_msgs/AccelStamped), subscribed with QoS reliable, volatile,
  keep last 10. ``accel.linear`` is the commanded acceleration [m/s^2] in the frame ``world``.
  ``accel.angular`` and ``header.stamp`` are ignored: the drone does not schedule commands.
  A command whose ``header.frame_id`` is not ``world`` or that has a non-finite component is
  ignored and counted; an ignored command does not count as received for the failsafe.
* ``/drone_<i>/odom`` (nav_msgs/Odometry), published with QoS reliable, volatile, keep last 10,
  at ``--odom-hz`` (default 20 Hz): ``header.frame_id = 'world'``,
  ``child_frame_id = 'drone_<i>/base_link'``, ``pose.pose.position`` the position [m],
  ``pose.pose.orientation`` the identity (w = 1), ``twist.twist.linear`` the velocity [m/s] IN THE
  WORLD FRAME (not the body frame, unlike REP 105; a translating, non-rotating drone), angular
  twist zero, covariances zero. ``header.stamp`` is the wall-clock ROS time (the node clock,
  ``use_sim_time`` false) of the state. With ``--odom-latency-s L`` each message is published L
  seconds after the state it carries (its stamp stays the state's time).

Behaviour of a setpoint drone:

* It applies the LATEST received command on receipt, after an applied delay d drawn per command
  uniformly from ``[--delay-min, --delay-max]`` (defaults 0 and 0.05 s; ``--seed``), and holds it
  until a newer one is applied. A command is applied at the first physics step boundary at or after
  (receipt + d), so the realised delay is in [d, d + 1/physics_hz). A command that comes due after
  a newer (later received) one was applied is dropped (``superseded``).
* Failsafe: when no command has been received for ``--failsafe-s`` (default 0.3 s), checked at each
  physics step boundary, the drone brakes at full deceleration along its current velocity,
  ``a = -u_max v/|v|``, stops exactly at rest (within the physics step where |v| reaches 0, no
  overshoot) and stays at rest, until a command received after that is applied. Commands received
  before the failsafe fired that come due during it are dropped. Before its first command a drone
  is at rest and stays there.
* Limits: the applied acceleration is clamped to ``||a|| <= u_max`` and the velocity to
  ``||v|| <= v_max`` (2-norms, from the scenario), both counted (a clamp counts when the excess is
  more than 1e-9).
* Physics: a double integrator per drone on the wall clock (``time.monotonic``), in steps of
  ``1/--physics-hz`` (default 1000 Hz), each step the exact integration of constant acceleration,
  ``p += v h + a h^2/2``, ``v += a h`` (the speed clamp acts at the end of a step). When the
  process falls behind the wall clock it catches up step by step (the time grid stays the wall
  clock's).

Input: ``--scenario-json FILE``::

    {"radii": [r_0, ...], "starts": [[x, y, z], ...], "goals": [[x, y, z], ...],
     "v_max": V, "u_max": U, "goal_tolerance_m": 0.1, "rest_speed_mps": 0.1}

(the last two optional). The drones start at rest at ``starts``; the goals are for the arrival
check only (the drone is not told its goal: the coordinator is).

Measurements: at EVERY physics step the minimum over pairs of ``||p_i - p_j|| - (r_i + r_j)`` [m]
(the separation margin; negative = overlap), its pair and time; the arrival time (the first time
every drone is within ``goal_tolerance_m`` of its goal and slower than ``rest_speed_mps``). The
``--report FILE`` (JSON) is written on exit: SIGINT / SIGTERM, ``--duration-s`` seconds after start,
or ``--exit-on-arrival-s`` seconds after arrival. Times in it are seconds since the simulator
started. On stdout: one ``running`` line when the topics are up, one ``first command`` line, one
``arrived`` line and a final summary line.

Usage::

    python examples/setpoint_drones.py --scenario-json fleet.json --report report.json
    ros2 run <your_package> <your_coordinator>     # in another terminal, same ROS_DOMAIN_ID

The physics, failsafe and delay logic is :class:`SetpointFleet`, a plain class (no ROS), so it
can be tested or reused without a ROS graph.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time

import numpy as np

WORLD = 'world'
CLAMP_TOL = 1e-9
"""Excess [m/s^2 or m/s] beyond which a clamp is counted (rounding of a command exactly at the limit is not)."""


class SetpointFleet:
    """N setpoint drones: double integrators with delayed setpoint commands, a braking failsafe and limits.

    No ROS: time is the caller's (seconds since start; :meth:`receive` takes the receipt time,
    :meth:`step` / :meth:`advance_to` move the physics on its grid ``k / physics_hz``).

    Parameters
    ----------
    radii : array_like, shape (N,)
        Safety radii [m] (for the separation margin).
    starts, goals : array_like, shape (N, 3)
        Start positions (at rest) and goals (for the arrival check) [m].
    v_max, u_max : float
        Speed and acceleration limits [m/s, m/s^2] (2-norms).
    goal_tolerance_m, rest_speed_mps : float
        Arrival: every drone within this distance of its goal and slower than this.
    physics_hz : float
        Physics steps per second.
    failsafe_s : float
        Brake when no valid command was received for this long [s].
    delay_min, delay_max : float
        Bounds of the uniformly drawn applied delay per command [s].
    seed : int
        Seed of the delay draws.
    sample_hz : float or None
        When given, the state is sampled (for odometry) at the first step boundary at or after each
        ``m / sample_hz``, into :attr:`samples` as ``(t, positions, velocities)``.
    """

    def __init__(self, radii, starts, goals, v_max, u_max, goal_tolerance_m=0.1, rest_speed_mps=0.1,
                 physics_hz=1000.0, failsafe_s=0.3, delay_min=0.0, delay_max=0.05, seed=0, sample_hz=None):
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.n = len(self.radii)
        self.p = np.array(starts, dtype=float).reshape(self.n, 3)
        self.v = np.zeros((self.n, 3))
        self.goals = np.array(goals, dtype=float).reshape(self.n, 3)
        self.v_max, self.u_max = float(v_max), float(u_max)
        self.goal_tolerance_m, self.rest_speed_mps = float(goal_tolerance_m), float(rest_speed_mps)
        self.hz = float(physics_hz)
        self.h = 1.0 / self.hz
        self.failsafe_s = float(failsafe_s)
        if not (0.0 <= delay_min <= delay_max):
            raise ValueError(f'delays: need 0 <= delay_min <= delay_max, got [{delay_min}, {delay_max}]')
        self.delay_min, self.delay_max = float(delay_min), float(delay_max)
        self.rng = np.random.default_rng(seed)
        self.k = 0                                        # physics steps done; the time is k / hz
        self.a = np.zeros((self.n, 3))                    # applied (clamped) acceleration of the drones commanded
        self.braking = np.ones(self.n, dtype=bool)        # failsafe (or not yet commanded): brake to rest, stay
        self.last_recv = np.full(self.n, np.nan)          # receipt time of the last valid command [s] (nan: none yet)
        self.failsafe_since = [None] * self.n             # when the failsafe fired [s]
        self.pending: list[list] = [[] for _ in range(self.n)]   # [due, seq, accel, t_recv, delay] per drone
        self._next_due = math.inf                         # earliest due time in ``pending``
        self.applied_seq = [-1] * self.n
        self._seq = 0
        self.counts = [dict(received=0, applied=0, ignored=0, ignored_nonfinite=0, ignored_frame=0, superseded=0,
                            failsafe_activations=0, accel_clamps=0, speed_clamps=0) for _ in range(self.n)]
        self.delays: list[float] = []                     # drawn delay of every applied command [s]
        self.latencies: list[float] = []                  # realised delay (application step - receipt) [s]
        self.first_command_s = None
        self.max_speed = 0.0
        self.nonfinite_steps = 0
        self._I, self._J = np.triu_indices(self.n, 1)
        self._rsum = self.radii[self._I] + self.radii[self._J]
        self.min_margin = math.inf
        self.worst_pair = None
        self.t_worst = None
        self.arrival_s = None
        self.sample_hz = sample_hz
        self.samples: list[tuple] = []
        self._next_sample = 0
        self._measure()
        self._sample()

    # -- time --------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Physics time [s]: the end of the last step."""
        return self.k / self.hz

    # -- commands ----------------------------------------------------------------------------------
    def receive(self, i: int, t: float, accel, frame: str = WORLD) -> bool:
        """Drone ``i`` receives ``accel`` (3 floats, [m/s^2] in ``frame``) at time ``t`` [s]; True when accepted."""
        c = self.counts[i]
        c['received'] += 1
        a = np.asarray(accel, dtype=float).reshape(3)
        if frame != WORLD:
            c['ignored'] += 1
            c['ignored_frame'] += 1
            return False
        if not np.all(np.isfinite(a)):
            c['ignored'] += 1
            c['ignored_nonfinite'] += 1
            return False
        t = max(float(t), self.t)                          # never in the physics' past
        d = self.delay_min if self.delay_max == self.delay_min else float(self.rng.uniform(self.delay_min, self.delay_max))
        self.pending[i].append([t + d, self._seq, a, t, d])
        self._next_due = min(self._next_due, t + d)
        self._seq += 1
        self.last_recv[i] = t
        if self.first_command_s is None:
            self.first_command_s = t
        return True

    def _apply_due(self, t: float) -> None:
        if t + 1e-12 < self._next_due:
            return
        for i in range(self.n):
            queue = self.pending[i]
            due = [c for c in queue if c[0] <= t + 1e-12]
            if not due:
                continue
            self.pending[i] = [c for c in queue if c[0] > t + 1e-12]
            due.sort(key=lambda c: c[1])
            self.counts[i]['superseded'] += len(due) - 1
            _, seq, a, t_recv, d = due[-1]
            if seq < self.applied_seq[i]:                 # a newer command is in force already
                self.counts[i]['superseded'] += 1
                continue
            norm = math.sqrt(float(a @ a))
            if norm > self.u_max:
                if norm > self.u_max + CLAMP_TOL:
                    self.counts[i]['accel_clamps'] += 1
                a = a * (self.u_max / norm)
            self.a[i] = a
            self.braking[i] = False
            self.failsafe_since[i] = None
            self.applied_seq[i] = seq
            self.counts[i]['applied'] += 1
            self.delays.append(d)
            self.latencies.append(t - t_recv)
        self._update_next_due()

    def _update_next_due(self) -> None:
        self._next_due = min((c[0] for q in self.pending for c in q), default=math.inf)

    def _failsafe(self, t: float) -> None:
        fire = ~self.braking & (t - self.last_recv >= self.failsafe_s - 1e-12)   # nan (never commanded): False
        if not fire.any():
            return
        for i in np.flatnonzero(fire):
            self.braking[i] = True
            self.failsafe_since[i] = t
            self.counts[i]['failsafe_activations'] += 1
            self.counts[i]['superseded'] += len(self.pending[i])   # received before it fired: dropped
            self.pending[i] = []
            self.a[i] = 0.0
        self._update_next_due()

    # -- physics -----------------------------------------------------------------------------------
    def step(self) -> None:
        """One physics step from :attr:`t` to :attr:`t` + h: commands due, failsafe, exact integration, measurements."""
        t, h = self.t, self.h
        self._apply_due(t)
        self._failsafe(t)
        p, v, a = self.p, self.v, self.a
        stops = None
        if self.braking.any():                            # a = -U v/|v| until at rest (a braking drone's a is 0 otherwise)
            b = self.braking & (np.einsum('ij,ij->i', v, v) > 0.0)
            if b.any():
                speed = np.sqrt(np.einsum('ij,ij->i', v[b], v[b]))
                a[b] = -self.u_max * v[b] / speed[:, None]
                last = speed <= self.u_max * h            # at rest within this step, after tau = |v|/U
                stops = np.flatnonzero(b)[last]
                p_stop = p[stops] + v[stops] * (speed[last] / self.u_max / 2.0)[:, None]   # p + v tau/2
        p += v * h + (0.5 * h * h) * a                    # exact for constant a over the step
        v += a * h
        if stops is not None:
            p[stops] = p_stop
            v[stops] = 0.0
            a[self.braking] = 0.0
        speed2 = np.einsum('ij,ij->i', v, v)
        if speed2.max() > self.v_max * self.v_max:
            over = np.flatnonzero(speed2 > self.v_max * self.v_max)
            speed = np.sqrt(speed2[over])
            v[over] *= (self.v_max / speed)[:, None]
            for i in over[speed > self.v_max + CLAMP_TOL]:
                self.counts[int(i)]['speed_clamps'] += 1
        self.k += 1
        self._measure()
        self._sample()

    def advance_to(self, t: float) -> int:
        """Every whole physics step up to time ``t`` [s]; returns how many were taken."""
        steps = 0
        while (self.k + 1) / self.hz <= t + 1e-12:
            self.step()
            steps += 1
        return steps

    def _measure(self) -> None:
        t = self.t
        if not math.isfinite(float(self.p.sum() + self.v.sum())):     # any nan or inf makes the sum non-finite
            self.nonfinite_steps += 1
            return
        speed2 = np.einsum('ij,ij->i', self.v, self.v)
        top = float(speed2.max())
        if top > self.max_speed * self.max_speed:
            self.max_speed = math.sqrt(top)
        if len(self._I):
            d = self.p[self._I] - self.p[self._J]
            m = np.sqrt(np.einsum('ij,ij->i', d, d)) - self._rsum
            j = int(m.argmin())
            if m[j] < self.min_margin:
                self.min_margin = float(m[j])
                self.worst_pair = (int(self._I[j]), int(self._J[j]))
                self.t_worst = t
        if self.arrival_s is None:
            e = self.p - self.goals
            if (np.einsum('ij,ij->i', e, e) <= self.goal_tolerance_m ** 2).all() and top < self.rest_speed_mps ** 2:
                self.arrival_s = t

    def _sample(self) -> None:
        if self.sample_hz is None:
            return
        t = self.t
        if t + 1e-12 >= self._next_sample / self.sample_hz:
            self.samples.append((t, self.p.copy(), self.v.copy()))
            while self._next_sample / self.sample_hz <= t + 1e-12:
                self._next_sample += 1

    # -- results -----------------------------------------------------------------------------------
    @property
    def states_finite(self) -> bool:
        """No non-finite position or velocity at any step."""
        return self.nonfinite_steps == 0 and bool(np.all(np.isfinite(self.p)) and np.all(np.isfinite(self.v)))

    def report(self) -> dict:
        """Everything measured, JSON-ready (times in seconds since start)."""
        def stats(xs):
            return ({'count': len(xs), 'min': float(np.min(xs)), 'median': float(np.median(xs)), 'max': float(np.max(xs))}
                    if xs else {'count': 0, 'min': None, 'median': None, 'max': None})

        totals = {k: sum(c[k] for c in self.counts) for k in self.counts[0]} if self.n else {}
        arrival_rel = (None if self.arrival_s is None or self.first_command_s is None
                       else self.arrival_s - self.first_command_s)
        return {
            'n': self.n, 'physics_hz': self.hz, 'failsafe_s': self.failsafe_s,
            'delay_min_s': self.delay_min, 'delay_max_s': self.delay_max, 'v_max': self.v_max, 'u_max': self.u_max,
            'sim_time_s': self.t, 'physics_steps': self.k,
            'min_margin_m': self.min_margin if math.isfinite(self.min_margin) else None,
            'worst_pair': list(self.worst_pair) if self.worst_pair else None, 't_worst_s': self.t_worst,
            'reached': self.arrival_s is not None, 'arrival_s': self.arrival_s,
            'first_command_s': self.first_command_s, 'arrival_after_first_command_s': arrival_rel,
            'states_finite': self.states_finite, 'nonfinite_steps': self.nonfinite_steps,
            'max_speed_mps': self.max_speed,
            'final_positions': self.p.tolist(), 'final_velocities': self.v.tolist(),
            'per_drone': [dict(c) for c in self.counts], 'totals': totals,
            'delays_s': stats(self.delays), 'latency_s': stats(self.latencies),
        }


# -- input ---------------------------------------------------------------------------------------
def load_fleet_json(path: str) -> dict:
    """The fleet description of ``--scenario-json`` (see the module docstring), checked; ValueError names the field."""
    with open(path) as fp:
        data = json.load(fp)
    if not isinstance(data, dict):
        raise ValueError('top level: must be a JSON object')
    for key in ('radii', 'starts', 'goals', 'v_max', 'u_max'):
        if key not in data:
            raise ValueError(f'{key}: missing')
    radii = np.asarray(data['radii'], dtype=float).reshape(-1)
    n = len(radii)
    out = {'radii': radii}
    for key in ('starts', 'goals'):
        a = np.asarray(data[key], dtype=float)
        if a.shape != (n, 3):
            raise ValueError(f'{key}: must be {n} points [x, y, z] (one per radius), got shape {a.shape}')
        out[key] = a
    for key, default in (('v_max', None), ('u_max', None), ('goal_tolerance_m', 0.1), ('rest_speed_mps', 0.1)):
        x = float(data.get(key, default))
        if not (math.isfinite(x) and x > 0):
            raise ValueError(f'{key}: must be a positive number, got {data.get(key)!r}')
        out[key] = x
    if n == 0 or not (np.all(np.isfinite(radii)) and np.all(radii > 0)):
        raise ValueError('radii: must be a non-empty list of positive numbers')
    if not (np.all(np.isfinite(out['starts'])) and np.all(np.isfinite(out['goals']))):
        raise ValueError('starts/goals: must be finite')
    return out


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    p = argparse.ArgumentParser(prog='setpoint_drones.py', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--scenario-json', required=True, metavar='FILE',
                   help='{"radii", "starts", "goals", "v_max", "u_max", "goal_tolerance_m", "rest_speed_mps"}')
    p.add_argument('--report', metavar='FILE', help='write the JSON report here on exit')
    p.add_argument('--delay-min', type=float, default=0.0, help='least applied delay per command [s] (default 0)')
    p.add_argument('--delay-max', type=float, default=0.05, help='largest applied delay per command [s] (default 0.05)')
    p.add_argument('--seed', type=int, default=0, help='seed of the delay draws (default 0)')
    p.add_argument('--failsafe-s', type=float, default=0.3,
                   help='brake to rest when no command was received for this long [s] (default 0.3)')
    p.add_argument('--physics-hz', type=float, default=1000.0, help='physics steps per second (default 1000)')
    p.add_argument('--odom-hz', type=float, default=20.0, help='odometry rate per drone [Hz] (default 20)')
    p.add_argument('--odom-latency-s', type=float, default=0.0,
                   help='publish each odometry message this long after its state (stamp unchanged) [s] (default 0)')
    p.add_argument('--duration-s', type=float, default=None, help='exit this long after start [s] (default: never)')
    p.add_argument('--exit-on-arrival-s', type=float, default=None,
                   help='exit this long after every drone has arrived [s] (default: keep running)')
    return p


def _check_args(args) -> None:
    for name in ('delay_min', 'delay_max', 'failsafe_s', 'odom_latency_s'):
        x = getattr(args, name)
        if not (math.isfinite(x) and x >= 0):
            raise ValueError(f'--{name.replace("_", "-")}: must be a finite number >= 0, got {x}')
    if args.delay_min > args.delay_max:
        raise ValueError(f'--delay-min {args.delay_min} > --delay-max {args.delay_max}')
    for name in ('physics_hz', 'odom_hz'):
        x = getattr(args, name)
        if not (math.isfinite(x) and 0 < x <= 100000):
            raise ValueError(f'--{name.replace("_", "-")}: must be in (0, 100000], got {x}')
    if args.odom_hz > args.physics_hz:
        raise ValueError(f'--odom-hz {args.odom_hz} must not exceed --physics-hz {args.physics_hz}')
    for name in ('duration_s', 'exit_on_arrival_s'):
        x = getattr(args, name)
        if x is not None and not (math.isfinite(x) and x >= 0):
            raise ValueError(f'--{name.replace("_", "-")}: must be a finite number >= 0, got {x}')


def _finite(x):
    """``x`` with every non-finite float as None (strict JSON), numpy scalars as Python numbers."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _write_json(path: str, data: dict) -> None:
    tmp = f'{path}.tmp{os.getpid()}'
    with open(tmp, 'w') as fp:
        json.dump(_finite(data), fp, indent=2, allow_nan=False)
        fp.write('\n')
    os.replace(tmp, path)


# -- ROS -----------------------------------------------------------------------------------------
def run(args) -> int:
    """The ROS process: N drones' topics around one :class:`SetpointFleet`, until a signal, the duration or arrival."""
    import rclpy
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    spec = load_fleet_json(args.scenario_json)
    fleet = SetpointFleet(spec['radii'], spec['starts'], spec['goals'], spec['v_max'], spec['u_max'],
                          spec['goal_tolerance_m'], spec['rest_speed_mps'], physics_hz=args.physics_hz,
                          failsafe_s=args.failsafe_s, delay_min=args.delay_min, delay_max=args.delay_max,
                          seed=args.seed, sample_hz=args.odom_hz)
    n = fleet.n
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    stop = threading.Event()
    reason = {'why': None}

    def on_signal(signum, _frame):
        reason['why'] = reason['why'] or signal.Signals(signum).name
        stop.set()

    signal.signal(signal.SIGINT, on_signal)                # before anything: a signal always ends with the report
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('setpoint_drones', parameter_overrides=[Parameter('use_sim_time', value=False)])
    clock = node.get_clock()
    lock = threading.Lock()
    t0 = time.monotonic()

    def now() -> float:
        return time.monotonic() - t0

    def on_cmd(i):
        def cb(msg: AccelStamped) -> None:
            a = msg.accel.linear
            with lock:
                fleet.receive(i, now(), (a.x, a.y, a.z), msg.header.frame_id)
        return cb

    for i in range(n):
        node.create_subscription(AccelStamped, f'/drone_{i}/cmd_accel', on_cmd(i), qos)
    pubs = [node.create_publisher(Odometry, f'/drone_{i}/odom', qos) for i in range(n)]
    outbox: list[tuple] = []               # (publish at [s], state time [s], positions, velocities)
    published = [0]

    def publish(t_state: float, p, v, t_now: float, ros_now_ns: int) -> None:
        stamp_ns = ros_now_ns - int(round((t_now - t_state) * 1e9))
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        for i in range(n):
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = int(sec), int(nsec)
            m.header.frame_id = WORLD
            m.child_frame_id = f'drone_{i}/base_link'
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(x) for x in p[i])
            m.pose.pose.orientation.w = 1.0
            m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = (float(x) for x in v[i])
            pubs[i].publish(m)
        published[0] += 1

    lag = {'max_s': 0.0}

    def physics() -> None:
        while not stop.is_set():
            with lock:
                t = now()
                lag['max_s'] = max(lag['max_s'], t - fleet.t)
                fleet.advance_to(t)
                for t_s, p, v in fleet.samples:
                    outbox.append((t_s + args.odom_latency_s, t_s, p, v))
                fleet.samples.clear()
                next_t = (fleet.k + 1) / fleet.hz
            t = now()
            ros_ns = clock.now().nanoseconds
            while outbox and outbox[0][0] <= t:
                _, t_s, p, v = outbox.pop(0)
                publish(t_s, p, v, t, ros_ns)
            wait = next_t - now()
            if wait > 0:
                time.sleep(wait)

    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=physics, name='physics', daemon=True)
    thread.start()
    print(f'setpoint_drones: {n} drones, physics {fleet.hz:g} Hz, odometry {args.odom_hz:g} Hz, delay '
          f'[{args.delay_min:g}, {args.delay_max:g}] s, failsafe {args.failsafe_s:g} s: running', flush=True)
    said_first = said_arrived = False
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)
            t = fleet.t
            if not said_first and fleet.first_command_s is not None:
                said_first = True
                print(f'setpoint_drones: first command at t = {fleet.first_command_s:.3f} s', flush=True)
            if not said_arrived and fleet.arrival_s is not None:
                said_arrived = True
                print(f'setpoint_drones: arrived at t = {fleet.arrival_s:.3f} s', flush=True)
            if args.duration_s is not None and t >= args.duration_s:
                reason['why'] = 'duration'
                break
            if (args.exit_on_arrival_s is not None and fleet.arrival_s is not None
                    and t >= fleet.arrival_s + args.exit_on_arrival_s):
                reason['why'] = 'arrival'
                break
    finally:
        stop.set()
        thread.join(timeout=5.0)
        with lock:
            rep = fleet.report()
        rep.update(exit_reason=reason['why'], odom_hz=args.odom_hz, odom_latency_s=args.odom_latency_s, seed=args.seed,
                   odom_published_per_drone=published[0], physics_max_lag_s=lag['max_s'], wall_s=now())
        if args.report:
            _write_json(args.report, rep)
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    margin, arrival, tot = rep['min_margin_m'], rep['arrival_s'], rep['totals']
    print(f"setpoint_drones: exit ({rep['exit_reason']}) after {rep['sim_time_s']:.2f} s; reached {rep['reached']}"
          + ('' if arrival is None else f' at t = {arrival:.3f} s')
          + '; min margin ' + ('n/a' if margin is None else f"{margin:.4f} m, pair {rep['worst_pair']} at t = "
                                                            f"{rep['t_worst_s']:.3f} s")
          + f"; commands received {tot['received']}, applied {tot['applied']}, ignored {tot['ignored']}, "
            f"superseded {tot['superseded']}; failsafes {tot['failsafe_activations']}; clamps accel "
            f"{tot['accel_clamps']} speed {tot['speed_clamps']}", flush=True)
    return 0


def main(argv=None) -> int:
    """Parse ``argv``, run; 2 with one line on stderr on bad input."""
    args = build_parser().parse_args(argv)
    try:
        _check_args(args)
        load_fleet_json(args.scenario_json)
    except (ValueError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return run(args)


if __name__ == '__main__':
    sys.exit(main())
