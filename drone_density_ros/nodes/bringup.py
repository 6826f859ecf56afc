"""Bringing a :class:`.graph.GraphSpec` up and down: node processes, or nodes composed in this process.

:class:`ProcessGraph` starts each node as its installed executable (real DDS between them)
and stops them publishers first, the recorder last; :func:`make_composed` instantiates the
nodes in this process on one executor (in :data:`.graph.COMPOSED_ORDER`) and
:func:`stop_composed` destroys them again; :func:`run_graph` does all of it for a run that
:class:`.supervisor.Supervisor` watches until the monitor decides its outcome.
"""

from __future__ import annotations

import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from .graph import PACKAGE, GraphSpec, NodeSpec

__all__ = ['ProcessGraph', 'ros_arguments', 'make_composed', 'stop_composed', 'GraphRun', 'run_graph',
           'CONTROLLER_LOST_WAIT_S']

CONTROLLER_LOST_WAIT_S = 15.0
"""Wall time [s] the bring-up waits, once the coordinator's process died, for the monitor's outcome
(``controller_lost``: about 3 s with its default timeouts)."""


def _param_arg(k, v) -> str:
    if isinstance(v, bool):
        return f'{k}:={"true" if v else "false"}'
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], str):
        return f'{k}:=[{",".join(repr(x) for x in v)}]'
    if isinstance(v, (list, tuple)):
        return f'{k}:=[{",".join(repr(float(x)) for x in v)}]'
    return f'{k}:={v}'


def ros_arguments(spec: NodeSpec) -> list[str]:
    """The node's ``--ros-args``: name, namespace, parameters, remappings."""
    args = ['--ros-args', '-r', f'__node:={spec.name}', '-r', f'__ns:={spec.namespace}']
    for k, v in spec.parameters.items():
        args += ['-p', _param_arg(k, v)]
    for src, dst in spec.remappings:
        args += ['-r', f'{src}:={dst}']
    return args


class ProcessGraph:
    """Each node in its own process (the installed executables, real DDS between them).

    Parameters
    ----------
    specs : iterable of NodeSpec
        Started in this order; each process's output goes to ``<log_dir>/<label>.log``.
    log_dir : pathlib.Path
        Folder of the logs.
    """

    def __init__(self, specs, log_dir: Path):
        from ament_index_python.packages import get_package_prefix

        self.lib = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
        self.procs: dict[str, subprocess.Popen] = {}
        self.specs: dict[str, NodeSpec] = {}
        self.logs = []
        for s in specs:
            log = open(Path(log_dir) / (s.label.replace('/', '_') + '.log'), 'w')
            self.logs.append(log)
            self.specs[s.label] = s
            self.procs[s.label] = subprocess.Popen([str(self.lib / s.executable), *ros_arguments(s)], stdout=log,
                                                   stderr=subprocess.STDOUT, start_new_session=True)

    def dead(self) -> dict:
        """Processes that exited, with their return codes."""
        return {k: p.returncode for k, p in self.procs.items() if p.poll() is not None}

    def stop(self, grace_s: float = 8.0) -> dict:
        """Stop every process: the publishers first, the recorder last (after a moment to drain), each by
        SIGINT, then SIGTERM and SIGKILL if it does not stop; returns the exit codes.
        """
        first = {k: p for k, p in self.procs.items() if self.specs[k].executable != 'recorder'}
        last = {k: p for k, p in self.procs.items() if self.specs[k].executable == 'recorder'}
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


def make_composed(specs, executor) -> list:
    """Instantiate the nodes of ``specs`` in this process and add each to ``executor``, in the given order
    (:meth:`.graph.GraphSpec.composed` gives :data:`.graph.COMPOSED_ORDER`).

    The simulators get no parameter and type-description services here (seven services per
    node that the one executor would poll on every wake-up; their parameters all come from the
    scenario file, which the bag records); the coordinator, monitor and clock keep theirs. In real
    time their physics runs on one timer (:class:`.drone_group.DroneGroup`).
    """
    from rclpy.parameter import Parameter

    from .coordinator import Coordinator
    from .drone_group import DroneGroup
    from .drone_sim import DroneSim
    from .monitor import Monitor
    from .sim_clock import SimClock

    classes = {'drone_sim': DroneSim, 'coordinator': Coordinator, 'monitor': Monitor, 'sim_clock': SimClock}
    nodes = []
    for s in specs:
        overrides = [Parameter(k, value=v) for k, v in s.parameters.items()]
        kwargs = {}
        if s.executable == 'drone_sim':
            overrides.append(Parameter('start_type_description_service', value=False))
            kwargs['start_parameter_services'] = False
        if s.remappings:
            kwargs['cli_args'] = ['--ros-args'] + [a for src, dst in s.remappings for a in ('-r', f'{src}:={dst}')]
        node = classes[s.executable](namespace=s.namespace, parameter_overrides=overrides, **kwargs)
        executor.add_node(node)
        nodes.append(node)
    DroneGroup([n for n in nodes if isinstance(n, DroneSim)])
    return nodes


def stop_composed(nodes, executor) -> dict:
    """Stop and destroy composed nodes.

    Returns the odometry messages each drone published, by the topic it published them on,
    ``{'/drone_<i>/odom': count}`` (what a complete recording must hold).
    """
    published = {}
    for n in nodes:
        counts = getattr(n, 'counts', None)
        if isinstance(counts, dict) and 'odom_published' in counts:
            published[n.odom_pub.topic_name] = int(counts['odom_published'])
        close = getattr(n, 'close', None)
        if close is not None:
            close()
        executor.remove_node(n)
        n.destroy_node()
    return published


@dataclass
class GraphRun:
    """What :func:`run_graph` returns: the supervisor with everything it collected, and how the run went."""

    supervisor: object
    """The :class:`.supervisor.Supervisor` (its node destroyed, its data kept)."""
    wall_s: float
    """Wall time of the whole bring-up until the outcome [s]."""
    run_wall_s: float
    """Wall time from the first tick's publication to the outcome [s]."""
    error: str | None
    """Why the run stopped before an outcome (no tick in time, a node process exited, interrupted), or None."""
    exit_codes: dict
    """Exit code of every node process, by label."""
    odom_published: dict
    """Composed: odometry messages each drone published, by topic."""


def run_graph(spec: GraphSpec, sc, *, composed: bool, log_dir: Path, startup_timeout_s: float,
              monitor_timeout_s: float = 60.0) -> GraphRun:
    """Bring the graph up (separate processes, or composed in this process with the recorder in its own),
    spin the supervisor until the monitor decides the outcome, and stop everything.

    Parameters
    ----------
    spec : GraphSpec
        The graph (with the supervisor among its listeners: ``GraphOptions(supervisor=True)``).
    sc : drone_density_ros.core.scenario.Scenario
        Its scenario.
    composed : bool
        All nodes but the recorder in this process on one executor (:func:`.rclpy_adapter.ordered_executor`,
        one shared /clock subscription).
    log_dir : pathlib.Path
        Folder of the node processes' logs.
    startup_timeout_s : float
        Wall seconds to wait for the first tick.
    monitor_timeout_s : float
        Wall seconds without a monitor summary, while the coordinator ticks on, after which the run stops with an
        error (:meth:`.supervisor.Supervisor.monitor_silent`); 0: never.
    """
    import rclpy

    from ..core.metrics import FAULT_OUTCOMES
    from .rclpy_adapter import ordered_executor, share_clock_subscription
    from .supervisor import Supervisor

    rclpy.init(args=['swarm'])
    executor = ordered_executor()
    sup = Supervisor(sc)
    graph, nodes = None, []
    t_start = time.monotonic()
    error = None
    try:
        if composed:
            # The recorder gets a process of its own even then: its takes and disk writes would otherwise compete
            # with the controller and the simulators for the one executor (and lose messages at 50 Hz x N = 25).
            nodes = make_composed(spec.composed(), executor)
            graph = ProcessGraph(spec.own_processes(), log_dir) if spec.own_processes() else None
        else:
            graph = ProcessGraph(spec.nodes, log_dir)
        executor.add_node(sup.node)                 # served last
        if composed:
            share_clock_subscription(nodes + [sup.node])
        wall_guard = t_start + startup_timeout_s
        lost_since = None                            # when the coordinator's process was found dead
        while sup.outcome is None:
            executor.spin_once(timeout_sec=0.05)
            sup.send_start_when_matched()
            if not sup.stats and time.monotonic() > wall_guard:
                error = f'no coordinator tick within {startup_timeout_s:g} s of wall time (see {log_dir})'
                break
            silent = sup.monitor_silent(time.monotonic(), monitor_timeout_s)
            if silent:
                error = f'{silent} (see {log_dir})'
                break
            if graph is not None:
                dead = {k: c for k, c in graph.dead().items() if not k.startswith('drone_')}
                if dead:
                    error = f'node process(es) exited: {dead} (see {log_dir})'
                # A dead coordinator is the monitor's to judge (outcome controller_lost, within seconds); any other
                # process ends the run at once, and so does a monitor that does not decide in time.
                if any(graph.specs[k].executable != 'coordinator' for k in dead):
                    break
                if dead and lost_since is None:
                    lost_since = time.monotonic()
                if lost_since is not None and time.monotonic() - lost_since > CONTROLLER_LOST_WAIT_S:
                    break
        if error is None and sup.outcome in FAULT_OUTCOMES:     # the graph failed, whatever its drones did
            error = f'outcome {sup.outcome}: the monitor found the graph faulty (its log says why)'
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
        published = stop_composed(nodes, executor)     # composed publishers first, then the processes (recorder last)
        codes = graph.stop() if graph is not None else {}
    sup.node.destroy_node()
    rclpy.try_shutdown()
    return GraphRun(sup, wall, run_wall, error, codes, published)
