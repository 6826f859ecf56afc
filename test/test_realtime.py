"""Process-level tests of the graph on a real-time clock: certified plans under overload, complete recordings."""

import json
import subprocess
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rostest_util import exe, isolated_env

from drone_density_ros.core.safety import SEPARATION_TOL_M
from drone_density_ros.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _swarm(args, env, timeout=300):
    run = subprocess.run([exe('swarm'), *args], env=env, capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


def test_overloaded_real_time_graph_follows_certified_plans_and_stays_separated(tmp_path):
    """Seven drones at four times real time on two cores: the coordinator cannot keep up (ticks late, skipped or
    withheld); every drone carries on along the last certified plan it got, and no pair comes closer than r_k + r_l
    at any tick. (The guarantee needs commands delivered before they are due: drones count the ones that were not.
    Measured 2026-12-13 with the controller of that evening: 2x now keeps up, 4x gives 74 % of ticks on time, 3
    withheld, 0 late commands.)
    """
    env = isolated_env()
    out = tmp_path / 'run'
    _swarm([str(CONFIG / 'paper_cube5_n7.yaml'), '--clock', 'realtime', '--rate', '4', '--odom-rate', '10', '--no-record',
            '--time-limit', '10', '--out', str(out)], env)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ticks_on_time_fraction'] < 0.9 or summary['late_ticks'] > 0, summary   # the overload happened
    assert summary['violations'] == 0 and summary['bounds_live']['violations'] == 0, summary
    assert summary['min_separation_margin_m'] >= -SEPARATION_TOL_M


def test_recording_holds_every_odometry_message_published(tmp_path):
    """Composed real-time graph with the recorder: per drone, the bag holds exactly the odometry messages the
    simulator published (the initial state included), read back with the mcap library.
    """
    env = isolated_env()
    out = tmp_path / 'run'
    sc = load_scenario(CONFIG / 'paper_cube5_n4.yaml')
    _swarm([str(CONFIG / 'paper_cube5_n4.yaml'), '--composed', '--clock', 'realtime', '--odom-rate', '50',
            '--time-limit', '3', '--out', str(out)], env)
    summary = json.loads((out / 'summary.json').read_text())
    published = summary['odom_published']
    assert sorted(published) == [f'/drone_{i}/odom' for i in range(sc.n)]
    counts = {}
    stamps = {}
    with open(out / 'bag' / 'bag_0.mcap', 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(published)):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            stamps.setdefault(channel.topic, []).append(message.log_time)
    assert counts == published, (counts, published)
    assert all(n >= 3 * 50 for n in published.values())           # 50 Hz over at least 3 s of ROS time
    assert all(np.all(np.diff(s) >= 0) for s in stamps.values())
