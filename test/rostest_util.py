"""Helpers for process-level tests: isolated DDS domains, installed executables, a probe node."""

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

from ament_index_python.packages import get_package_prefix

from drone_density_ros.nodes.background import BackgroundNode
from ros_domains import next_domain


def isolated_env(**extra):
    """Environment with a distinct ROS_DOMAIN_ID and localhost-only discovery (set in this process too)."""
    domain = next_domain()
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', RCUTILS_COLORIZED_OUTPUT='0',
               PYTHONUNBUFFERED='1')
    env.update({k: str(v) for k, v in extra.items()})
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def exe(name):
    """Path of an installed executable of the package (where `ros2 run` looks)."""
    return str(Path(get_package_prefix('drone_density_ros')) / 'lib' / 'drone_density_ros' / name)


class Proc:
    """A subprocess whose output is collected in the background."""

    def __init__(self, cmd, env):
        self.p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True)
        self.lines = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line)

    @property
    def output(self):
        return ''.join(self.lines)

    def wait_for(self, text, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.output:
                return True
            if self.p.poll() is not None:
                time.sleep(0.2)
                return text in self.output
            time.sleep(0.05)
        return False

    def stop(self, sig=signal.SIGINT, timeout=10.0):
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self._t.join(timeout=2.0)
        return self.p.returncode


class Probe(BackgroundNode):
    """An rclpy node in the test process, spun in a background thread, collecting messages."""

    def __init__(self, name='probe', use_sim_time=False):
        super().__init__(name, use_sim_time)
        self.msgs = {}

    def collect(self, msg_type, topic, qos=10):
        self.msgs[topic] = []
        self.node.create_subscription(msg_type, topic, lambda m: self.msgs[topic].append(m), qos)

    def wait(self, cond, timeout=30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.05)
        return cond()

