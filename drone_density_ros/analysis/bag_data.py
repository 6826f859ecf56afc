"""Load a recorded bag into numpy arrays, without ROS: odometry, goals, plans, controller and monitor data.

Topics read (the graph of :mod:`drone_density_ros.nodes`; everything else is only counted):

==============================  ==================================  ===========================================
topic                           type                                kept as
==============================  ==================================  ===========================================
``/drone_<i>/odom``             nav_msgs/msg/Odometry               :class:`OdomSeries` (header stamps, deduplicated);
                                                                    ``/drone_<i>/ground_truth`` instead where the
                                                                    bag has it (uncertainty: the true states)
``/drone_<i>/goal``             geometry_msgs/msg/PoseStamped       :class:`GoalSeries`
``/drone_<i>/plan``             nav_msgs/msg/Path                   :class:`PlanSeries` (H+1 predicted positions)
``/coordinator/stats``          std_msgs/msg/String (JSON)          list of dicts, plus ``log_time_s``
``/coordinator/solve_time_ms``  std_msgs/msg/Float64                :class:`Series`
``/monitor/<name>``             std_msgs/msg/Float64                :class:`Series` under ``monitor[name]``
``/monitor/outcome``            std_msgs/msg/String                 list of (log time [s], outcome)
``/monitor/summary``            std_msgs/msg/String (JSON)          list of (log time [s], dict)
``/diagnostics``                diagnostic_msgs/msg/DiagnosticArray list of :class:`DiagnosticRecord`
``/monitor/markers``            visualization_msgs/msg/MarkerArray  safety radii of the ``safety_spheres`` markers
==============================  ==================================  ===========================================

Times are ROS (sim) time in seconds: header stamps where the message has one, else log times.
The scenario the recorder stored in the bag (``custom_data`` ``scenario_yaml``) is parsed too.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.scenario import Scenario, scenario_from_dict
from ..core.config_checks import ConfigError
from ..core.yaml_safe import parse_yaml
from ..io import BagReadError, read_bag, topic_summary
from ..io.bag_files import bag_files, has_footer, read_metadata_yaml

__all__ = ['OdomSeries', 'GoalSeries', 'PlanSeries', 'Series', 'DiagnosticRecord', 'BagData', 'load_bag',
           'ODOM_TYPE', 'TRUNCATED_ADVICE']

ODOM_TYPE = 'nav_msgs/msg/Odometry'
TRUNCATED_ADVICE = 'the bag is truncated (recorder killed or disk full); repair it with: bag_check BAG --recover NEW_FOLDER'

_DRONE_TOPIC = re.compile(r'^/drone_(\d+)/(odom|ground_truth|goal|plan)$')
_TYPES = {'odom': ODOM_TYPE, 'ground_truth': ODOM_TYPE, 'goal': 'geometry_msgs/msg/PoseStamped', 'plan': 'nav_msgs/msg/Path'}
_FLOAT = 'std_msgs/msg/Float64'
_STRING = 'std_msgs/msg/String'
_SPHERE = 2
"""visualization_msgs/Marker.SPHERE."""


def _stamp_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def _stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class OdomSeries:
    """One drone's odometry, one row per distinct header stamp (the last message of a stamp wins).

    Attributes
    ----------
    stamps_ns : array (T,) of int64
        Header stamps [ns of ROS time], increasing.
    positions : array (T, 3)
        Positions [m; world frame].
    velocities : array (T, 3)
        Velocities [m/s; world frame].
    messages : int
        Messages read (repeats of a stamp included).
    """

    stamps_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    messages: int = 0

    @property
    def times_s(self) -> np.ndarray:
        """Header stamps [s]."""
        return self.stamps_ns * 1e-9


@dataclass
class GoalSeries:
    """The goals published for one drone.

    Attributes
    ----------
    times_s : array (K,)
        Log times [s].
    positions : array (K, 3)
        Goal positions [m; world frame].
    """

    times_s: np.ndarray
    positions: np.ndarray

    @property
    def last(self) -> np.ndarray:
        """The latest goal [m]."""
        return self.positions[-1]


@dataclass
class PlanSeries:
    """The coordinator's predicted positions for one drone.

    Attributes
    ----------
    times_s : array (K,)
        Header stamps of the plans [s] (the tick they were computed at).
    positions : list of array (H+1, 3)
        Predicted positions [m], h = 0..H.
    """

    times_s: np.ndarray
    positions: list


@dataclass
class Series:
    """A scalar time series.

    Attributes
    ----------
    times_s : array (K,)
        Log times [s].
    values : array (K,)
        Values (the unit is the topic's, e.g. metres for ``min_separation_m``).
    """

    times_s: np.ndarray
    values: np.ndarray


@dataclass
class DiagnosticRecord:
    """One diagnostic_msgs/DiagnosticStatus of a DiagnosticArray.

    Attributes
    ----------
    time_s : float
        Header stamp of the array [s].
    name, message, hardware_id : str
        As published.
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE.
    values : dict of str to str
        The key-values.
    """

    time_s: float
    name: str
    level: int
    message: str
    hardware_id: str
    values: dict


@dataclass
class BagData:
    """What :func:`load_bag` read from a bag.

    Attributes
    ----------
    path : str
        The bag.
    message_counts : dict of str to int
        Messages per topic (every topic).
    types : dict of str to str
        Type of every topic.
    start_s, end_s : float
        First and last log time [s].
    odom, goals, plans : dict of int to series
        Per drone index i.
    stats : list of dict
        ``/coordinator/stats`` JSON objects, each with ``log_time_s`` added.
    solve_time_ms : Series or None
        ``/coordinator/solve_time_ms``.
    monitor : dict of str to Series
        ``/monitor/<name>`` Float64 topics by name.
    outcome : list of (float, str)
        ``/monitor/outcome`` values with their log times [s].
    summary : list of (float, dict)
        ``/monitor/summary`` JSON objects with their log times [s].
    coordinator_status : list of (float, str)
        ``/coordinator/status`` values.
    diagnostics : list of DiagnosticRecord
        Every status of every ``/diagnostics`` array.
    marker_radii : dict of int to float
        Safety radius [m] of drone i from the monitor's ``safety_spheres`` markers (scale / 2).
    custom_data : dict of str to str
        ``metadata.yaml`` custom_data.
    scenario : Scenario or None
        The scenario stored by the recorder (custom_data ``scenario_yaml``), if any and valid.
    scenario_error : str or None
        Why the stored scenario could not be used.
    """

    path: str
    message_counts: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    start_s: float = 0.0
    end_s: float = 0.0
    odom: dict = field(default_factory=dict)
    goals: dict = field(default_factory=dict)
    plans: dict = field(default_factory=dict)
    stats: list = field(default_factory=list)
    solve_time_ms: Series | None = None
    monitor: dict = field(default_factory=dict)
    outcome: list = field(default_factory=list)
    summary: list = field(default_factory=list)
    coordinator_status: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    marker_radii: dict = field(default_factory=dict)
    custom_data: dict = field(default_factory=dict)
    scenario: Scenario | None = None
    scenario_error: str | None = None

    @property
    def drone_ids(self) -> list[int]:
        """Indices i of the drones with odometry, sorted."""
        return sorted(self.odom)


def _wanted_topics(types: dict[str, str]) -> dict[str, str]:
    """The topics load_bag decodes, with the role of each. A bag with ``/drone_<i>/ground_truth`` (a run under an
    ``uncertainty:`` section, where ``odom`` is what the odometry says) is read from those: the true states.
    """
    out = {}
    truth = any(_DRONE_TOPIC.match(t) and _DRONE_TOPIC.match(t).group(2) == 'ground_truth' and ty == ODOM_TYPE
                for t, ty in types.items())
    for topic, type_name in types.items():
        m = _DRONE_TOPIC.match(topic)
        if m and type_name == _TYPES[m.group(2)]:
            kind = m.group(2)
            if kind in ('odom', 'ground_truth'):
                if (kind == 'ground_truth') == truth:
                    out[topic] = 'odom'
            else:
                out[topic] = kind
        elif topic == '/coordinator/stats' and type_name == _STRING:
            out[topic] = 'stats'
        elif topic == '/coordinator/solve_time_ms' and type_name == _FLOAT:
            out[topic] = 'solve_time'
        elif topic == '/coordinator/status' and type_name == _STRING:
            out[topic] = 'status'
        elif topic == '/monitor/outcome' and type_name == _STRING:
            out[topic] = 'outcome'
        elif topic == '/monitor/summary' and type_name == _STRING:
            out[topic] = 'summary'
        elif topic.startswith('/monitor/') and topic.count('/') == 2 and type_name == _FLOAT:
            out[topic] = 'monitor'
        elif topic == '/diagnostics' and type_name == 'diagnostic_msgs/msg/DiagnosticArray':
            out[topic] = 'diagnostics'
        elif topic == '/monitor/markers' and type_name == 'visualization_msgs/msg/MarkerArray':
            out[topic] = 'markers'
    return out


def _json(text: str) -> dict | None:
    """A JSON object, or None if the text is not one."""
    try:
        value = json.loads(text)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def load_bag(path: str | os.PathLike, require_odometry: bool = True) -> BagData:
    """Read the drone, controller and monitor topics of a complete bag.

    Parameters
    ----------
    path : str or os.PathLike
        A bag folder or ``.mcap`` file.
    require_odometry : bool
        Raise unless at least one ``/drone_<i>/odom`` (nav_msgs/msg/Odometry) topic has messages.

    Returns
    -------
    BagData
        The arrays and records (see the module docstring).

    Raises
    ------
    BagReadError
        For a missing path, a file that is not MCAP, a truncated bag (the message says how to
        recover it), undecodable messages, or a bag without drone odometry (the message names
        what is missing and what the bag has).
    """
    files = bag_files(path)
    for f in files:
        if not has_footer(f):
            raise BagReadError(f, TRUNCATED_ADVICE)
    summary = topic_summary(path)
    data = BagData(path=os.fspath(path), message_counts={t: n for t, (_, n) in summary.items()},
                   types={t: ty for t, (ty, _) in summary.items()})
    _read_custom_data(Path(path), data)
    roles = _wanted_topics(data.types)
    odom_topics = [t for t, r in roles.items() if r == 'odom' and data.message_counts.get(t)]
    if require_odometry and not odom_topics:
        have = ', '.join(f'{t} [{ty}]' for t, ty in sorted(data.types.items())) or 'no topics'
        raise BagReadError(path, f'the bag has no drone odometry: needs /drone_<i>/odom topics of type {ODOM_TYPE} '
                                 f'with messages; it has {have}')
    odom: dict[int, dict[int, tuple]] = {}
    odom_counts: dict[int, int] = {}
    goals: dict[int, list] = {}
    plans: dict[int, list] = {}
    monitor: dict[str, list] = {}
    solve: list = []
    first = last = None
    for msg in read_bag(path, topics=sorted(roles)):
        t_log = msg.log_time_ns * 1e-9
        first = t_log if first is None else min(first, t_log)
        last = t_log if last is None else max(last, t_log)
        role = roles[msg.topic]
        m = msg.msg
        if role in ('odom', 'goal', 'plan'):
            i = int(_DRONE_TOPIC.match(msg.topic).group(1))
            if role == 'odom':
                p, v = m.pose.pose.position, m.twist.twist.linear
                odom.setdefault(i, {})[_stamp_ns(m.header.stamp)] = (p.x, p.y, p.z, v.x, v.y, v.z)
                odom_counts[i] = odom_counts.get(i, 0) + 1
            elif role == 'goal':
                p = m.pose.position
                goals.setdefault(i, []).append((t_log, (p.x, p.y, p.z)))
            else:
                pts = [(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) for ps in m.poses]
                plans.setdefault(i, []).append((_stamp_s(m.header.stamp), np.array(pts, float).reshape(-1, 3)))
        elif role == 'stats':
            obj = _json(m.data)
            if obj is not None:
                obj['log_time_s'] = t_log
                data.stats.append(obj)
        elif role == 'solve_time':
            solve.append((t_log, m.data))
        elif role == 'monitor':
            monitor.setdefault(msg.topic.rsplit('/', 1)[1], []).append((t_log, m.data))
        elif role == 'status':
            data.coordinator_status.append((t_log, m.data))
        elif role == 'outcome':
            data.outcome.append((t_log, m.data))
        elif role == 'summary':
            obj = _json(m.data)
            if obj is not None:
                data.summary.append((t_log, obj))
        elif role == 'markers':
            for mk in m.markers:
                if mk.ns == 'safety_spheres' and mk.type == _SPHERE and mk.scale.x > 0:
                    data.marker_radii[int(mk.id)] = 0.5 * float(mk.scale.x)
        elif role == 'diagnostics':
            ts = _stamp_s(m.header.stamp)
            for st in m.status:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                data.diagnostics.append(DiagnosticRecord(ts, st.name, level, st.message, st.hardware_id,
                                                         {kv.key: kv.value for kv in st.values}))
    data.start_s, data.end_s = first or 0.0, last or 0.0
    for i, rows in odom.items():
        stamps = np.array(sorted(rows), dtype=np.int64)
        arr = np.array([rows[s] for s in stamps], float).reshape(-1, 6)
        data.odom[i] = OdomSeries(stamps, arr[:, :3], arr[:, 3:], odom_counts[i])
    for i, rows in goals.items():
        data.goals[i] = GoalSeries(np.array([r[0] for r in rows]), np.array([r[1] for r in rows], float).reshape(-1, 3))
    for i, rows in plans.items():
        data.plans[i] = PlanSeries(np.array([r[0] for r in rows]), [r[1] for r in rows])
    for name, rows in monitor.items():
        data.monitor[name] = Series(np.array([r[0] for r in rows]), np.array([r[1] for r in rows], float))
    if solve:
        data.solve_time_ms = Series(np.array([r[0] for r in solve]), np.array([r[1] for r in solve], float))
    return data


def _read_custom_data(path: Path, data: BagData) -> None:
    """custom_data of metadata.yaml and the scenario stored in it (errors kept, not raised)."""
    meta = read_metadata_yaml(path) if path.is_dir() else None
    data.custom_data = {str(k): str(v) for k, v in ((meta or {}).get('custom_data') or {}).items()}
    text = data.custom_data.get('scenario_yaml')
    if not text:
        return
    try:
        data.scenario = scenario_from_dict(parse_yaml(text, 'scenario_yaml'))
    except ConfigError as exc:
        data.scenario_error = f'the scenario stored in the bag is not valid: {exc}'
