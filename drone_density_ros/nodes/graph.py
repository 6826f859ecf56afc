"""The one specification of the ROS graph: which nodes, with which parameters, in which order.

:func:`graph_spec` builds it from a scenario and :class:`GraphOptions` as plain dataclasses
(no rclpy), and every way of bringing the graph up uses it: ``swarm`` with each node in its
own process (:class:`.bringup.ProcessGraph`), ``swarm --composed`` (:func:`.bringup.make_composed`)
and ``launch/swarm.launch.py``, which only translates each :class:`NodeSpec` into a
``launch_ros`` ``Node``.

Names: drone i runs in namespace ``/drone_<i>`` and the central nodes in ``/``; every node
uses relative or private topic names, so these namespaces make the default graph's topics
(``/drone_<i>/odom``, ``/coordinator/stats``, ...) and a remapping in :attr:`NodeSpec.remappings`
(``--ros-args -r``) moves one. The clock is held at 0 until the subscribers that must see the
first tick are matched (:func:`clock_waits`), and, when the bring-up's supervisor listens
(``swarm``; a launch has none), until the supervisor's go on :data:`START_TOPIC`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ['PACKAGE', 'START_TOPIC', 'COMPOSED_ORDER', 'CLOCK_MODES', 'DRONE_CONTRACTS', 'SETPOINT_DELAY_MAX_S', 'NodeSpec',
           'GraphOptions', 'GraphSpec', 'graph_spec',
           'clock_waits']

PACKAGE = 'drone_density_ros'

START_TOPIC = 'swarm/start'
"""The bring-up's go for the clock (std_msgs/Empty, latched), once its supervisor is matched to every publisher
(relative: ``/swarm/start`` in the root namespace)."""

COMPOSED_ORDER = ('coordinator', 'sim_clock', 'drone_sim', 'monitor')
"""The order the composed executor serves ready nodes in: the coordinator's tick first (it decides
whether the next commands are on time), the supervisor last."""

CLOCK_MODES = ('lockstep', 'realtime')

DRONE_CONTRACTS = ('plan', 'setpoint')
"""How the simulated drones take commands (``drone_sim`` ``contract``; the coordinator's ``drone_contract``)."""

SETPOINT_DELAY_MAX_S = 0.05
"""Setpoint drones of the graph apply each command after a delay drawn in [0, this] [s]: the coordinator's
declared bound ``latency_max_s``."""

SETPOINT_CLOCK_PERIOD_S = 0.002
"""With setpoint drones, /clock is published at least this often [s of wall time]: the coordinator publishes their
commands at a given ROS time, within its ``publish_jitter_s`` (10 ms), which a /clock every 50 ms cannot give."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph."""

    executable: str
    """The installed executable (``lib/drone_density_ros/<executable>``)."""
    name: str
    """Node name."""
    namespace: str = '/'
    """Absolute namespace (``/drone_<i>`` or ``/``)."""
    parameters: dict[str, Any] = field(default_factory=dict)
    """Parameter values (bool, int, float, str or a list of str or numbers)."""
    remappings: tuple[tuple[str, str], ...] = ()
    """(from, to) topic remappings, as ``--ros-args -r from:=to``."""
    own_process: bool = False
    """Keeps a process of its own in the composed graph too (the recorder: its takes and disk writes would
    otherwise compete with the controller and the simulators for the one executor)."""

    @property
    def label(self) -> str:
        """``drone_<i>/drone_sim``, ``coordinator``, ...: the node's full name without the leading slash."""
        return f'{self.namespace.strip("/")}/{self.name}'.lstrip('/')


@dataclass(frozen=True)
class GraphOptions:
    """How to run the graph (``swarm``'s options, the launch file's arguments)."""

    clock: str = 'lockstep'
    """``lockstep`` (deterministic, as fast as the computation allows) or ``realtime``."""
    rate: float = 1.0
    """Real-time factor of the ``realtime`` clock."""
    odom_rate_hz: float | None = None
    """Real time: the drones' odometry rate [Hz] (physics step 1 / rate); None or 0: the control rate."""
    solver: str | None = None
    """Override of the scenario's MPC back-end."""
    record: bool = False
    """Run the recorder."""
    output_dir: str = 'runs'
    """The recorder's output folder (the bag is ``<output_dir>/bag``)."""
    drones: str = 'plan'
    """How the drones take commands (:data:`DRONE_CONTRACTS`): ``plan`` (follow stamps and ``cmd_plan``) or
    ``setpoint`` (the latest command on receipt, delayed by up to :data:`SETPOINT_DELAY_MAX_S`; real time only).
    The coordinator is told the same, as a drone declaring its contract."""
    supervisor: bool = False
    """The bring-up's supervisor listens to the run (odometry, statistics, the monitor's summary and outcome)
    and gives the clock its start on :data:`START_TOPIC`; ``swarm`` has one, a launch does not."""


@dataclass(frozen=True)
class GraphSpec:
    """The nodes of the graph, in start order (drones, coordinator, monitor, clock, recorder)."""

    nodes: tuple[NodeSpec, ...]

    def composed(self) -> list[NodeSpec]:
        """The nodes that run in one process in the composed graph, in :data:`COMPOSED_ORDER`."""
        return sorted((s for s in self.nodes if not s.own_process), key=lambda s: COMPOSED_ORDER.index(s.executable))

    def own_processes(self) -> list[NodeSpec]:
        """The nodes that keep a process of their own in the composed graph."""
        return [s for s in self.nodes if s.own_process]


def clock_waits(n: int, options: GraphOptions, ground_truth: bool = False) -> list[str]:
    """The ``topic:count`` subscribers the clock waits for before it starts, so that the first tick is seen
    and recorded like every other: the monitor, the supervisor and the recorder where they listen. With
    ``ground_truth`` (a scenario with uncertainty) the monitor and the supervisor listen to ``drone_<i>/ground_truth``.
    """
    lock = options.clock == 'lockstep'
    rec, sup = int(options.record), int(options.supervisor)
    judges = 1 + sup                             # monitor (+ supervisor): the true states
    odom_listeners = 1 + int(lock) + rec + (0 if ground_truth else judges)   # coordinator (+ sim_clock, recorder)
    waits = [('coordinator/stats', 1 + sup + rec), ('monitor/summary', sup + rec), ('monitor/outcome', sup + rec)]
    waits += [(f'drone_{i}/odom', odom_listeners) for i in range(n)] + [(f'drone_{i}/cmd_accel', 1 + rec) for i in range(n)]
    if ground_truth:
        waits += [(f'drone_{i}/ground_truth', judges + rec) for i in range(n)]
    if options.drones != 'setpoint':                   # setpoint drones take cmd_accel only
        waits += [(f'drone_{i}/cmd_plan', 1 + rec) for i in range(n)]
    if rec:
        from .monitor import FLOAT_TOPICS
        waits += [('monitor/markers', 1), ('/tf', 1), ('coordinator/solve_time_ms', 1), ('coordinator/status', 1)]
        waits += [(f'drone_{i}/plan', 1) for i in range(n)] + [(f'monitor/{k}', 1) for k in FLOAT_TOPICS]
    return [f'{topic}:{count}' for topic, count in waits if count > 0]


def graph_spec(scenario_path: str, sc, options: GraphOptions) -> GraphSpec:
    """The graph for a scenario.

    Parameters
    ----------
    scenario_path : str
        The scenario file every node reads (pass an absolute path).
    sc : drone_density_ros.core.scenario.Scenario
        The scenario loaded from it (number of drones, control period).
    options : GraphOptions
        Clock, rate, odometry rate, solver, recording, supervisor.
    """
    lock = options.clock == 'lockstep'
    physics_dt = sc.dt if (lock or not options.odom_rate_hz) else 1.0 / options.odom_rate_hz
    common = {'scenario': scenario_path, 'use_sim_time': True}
    if options.drones not in DRONE_CONTRACTS:
        raise ValueError(f'drones: must be one of {", ".join(DRONE_CONTRACTS)}, got {options.drones!r}')
    if options.drones == 'setpoint' and lock:
        raise ValueError('drones: setpoint drones run in real time only (lock-step drones step on the command for '
                         'their time)')
    contract = {'contract': options.drones}
    if options.drones == 'setpoint':
        contract['apply_delay_max_s'] = SETPOINT_DELAY_MAX_S
    nodes = [NodeSpec('drone_sim', 'drone_sim', f'/drone_{i}',
                      {**common, **contract, 'drone_id': i, 'lockstep': lock, 'physics_dt': physics_dt,
                       'control_dt': sc.dt})
             for i in range(sc.n)]
    extra = {'solver': options.solver} if options.solver else {}
    nodes.append(NodeSpec('coordinator', 'coordinator', '/', {**common, **extra, 'lockstep': lock,
                                                              'drone_contract': options.drones}))
    nodes.append(NodeSpec('monitor', 'monitor', '/', {**common, **extra, 'lockstep': lock, 'history_qos': True}))
    clock = {'scenario': scenario_path, 'use_sim_time': False, 'mode': options.clock, 'rate': options.rate,
             'wait_for_subscribers': clock_waits(sc.n, options, ground_truth=sc.uncertainty.enabled),
             # /clock twice per physics step of ROS time: every node wakes for each clock message,
             # so a faster clock only burns the CPU the controller needs; for setpoint drones every
             # SETPOINT_CLOCK_PERIOD_S, since their commands go out at a time, within publish_jitter_s
             'publish_period_s': max(1e-4, min(1.0, physics_dt / (2.0 * options.rate),
                                               SETPOINT_CLOCK_PERIOD_S if options.drones == 'setpoint' else 1.0))}
    if options.supervisor:
        clock['start_topic'] = START_TOPIC             # and wait for its go (Supervisor.send_start_when_matched)
    nodes.append(NodeSpec('sim_clock', 'sim_clock', '/', clock))
    if options.record:
        nodes.append(NodeSpec('recorder', 'recorder', '/', {'use_sim_time': True, 'output_dir': options.output_dir,
                                                            'bag_name': 'bag', 'scenario': scenario_path}, own_process=True))
    return GraphSpec(tuple(nodes))
