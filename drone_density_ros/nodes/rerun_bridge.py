"""``rerun_bridge``: stream the running swarm to rerun (the same views as ``analyze``'s recording.rrd).

Discovers and subscribes ``drone_<i>/odom`` (drawn as spheres of the safety radius, with their
trails), ``drone_<i>/plan`` (the coordinator's predicted positions), ``drone_<i>/goal``, every
``monitor/<name>`` Float64 and ``coordinator/solve_time_ms`` in its namespace (in the root
namespace ``/drone_<i>/odom``, ...; with ``-r __ns:=/run2`` those of a graph under ``/run2``), and logs them on rerun's
``sim_time`` timeline (header stamps, else the node's ROS clock: run it with
``use_sim_time:=true``). It also logs the smallest pairwise distance and margin whenever every
drone has reported the same stamp. The logging functions are those of
:mod:`drone_density_ros.analysis.rerun_export`.

Modes: ``spawn`` starts a native viewer; ``serve`` hosts a gRPC server and the web viewer
(open the printed URL in a browser); ``save`` writes an ``.rrd`` file (finished on shutdown).
Safety radii and the airspace come from ``scenario``, else every drone gets ``radius``.
"""

from __future__ import annotations

import re
import sys
from urllib.parse import quote

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from ..analysis import rerun_export as rx
from ..core.safety import min_separation
from ..core.scenario import load_scenario
from .common import GraphNode, Param, ParameterError, declare_parameters, run_node, stamp_to_s
from .recorder import subscription_qos

__all__ = ['RerunBridge', 'PARAMS', 'main', 'entry']

PARAMS = [
    Param('mode', 'serve', 'spawn a native viewer, serve the web viewer, or save to an .rrd file',
          choices=('spawn', 'serve', 'save')),
    Param('save_path', 'live.rrd', 'the .rrd file of mode save'),
    Param('grpc_port', 9876, 'gRPC port of mode serve (and of the spawned viewer)', 1, 65535),
    Param('web_port', 9090, 'HTTP port of the web viewer (mode serve)', 1, 65535),
    Param('open_browser', False, 'mode serve: also open the viewer in the default browser'),
    Param('scenario', '', 'scenario YAML: safety radii, airspace and goals of the drones'),
    Param('radius', 1.0, 'safety radius of drones the scenario does not list [m]', 1e-6, 1e6),
    Param('trail_s', 0.0, 'length of the drawn trails [s of sim time]; 0 = the whole path', 0.0, 1e6),
    Param('discovery_period_s', 0.5, 'wall-time period of the topic discovery poll [s]', 0.01, 60.0),
]
SUMMARY = __doc__.split('\n\n')[0].replace('``', '')

STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
"""Best effort (matches every publisher, never slows one down), with room for bursts while rerun logs."""

_DRONE = re.compile(r'^/drone_(\d+)/(odom|plan|goal)$')
_MONITOR = re.compile(r'^/monitor/([A-Za-z0-9_]+)$')


class RerunBridge(GraphNode):
    """The bridge node (see the module docstring).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``parameter_overrides``, ``context``, ...).
    """

    def __init__(self, **kwargs):
        super().__init__('rerun_bridge', **kwargs)
        p = declare_parameters(self, PARAMS)
        self.scenario = load_scenario(p['scenario']) if p['scenario'] else None
        self.default_radius = p['radius']
        self.trail_s = p['trail_s']
        self.rec = rx.new_recording()
        self.url = None
        self._connect(p)
        rx.log_series_styles(self.rec)
        if self.scenario is not None:
            rx.log_domain(self.rec, self.scenario.domain)
            for i, g in enumerate(self.scenario.goals):
                rx.log_goal(self.rec, i, g)
        self.subscribed: set[str] = set()
        self.latest: dict[int, tuple[int, np.ndarray]] = {}
        self.trails: dict[int, list] = {}
        self.closed = False
        self.create_timer(p['discovery_period_s'], self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()

    def _connect(self, p: dict) -> None:
        """Attach the recording to its sink (file, spawned viewer, or gRPC + web viewer)."""
        import rerun as rr

        mode = p['mode']
        try:
            if mode == 'save':
                self.rec.save(p['save_path'], default_blueprint=rx.blueprint())
                self.get_logger().info(f'saving to {p["save_path"]}')
            elif mode == 'spawn':
                self.rec.spawn(port=p['grpc_port'], default_blueprint=rx.blueprint())
            else:
                grpc = self.rec.serve_grpc(grpc_port=p['grpc_port'], default_blueprint=rx.blueprint())
                rr.serve_web_viewer(web_port=p['web_port'], open_browser=bool(p['open_browser']), connect_to=grpc)
                self.url = f'http://localhost:{p["web_port"]}/?url={quote(grpc, safe="")}'
                self.get_logger().info(f'rerun web viewer: {self.url}')
                print(f'rerun web viewer: {self.url}', file=sys.stderr, flush=True)
        except Exception as exc:  # rerun reports sink failures (port in use, unwritable file) in several types
            where = p['save_path'] if mode == 'save' else f'ports {p["grpc_port"]}/{p["web_port"]}'
            raise ParameterError(f"parameter 'mode' = {mode!r}: cannot open the rerun sink ({where}): {exc}") from None

    def radius(self, i: int) -> float:
        """Safety radius of drone i [m]."""
        if self.scenario is not None and i < self.scenario.n:
            return float(self.scenario.radii[i])
        return float(self.default_radius)

    def now_s(self) -> float:
        """ROS time [s]."""
        return self.get_clock().now().nanoseconds * 1e-9

    def discover(self) -> None:
        """Subscribe every new drone, plan, goal and monitor topic of the graph in this node's namespace."""
        ns = self.get_namespace().rstrip('/')
        for name, types in self.get_topic_names_and_types():
            if name in self.subscribed or not name.startswith(ns + '/'):
                continue
            local = name[len(ns):]                 # the name as in the root namespace
            m = _DRONE.match(local)
            if m:
                i, kind = int(m.group(1)), m.group(2)
                if kind == 'odom' and 'nav_msgs/msg/Odometry' in types:
                    self.create_subscription(Odometry, name, lambda msg, i=i: self.on_odom(i, msg), STREAM)
                elif kind == 'plan' and 'nav_msgs/msg/Path' in types:
                    self.create_subscription(Path, name, lambda msg, i=i: self.on_plan(i, msg), STREAM)
                elif kind == 'goal' and 'geometry_msgs/msg/PoseStamped' in types:
                    pubs = self.get_publishers_info_by_topic(name)
                    if not pubs:
                        continue
                    self.create_subscription(PoseStamped, name, lambda msg, i=i: self.on_goal(i, msg),
                                             subscription_qos(pubs, 10))
                else:
                    continue
            elif (_MONITOR.match(local) or local == '/coordinator/solve_time_ms') and 'std_msgs/msg/Float64' in types:
                series = 'solver/solve_time_ms' if local == '/coordinator/solve_time_ms' else f'monitor/{name.split("/")[-1]}'
                self.create_subscription(Float64, name, lambda msg, s=series: self.on_scalar(s, msg), STREAM)
            else:
                continue
            self.subscribed.add(name)
            self.get_logger().info(f'streaming {name}')

    # -- callbacks -----------------------------------------------------------------------------------
    def on_odom(self, i: int, msg: Odometry) -> None:
        """Draw drone i, extend its trail, log the swarm's separation when every drone has this stamp."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        last = self.latest.get(i)
        if last is not None and last[0] == stamp:
            return                                 # a repeated state (lock-step heartbeat)
        p = msg.pose.pose.position
        pos = np.array([p.x, p.y, p.z])
        t = stamp * 1e-9
        self.latest[i] = (stamp, pos)
        rx.log_drone(self.rec, t, i, pos, self.radius(i))
        trail = self.trails.setdefault(i, [])
        trail.append((t, pos))
        if self.trail_s > 0:
            while trail and trail[0][0] < t - self.trail_s:
                trail.pop(0)
        rx.log_trail(self.rec, t, i, np.array([q for _, q in trail]))
        if len(self.latest) > 1 and all(s == stamp for s, _ in self.latest.values()):
            ids = sorted(self.latest)
            positions = np.array([self.latest[k][1] for k in ids])
            radii = np.array([self.radius(k) for k in ids])
            d, margin, pair = min_separation(positions, radii)
            rx.log_scalar(self.rec, t, 'separation/min_distance_m', d)
            rx.log_scalar(self.rec, t, 'separation/required_m', radii[pair[0]] + radii[pair[1]])
            rx.log_scalar(self.rec, t, 'margins/min_margin_m', margin)
            if self.scenario is not None:
                clear = self.scenario.domain.clearance(positions) - radii
                rx.log_scalar(self.rec, t, 'margins/boundary_clearance_m', float(clear.min()))

    def on_plan(self, i: int, msg: Path) -> None:
        """Draw drone i's predicted positions."""
        pts = [(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) for ps in msg.poses]
        if pts:
            rx.log_plan(self.rec, stamp_to_s(msg.header.stamp), i, np.array(pts))

    def on_goal(self, i: int, msg: PoseStamped) -> None:
        """Draw drone i's goal."""
        p = msg.pose.position
        rx.log_goal(self.rec, i, (p.x, p.y, p.z), self.now_s())

    def on_scalar(self, series: str, msg: Float64) -> None:
        """Log a monitor or solver value at the current ROS time."""
        rx.log_scalar(self.rec, self.now_s(), series, msg.data)

    def close(self) -> None:
        """Flush and disconnect the recording (finishes the .rrd file in mode save)."""
        if self.closed:
            return
        self.closed = True
        self.rec.flush()
        self.rec.disconnect()


def main(argv=None) -> int:
    """Entry point of ``rerun_bridge``."""
    return run_node(RerunBridge, argv, 'rerun_bridge', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros rerun_bridge --ros-args -p use_sim_time:=true -p mode:=serve '
                    '-p scenario:=config/default.yaml')


def entry():
    """Console-script entry."""
    raise SystemExit(main())
