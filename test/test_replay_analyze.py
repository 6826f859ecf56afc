"""A bag recorded (by the real recorder, over DDS) from an engine run: analyze it, replay it into fresh nodes, bad inputs.

The engine run is `simulate(paper_cube5_n4)`; the test process publishes its states as the ROS
graph would (odometry, TF, goals, plans, coordinator stats, monitor margins, /clock) while the
`recorder` executable records them. `analyze` must reproduce `simulate()`'s summary from the bag;
`replay` must reproduce the recorded topics and time for a fresh subscriber, a fresh `monitor`
(its margins against the recorded ones) and the `rerun_bridge`.
"""

import csv
import json
import shutil
import subprocess
import time

import numpy as np
import pytest
from conftest import CONFIG
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry, Path
from PIL import Image
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String
from ros_domains import next_domain
from test_recorder import BIN, StatusWatch, output, qos, ros_env, ros_node, start, stop, wait_for
from tf2_msgs.msg import TFMessage

from drone_density_ros.analysis.bag_data import load_bag
from drone_density_ros.analysis.run_metrics import AnalysisError, analyze_run
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.safety import separation_margins
from drone_density_ros.core.scenario import load_scenario
from drone_density_ros.io import BagWriter, read_bag
from drone_density_ros.nodes.common import LATCHED, WORLD_FRAME, base_frame, fill_odom, s_to_stamp

pytestmark = pytest.mark.ros

SCENARIO = CONFIG / 'paper_cube5_n4.yaml'
MONITOR_TOPICS = ('min_separation_m', 'min_margin_m', 'boundary_clearance_m')


@pytest.fixture(scope='module')
def engine_run():
    sc = load_scenario(SCENARIO)
    return sc, simulate(sc, keep_plans=True)


def monitor_values(sc, run):
    """What the monitor publishes per tick, from the core definitions: (T+1, 3) for MONITOR_TOPICS."""
    pos = run.states[:, :, :3]
    margins = separation_margins(pos, sc.radii)
    clearance = (sc.domain.clearance(pos) - sc.radii).min(axis=1)
    return np.column_stack([run.min_separation_m, margins.min(axis=1), clearance])


def stats_json(run, k, t):
    return json.dumps({'tick': k, 't': float(t), 'status': run.statuses[k], 'fallback': run.fallbacks[k] or None,
                       'verified': True, 'solve_time_ms': float(run.step_s[k] * 1000.0), 'iterations': int(run.iterations[k]),
                       'fallbacks_total': 0, 'infeasible_streak': 0})


@pytest.fixture(scope='module')
def engine_bag(engine_run, tmp_path_factory):
    """The engine run published over DDS at 50 ticks/s and recorded by the recorder executable."""
    sc, run = engine_run
    tmp = tmp_path_factory.mktemp('engine_bag')
    domain = next_domain()
    env = ros_env(domain)
    mon = monitor_values(sc, run)
    counts = {}
    with ros_node(domain) as node:
        watch = StatusWatch(node)
        pub = {'/clock': node.create_publisher(Clock, '/clock', qos(100)),
               '/tf': node.create_publisher(TFMessage, '/tf', qos()),
               '/coordinator/stats': node.create_publisher(String, '/coordinator/stats', qos()),
               '/coordinator/solve_time_ms': node.create_publisher(Float64, '/coordinator/solve_time_ms', qos()),
               '/monitor/outcome': node.create_publisher(String, '/monitor/outcome', LATCHED)}
        for i in range(sc.n):
            pub[f'/drone_{i}/odom'] = node.create_publisher(Odometry, f'/drone_{i}/odom', qos())
            pub[f'/drone_{i}/plan'] = node.create_publisher(Path, f'/drone_{i}/plan', qos())
            pub[f'/drone_{i}/goal'] = node.create_publisher(PoseStamped, f'/drone_{i}/goal', LATCHED)
        for name in MONITOR_TOPICS:
            pub[f'/monitor/{name}'] = node.create_publisher(Float64, f'/monitor/{name}', qos())

        def send(topic, msg):
            pub[topic].publish(msg)
            counts[topic] = counts.get(topic, 0) + 1

        rec = start('recorder', ['--ros-args', '-p', 'use_sim_time:=true', '-p', f'output_dir:={tmp}', '-p', 'bag_name:=engine',
                                 '-p', f'scenario:={SCENARIO}', '-p', "exclude:=['^/rosout$', '^/parameter_events$']",
                                 '-p', 'status_period_s:=0.2'], env, tmp)
        try:
            wait_for(lambda: pub['/clock'].get_subscription_count() >= 2
                     and all(p.get_subscription_count() >= 1 for p in pub.values()), 60, 'the recorder to subscribe')
            send('/clock', Clock(clock=s_to_stamp(0.0)))
            for i in range(sc.n):
                g = PoseStamped()
                g.header.stamp, g.header.frame_id = s_to_stamp(0.0), WORLD_FRAME
                g.pose.position.x, g.pose.position.y, g.pose.position.z = (float(v) for v in sc.goals[i])
                g.pose.orientation.w = 1.0
                send(f'/drone_{i}/goal', g)
            send('/monitor/outcome', String(data='running'))
            next_wall = time.monotonic()
            for k, t in enumerate(run.times):
                stamp = s_to_stamp(float(t))
                if k:
                    send('/clock', Clock(clock=stamp))
                tf = TFMessage()
                for i in range(sc.n):
                    send(f'/drone_{i}/odom', fill_odom(Odometry(), run.states[k, i], stamp, base_frame(i)))
                    tr = TransformStamped()
                    tr.header.stamp, tr.header.frame_id, tr.child_frame_id = stamp, WORLD_FRAME, base_frame(i)
                    tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = \
                        (float(v) for v in run.states[k, i, :3])
                    tr.transform.rotation.w = 1.0
                    tf.transforms.append(tr)
                send('/tf', tf)
                if k < len(run.inputs):
                    for i in range(sc.n):
                        path = Path()
                        path.header.stamp, path.header.frame_id = stamp, WORLD_FRAME
                        for h, xs in enumerate(run.plans[k][i]):
                            ps = PoseStamped()
                            ps.header.stamp, ps.header.frame_id = s_to_stamp(float(t) + h * sc.dt), WORLD_FRAME
                            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in xs)
                            ps.pose.orientation.w = 1.0
                            path.poses.append(ps)
                        send(f'/drone_{i}/plan', path)
                    send('/coordinator/stats', String(data=stats_json(run, k, t)))
                    send('/coordinator/solve_time_ms', Float64(data=float(run.step_s[k] * 1000.0)))
                for name, v in zip(MONITOR_TOPICS, mon[k]):
                    send(f'/monitor/{name}', Float64(data=float(v)))
                next_wall += 0.02
                time.sleep(max(0.0, next_wall - time.monotonic()))
            send('/monitor/outcome', String(data=run.outcome))
            wait_for(lambda: all(watch.written(t) >= n for t, n in counts.items()), 60, 'the recorder to write everything')
        finally:
            rc = stop(rec)
    assert rc == 0, output(rec)
    return tmp / 'engine', counts


def run_exe(exe, *args, timeout=120, env=None):
    return subprocess.run([str(BIN / exe), *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env)


# -- analyze ---------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def analyzed(engine_bag, tmp_path_factory):
    bag, _ = engine_bag
    out = tmp_path_factory.mktemp('analysis') / 'out'
    res = run_exe('analyze', bag, '--out', out)
    assert res.returncode == 0, res.stderr
    return out, json.loads((out / 'metrics.json').read_text()), res


def test_analyze_metrics_match_the_engine_summary(engine_run, engine_bag, analyzed):
    sc, run = engine_run
    s = run.summary()
    _, m, res = analyzed
    assert m['outcome'] == s['outcome'] == 'reached' and m['outcome_source'] == 'monitor'
    assert m['scenario'] == sc.name and m['scenario_source'] == 'bag' and m['radii_source'] == 'scenario'
    assert m['resampled'] is False and m['samples'] == len(run.times)
    assert m['steps'] == s['steps'] and m['time_to_goal_s'] == pytest.approx(s['time_to_goal_s'], abs=1e-9)
    for key in ('min_separation_m', 'min_separation_margin_m', 'max_distance_m', 'mean_pairwise_distance_m',
                'mean_step_distance_m', 'jerk_integral_m2ps5', 'jerk_mean_mps3', 'final_goal_distance_max_m'):
        assert m[key] == pytest.approx(s[key], rel=1e-12, abs=1e-12), key
    assert m['solve_time_ms_mean'] == pytest.approx(s['step_ms_mean'], rel=1e-12)
    assert m['solve_time_ms_p95'] == pytest.approx(s['step_ms_p95'], rel=1e-12)
    assert m['solve_time_ms_max'] == pytest.approx(s['step_ms_max'], rel=1e-12)
    assert m['fallbacks'] == s['fallbacks'] == 0
    assert m['violations'] == [] and m['violation_samples'] == s['violations'] == 0
    # between the samples, in continuous time: the same minima as the engine (constant acceleration per step)
    assert m['min_separation_margin_ct_m'] == pytest.approx(s['min_separation_margin_ct_m'], abs=1e-9)
    assert m['min_boundary_clearance_ct_m'] == pytest.approx(s['min_clearance_margin_ct_m'], abs=1e-9)
    assert m['violations_between_samples'] == m['airspace_violations'] == 0
    assert m['monitor']['min_separation_m']['min'] == pytest.approx(s['min_separation_m'], rel=1e-12)
    _, counts = engine_bag
    for topic, n in counts.items():
        assert m['message_counts'][topic] == n, topic
    assert 'outcome     reached (from monitor)' in res.stdout


def test_analyze_writes_csv_figures_and_a_valid_rrd(engine_run, analyzed):
    sc, run = engine_run
    out, m, _ = analyzed
    rows = list(csv.DictReader(open(out / 'runs.csv')))
    assert len(rows) == 1 and rows[0]['outcome'] == 'reached' and int(rows[0]['steps']) == len(run.inputs)
    assert float(rows[0]['min_separation_m']) == pytest.approx(m['min_separation_m'], rel=1e-15)
    margins = list(csv.DictReader(open(out / 'margins.csv')))
    assert len(margins) == len(run.times)
    assert [float(r['min_margin_m']) for r in margins] == pytest.approx(list(run.min_margin_m), abs=1e-12)
    assert float(margins[-1]['t_s']) == pytest.approx(run.times[-1])
    for name in ('trajectories_3d.png', 'separation.png', 'margins.png'):
        with Image.open(out / name) as img:
            assert img.format == 'PNG' and img.size[0] > 500 and img.size[1] > 300
            pixels = np.asarray(img.convert('RGB').resize((64, 64))).reshape(-1, 3)
            assert len(np.unique(pixels, axis=0)) > 20, f'{name} looks blank'
    rerun = shutil.which('rerun')
    assert rerun, 'the rerun CLI (rerun-sdk) is not on PATH'
    res = subprocess.run([rerun, 'rrd', 'verify', str(out / 'recording.rrd')], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rows = rrd_rows(out / 'recording.rrd')
    for i in range(sc.n):
        assert rows.get(f'/world/drones/drone_{i}') == len(run.times)
        assert rows.get(f'/world/plans/drone_{i}') == len(run.inputs)
    assert rows.get('/margins/min_margin_m', 0) >= len(run.times)


def rrd_rows(path):
    """Rows per entity path of an .rrd file (from `rerun rrd print`)."""
    res = subprocess.run([shutil.which('rerun'), 'rrd', 'print', str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rows = {}
    for line in res.stdout.splitlines():
        if line.startswith('Chunk(') and ' rows ' in line:
            n = int(line.split(' with ', 1)[1].split(' rows', 1)[0])
            entity = line.split(' - ')[1].strip()
            rows[entity] = rows.get(entity, 0) + n
    return rows


def test_outcome_is_classified_from_the_trajectory_without_the_monitor(engine_run, engine_bag):
    sc, run = engine_run
    data = load_bag(engine_bag[0])
    data.outcome = []                                        # as if no monitor had run
    res = analyze_run(data, sc)
    assert res.metrics['outcome'] == 'reached' and res.metrics['outcome_source'] == 'classified'
    assert res.metrics['time_to_goal_s'] == pytest.approx(run.summary()['time_to_goal_s'], abs=1e-9)
    data.scenario = None
    with pytest.raises(AnalysisError, match='--scenario FILE'):
        analyze_run(data, None)                              # no scenario, markers or diagnostics: radii unknown
    data.marker_radii = {i: 1.0 for i in range(sc.n)}       # as the monitor's safety_spheres markers give them
    unknown = analyze_run(data, None).metrics
    assert unknown['outcome'] == 'unknown' and unknown['outcome_source'] == 'none' and unknown['radii_source'] == 'markers'
    assert unknown['min_separation_m'] == pytest.approx(run.summary()['min_separation_m'], rel=1e-12)


# -- replay ----------------------------------------------------------------------------------------

class Collector:
    """Counts and keeps messages of a fresh subscriber."""

    def __init__(self, node, sc):
        self.node = node
        self.odom = {i: [] for i in range(sc.n)}
        self.plans = {i: 0 for i in range(sc.n)}
        self.clock = []
        self.stats = []
        for i in range(sc.n):
            node.create_subscription(Odometry, f'/drone_{i}/odom', lambda m, i=i: self.odom[i].append(m), qos())
            node.create_subscription(Path, f'/drone_{i}/plan', lambda m, i=i: self.plans.__setitem__(i, self.plans[i] + 1), qos())
        node.create_subscription(Clock, '/clock', lambda m: self.clock.append(m.clock.sec + m.clock.nanosec * 1e-9), qos())
        node.create_subscription(String, '/coordinator/stats', lambda m: self.stats.append(json.loads(m.data)), qos())


def stamp_s(msg) -> float:
    """A message's header stamp [s]."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def on_summary(fresh, msg):
    s = json.loads(msg.data)
    fresh[round(float(s['t']), 6)] = s


@pytest.mark.slow
def test_replay_into_a_fresh_subscriber_monitor_and_rerun_bridge(engine_run, engine_bag, tmp_path):
    sc, run = engine_run
    bag, counts = engine_bag
    domain = next_domain()
    env = ros_env(domain)
    mon = monitor_values(sc, run)
    have_monitor = run_exe('monitor', '--help', timeout=60).returncode == 0
    with ros_node(domain, sim_time=True) as node:
        got = Collector(node, sc)
        fresh = {}                                         # the fresh monitor's evaluations by tick
        outcome = []
        node.create_subscription(String, '/monitor/summary', lambda m: on_summary(fresh, m), qos())
        node.create_subscription(String, '/monitor/outcome', lambda m: outcome.append(m.data), LATCHED)
        procs = []
        try:
            if have_monitor:
                procs.append(start('monitor', ['--ros-args', '-p', f'scenario:={SCENARIO}', '-p', 'lockstep:=true',
                                               '-p', 'use_sim_time:=true', '-p', 'finite_packing:=false'], env, tmp_path))
                wait_for(lambda: outcome[-1:] == ['running'], 60, 'the fresh monitor to start')
            procs.append(start('rerun_bridge', ['--ros-args', '-p', 'mode:=save', '-p', f'save_path:={tmp_path / "live.rrd"}',
                                                '-p', f'scenario:={SCENARIO}', '-p', 'use_sim_time:=true'], env, tmp_path))
            # --delay: discovery of the replay's ~40 writers by this node, the monitor and the bridge before the first
            # message (volatile readers get nothing published before they match). With 3 s, 2 of 153 odometry
            # messages per drone were missing in about one full-suite run in three here (which ones was not
            # captured; late matching is the likely cause): the failure message now prints the stamps
            replay = start('replay', [bag, '--rate', '2', '--delay', '8', '--exclude', '^/monitor/', '^/diagnostics$'],
                           env, tmp_path)
            wait_for(lambda: got.odom[0], 60, 'the replay to start')
            late_goal = []                                 # latched: a subscriber that joins during the replay gets it
            node.create_subscription(PoseStamped, '/drone_0/goal', lambda m: late_goal.append(m), LATCHED)
            assert replay.wait(120) == 0, output(replay)
            wait_for(lambda: all(len(v) == len(run.times) for v in got.odom.values()), 20,
                     lambda: f'all odometry ({len(run.times)} per drone; got {[len(v) for v in got.odom.values()]}, '
                             f'drone 0 stamps {[round(stamp_s(m), 2) for m in got.odom[0][:3]]} .. '
                             f'{[round(stamp_s(m), 2) for m in got.odom[0][-3:]]})')
            if have_monitor:
                wait_for(lambda: outcome[-1:] == ['reached'], 20, lambda: f'the fresh monitor\'s outcome (got {outcome})')
        finally:
            codes = [stop(p) for p in procs]
        ros_now = node.get_clock().now().nanoseconds * 1e-9
    assert codes == [0] * len(procs), [output(p) for p in procs]
    # the fresh subscriber saw exactly the recorded messages, in order, and the recorded time
    recorded = {i: [m.msg for m in read_bag(bag, topics=[f'/drone_{i}/odom'])] for i in range(sc.n)}
    for i in range(sc.n):
        assert len(got.odom[i]) == counts[f'/drone_{i}/odom']
        assert [m.pose.pose.position.x for m in got.odom[i]] == [m.pose.pose.position.x for m in recorded[i]]
        assert np.array_equal([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in got.odom[i]],
                              run.states[:, i, :3])
        assert got.plans[i] == counts[f'/drone_{i}/plan']
    assert [s['tick'] for s in got.stats] == list(range(len(run.inputs)))
    assert got.clock[0] == pytest.approx(0.0) and got.clock[-1] == pytest.approx(run.times[-1])
    assert np.all(np.diff(got.clock) >= 0), 'the replayed /clock went backwards'
    assert ros_now == pytest.approx(run.times[-1]), 'use_sim_time subscriber does not see the recorded time'
    assert len(late_goal) == 1 and late_goal[0].pose.position.x == pytest.approx(sc.goals[0][0])
    # the rerun bridge drew every state
    res = subprocess.run([shutil.which('rerun'), 'rrd', 'verify', str(tmp_path / 'live.rrd')], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    rows = rrd_rows(tmp_path / 'live.rrd')
    drawn = [rows.get(f'/world/drones/drone_{i}', 0) for i in range(sc.n)]
    assert all(0.6 * len(run.times) <= n <= len(run.times) for n in drawn), (drawn, rows)   # best effort: may skip some
    assert rows.get('/separation/min_distance_m', 0) >= 0.5 * len(run.times), rows
    assert rows.get('/world/plans/drone_0', 0) >= 0.6 * len(run.inputs) and rows.get('/world/airspace') == 1, rows
    if not have_monitor:
        pytest.skip('the monitor executable does not answer --help here: replay into a fresh monitor not checked')
    # the fresh monitor's margins per tick equal the recorded ones
    ticks = {round(float(t), 6): k for k, t in enumerate(run.times)}
    # (its /monitor/summary publisher keeps 10 messages: a test process starved of CPU may miss some)
    assert len(fresh) >= 0.75 * len(run.times), f'got the fresh monitor\'s evaluation of {len(fresh)} of {len(run.times)} ticks'
    for t, values in fresh.items():
        k = ticks[t]
        assert [values[name] for name in MONITOR_TOPICS] == pytest.approx(list(mon[k]), abs=1e-9), t
    assert outcome[-1] == 'reached'


def test_replay_start_topics_and_loop(engine_run, engine_bag, tmp_path):
    sc, run = engine_run
    bag, _ = engine_bag
    domain = next_domain()
    env = ros_env(domain)
    with ros_node(domain) as node:
        got = Collector(node, sc)
        goals = []
        node.create_subscription(PoseStamped, '/drone_0/goal', lambda m: goals.append(m), LATCHED)
        replay = start('replay', [bag, '--rate', '10', '--start', '10', '--loop', '--delay', '3', '--topics', '^/drone_0/'],
                       env, tmp_path)
        try:
            wait_for(lambda: len(got.odom[0]) >= 2 * 49 + 5, 60, 'two passes of the last 4.8 s of drone 0')
        finally:
            rc = stop(replay)
    assert rc == 0, output(replay)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got.odom[0]]
    assert min(stamps) >= 10.0 - 1e-9 and any(b < a for a, b in zip(stamps, stamps[1:])), 'no second pass seen'
    assert all(len(v) == 0 for i, v in got.odom.items() if i) and got.stats == []     # --topics filters
    assert goals and goals[0].pose.position.x == pytest.approx(sc.goals[0][0])          # latched, recorded before --start
    assert min(got.clock) >= 10.0 - 1e-9 and any(b < a for a, b in zip(got.clock, got.clock[1:]))   # the clock jumps back


# -- bad input -------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def bad_inputs(engine_bag, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('bad')
    text = tmp / 'notes.mcap'
    text.write_text('this is not an MCAP file\n')
    cut = tmp / 'cut'
    shutil.copytree(engine_bag[0], cut)
    (cut / 'engine_0.mcap').write_bytes((engine_bag[0] / 'engine_0.mcap').read_bytes()[:40_000])
    clock_only = tmp / 'clock_only'
    with BagWriter(clock_only) as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        w.write('/clock', serialize_message(Clock()), 1)
    bad_scenario = tmp / 'bad.yaml'
    bad_scenario.write_text('domain: {type: cube, side: 5}\nv_max: -1\nu_max: 3\ndrones: {count: 2, radius: 1}\n')
    return {'missing': tmp / 'nothing_here', 'text': text, 'cut': cut, 'clock_only': clock_only, 'bad_scenario': bad_scenario}


def one_line_error(res):
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert 'Traceback' not in res.stderr and len(lines) == 1, res.stderr
    return lines[0]


@pytest.mark.parametrize('kind', ['missing', 'text', 'cut', 'clock_only'])
def test_analyze_bad_input_is_one_line_and_nonzero(bad_inputs, kind, tmp_path):
    res = run_exe('analyze', bad_inputs[kind], '--out', tmp_path / 'out')
    assert res.returncode == 2
    line = one_line_error(res)
    expected = {'missing': 'no such file', 'text': 'not an MCAP file', 'cut': 'bag_check BAG --recover',
                'clock_only': 'no drone odometry'}[kind]
    assert expected in line and str(bad_inputs[kind]) in line, line


def test_analyze_bad_scenario_is_one_line(engine_bag, bad_inputs, tmp_path):
    res = run_exe('analyze', engine_bag[0], '--scenario', bad_inputs['bad_scenario'], '--out', tmp_path)
    assert res.returncode == 2 and 'v_max' in one_line_error(res)


@pytest.mark.parametrize('kind', ['missing', 'text', 'cut'])
def test_replay_and_bag_check_bad_input(bad_inputs, kind):
    env = ros_env(next_domain())
    res = run_exe('replay', bad_inputs[kind], env=env)
    assert res.returncode == 2 and str(bad_inputs[kind]) in one_line_error(res)
    res = run_exe('bag_check', bad_inputs[kind])
    if kind == 'cut':
        assert res.returncode == 1 and 'TRUNCATED' in res.stdout and 'Traceback' not in res.stderr
    else:
        assert res.returncode == 2 and str(bad_inputs[kind]) in one_line_error(res)
