"""The rerun views in a real browser: headless Chromium screenshots of rerun's web viewer.

1. ``analyze`` writes recording.rrd from a bag; ``rerun --serve-web`` serves it.
2. ``rerun_bridge`` in mode ``serve`` streams live odometry from DDS.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``), so the test
waits in real time until the WebAssembly viewer has drawn (``--screenshot`` alone returns the
loading screen). The 3-D view counts as drawn when every drone's colour covers a patch of the
view, which the loading screen (dark grey, no saturated colour) never does. Screenshots are kept in
``test/artifacts/``.
"""

import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from nav_msgs.msg import Odometry
from PIL import Image
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from test_recorder import BIN, output, qos, ros_env, ros_node, start, stop, wait_for
from ros_domains import next_domain

from drone_density_ros.analysis.figures import drone_color
from drone_density_ros.io import BagWriter
from drone_density_ros.nodes.common import base_frame, fill_odom, s_to_stamp

pytestmark = [pytest.mark.ros, pytest.mark.wallclock]     # wallclock: run alone, after the rest

ARTIFACTS = ROOT / 'test' / 'artifacts'
CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')
SCENARIO = """\
name: browser_check
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
drones:
  - {radius: 0.7, start: [1.0, 1.0, 1.0], goal: [1.0, 1.0, 4.0]}
  - {radius: 0.7, start: [4.0, 1.0, 1.0], goal: [4.0, 1.0, 4.0]}
  - {radius: 0.7, start: [1.0, 4.0, 1.0], goal: [1.0, 4.0, 4.0]}
  - {radius: 0.7, start: [4.0, 4.0, 1.0], goal: [4.0, 4.0, 4.0]}
"""
STARTS = np.array([[1.0, 1.0, 1.0], [4.0, 1.0, 1.0], [1.0, 4.0, 1.0], [4.0, 4.0, 1.0]])
GOALS = STARTS + [0.0, 0.0, 3.0]

needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason='chromium is not installed (Debian: apt-get install -y chromium)')


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def states_at(k, steps):
    """Straight-line motion from start to 60 % of the way to the goal, (4, 6)."""
    a = 0.6 * k / (steps - 1)
    pos = STARTS + a * (GOALS - STARTS)
    vel = 0.6 * (GOALS - STARTS) / ((steps - 1) * 0.1)
    return np.hstack([pos, vel])


class Chromium:
    """Headless Chromium driven over the DevTools protocol on a pipe (fd 3: commands in, fd 4: replies out)."""

    def __init__(self, profile, url, width=1280, height=800):
        cmd_r, self._cmd_w = os.pipe()
        self._res_r, res_w = os.pipe()

        def child_fds():
            os.dup2(cmd_r, 3)
            os.dup2(res_w, 4)

        args = [CHROMIUM, '--headless', '--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
                '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run',
                '--disable-dev-shm-usage', f'--user-data-dir={profile}', f'--window-size={width},{height}',
                '--remote-debugging-pipe', url]
        self.log = open(Path(profile).with_suffix('.log'), 'w')
        self.proc = subprocess.Popen(args, preexec_fn=child_fds, pass_fds=(3, 4), stdout=self.log, stderr=self.log,
                                     start_new_session=True)
        os.close(cmd_r)
        os.close(res_w)
        self._buf = b''
        self._id = 0
        page = next(t for t in self.call('Target.getTargets')['targetInfos'] if t['type'] == 'page')
        self.session = self.call('Target.attachToTarget', {'targetId': page['targetId'], 'flatten': True})['sessionId']
        self.call('Emulation.setDeviceMetricsOverride', {'width': width, 'height': height, 'deviceScaleFactor': 1,
                                                         'mobile': False}, session=True)

    def call(self, method, params=None, session=False, timeout=60):
        self._id += 1
        msg = {'id': self._id, 'method': method, 'params': params or {}}
        if session:
            msg['sessionId'] = self.session
        os.write(self._cmd_w, json.dumps(msg).encode() + b'\0')
        end = time.monotonic() + timeout
        while True:
            while b'\0' in self._buf:
                line, self._buf = self._buf.split(b'\0', 1)
                reply = json.loads(line)
                if reply.get('id') == self._id:
                    if 'error' in reply:
                        raise AssertionError(f'{method}: {reply["error"]}')
                    return reply['result']
            import select
            ready, _, _ = select.select([self._res_r], [], [], max(0.0, end - time.monotonic()))
            if not ready:
                raise AssertionError(f'chromium did not answer {method} within {timeout} s')
            chunk = os.read(self._res_r, 1 << 20)
            if not chunk:
                raise AssertionError(f'chromium exited (code {self.proc.poll()})')
            self._buf += chunk

    def screenshot(self):
        for _ in range(50):                          # right after start the page may not be committed yet
            try:
                data = self.call('Page.captureScreenshot', {'format': 'png'}, session=True, timeout=120)['data']
                break
            except AssertionError as exc:
                if 'Not attached' not in str(exc):
                    raise
                time.sleep(0.2)
        return Image.open(io.BytesIO(base64.b64decode(data))).convert('RGB')

    def canvas_visible(self):
        """Whether rerun's viewer has started (its canvas is shown once the Wasm app runs)."""
        js = "(() => { const c = document.getElementById('the_canvas_id'); return !!c && c.classList.contains('visible'); })()"
        res = self.call('Runtime.evaluate', {'expression': js, 'returnByValue': True}, session=True)
        return bool(res.get('result', {}).get('value'))

    def close(self):
        try:
            self.call('Browser.close', timeout=10)
        except AssertionError:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        self.log.close()


def _hue(rgb):
    """Hue [deg], saturation and value of RGB rows in [0, 255]."""
    x = np.asarray(rgb, float) / 255.0
    mx, mn = x.max(axis=-1), x.min(axis=-1)
    c = mx - mn
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    with np.errstate(invalid='ignore', divide='ignore'):
        h = np.where(mx == r, ((g - b) / c) % 6, np.where(mx == g, (b - r) / c + 2, (r - g) / c + 4)) * 60.0
        s = np.where(mx > 0, c / mx, 0.0)
    return np.nan_to_num(h), s, mx


def drone_pixels(img, n=4):
    """Pixels of each drone colour (hue within 10 deg, saturated) in the left 60 % (the 3-D view)."""
    a = np.asarray(img)[:, : int(0.6 * img.size[0])].reshape(-1, 3)
    h, s, v = _hue(a)
    counts = []
    for i in range(n):
        ref = drone_color(i).lstrip('#')
        hr, _, _ = _hue([int(ref[k:k + 2], 16) for k in (0, 2, 4)])
        dh = np.abs((h - float(hr) + 180.0) % 360.0 - 180.0)
        counts.append(int(np.count_nonzero((dh < 10) & (s > 0.45) & (v > 0.25))))
    return counts


def screenshot_when_drawn(url, profile, artifact, timeout=150, n=4, min_pixels=150):
    """Open url, screenshot every 2 s until every drone colour covers min_pixels; keep the last shot as artifact."""
    browser = Chromium(profile, url)
    try:
        first = browser.screenshot()                 # the loading screen, for reference
        end = time.monotonic() + timeout
        while time.monotonic() < end and not browser.canvas_visible():
            time.sleep(0.5)                          # the Wasm viewer is still loading: screenshots would only cost time
        shot = first
        while time.monotonic() < end:
            time.sleep(1.5)
            shot = browser.screenshot()
            if min(drone_pixels(shot, n)) >= min_pixels:
                break
    finally:
        browser.close()
    ARTIFACTS.mkdir(exist_ok=True)
    shot.save(artifact)
    return first, shot


def assert_drawn(first, shot, artifact, n=4):
    counts = drone_pixels(shot, n)
    assert min(counts) >= 150, f'the 3-D view shows no drones (pixels per drone colour {counts}); see {artifact}'
    assert max(drone_pixels(first, n)) < 50 or first.tobytes() != shot.tobytes()
    contrast = np.asarray(shot.convert('L')).std()
    assert contrast > 10.0, f'the screenshot is almost uniform (the loading screen?); see {artifact}'


@needs_chromium
def test_recording_rrd_in_the_web_viewer(tmp_path):
    steps = 30
    bag = tmp_path / 'browser_bag'
    with BagWriter(bag, custom_data={'scenario_yaml': SCENARIO}) as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i in range(4):
            w.add_topic(f'/drone_{i}/odom', 'nav_msgs/msg/Odometry')
        for k in range(steps):
            t = 0.1 * k
            ns = int(round(t * 1e9))
            w.write('/clock', serialize_message(Clock(clock=s_to_stamp(t))), ns)
            x = states_at(k, steps)
            for i in range(4):
                w.write(f'/drone_{i}/odom', serialize_message(fill_odom(Odometry(), x[i], s_to_stamp(t), base_frame(i))), ns)
    out = tmp_path / 'analysis'
    res = subprocess.run([str(BIN / 'analyze'), str(bag), '--out', str(out), '--no-figures'], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    grpc, web = free_port(), free_port()
    serve = subprocess.Popen([shutil.which('rerun'), '--serve-web', str(out / 'recording.rrd'), '--bind', '127.0.0.1',
                              '--port', str(grpc), '--web-viewer-port', str(web)],
                             stdout=open(tmp_path / 'rerun.out', 'w'), stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: 'Hosting a web-viewer' in (tmp_path / 'rerun.out').read_text(), 60, 'rerun to serve the web viewer')
        url = f'http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy'
        artifact = ARTIFACTS / 'rerun_web_viewer_recording.png'
        first, shot = screenshot_when_drawn(url, tmp_path / 'chromium', artifact)
    finally:
        os.killpg(serve.pid, signal.SIGTERM)        # the `rerun` script runs the viewer binary as a child
        serve.wait(20)
    assert_drawn(first, shot, artifact)


@needs_chromium
def test_rerun_bridge_serves_live_odometry_to_the_browser(tmp_path):
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(SCENARIO)
    grpc, web = free_port(), free_port()
    domain = next_domain()
    env = ros_env(domain)
    with ros_node(domain) as node:
        clock = node.create_publisher(Clock, '/clock', qos(100))
        pubs = [node.create_publisher(Odometry, f'/drone_{i}/odom', qos()) for i in range(4)]
        bridge = start('rerun_bridge', ['--ros-args', '-p', 'mode:=serve', '-p', f'grpc_port:={grpc}', '-p', f'web_port:={web}',
                                        '-p', f'scenario:={scenario}', '-p', 'use_sim_time:=true'], env, tmp_path)
        try:
            wait_for(lambda: 'rerun web viewer: http' in output(bridge)[1], 60, lambda: f'the bridge URL: {output(bridge)}')
            url = next(line.split('rerun web viewer: ', 1)[1].strip() for line in output(bridge)[1].splitlines()
                       if line.startswith('rerun web viewer: '))
            assert url.startswith(f'http://localhost:{web}/?url=')
            wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 60, 'the bridge to subscribe the odometry')
            steps = 20
            for k in range(steps):
                t = 0.1 * k
                clock.publish(Clock(clock=s_to_stamp(t)))
                x = states_at(k, steps)
                for i in range(4):
                    pubs[i].publish(fill_odom(Odometry(), x[i], s_to_stamp(t), base_frame(i)))
                time.sleep(0.02)
            artifact = ARTIFACTS / 'rerun_web_viewer_live_bridge.png'
            first, shot = screenshot_when_drawn(url.replace('localhost', '127.0.0.1', 1), tmp_path / 'chromium', artifact)
        finally:
            rc = stop(bridge)
    assert rc == 0, output(bridge)
    assert_drawn(first, shot, artifact)
