"""Shared test helpers."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Each xdist worker's own default domain, so that a node a test starts without choosing one stays off the other
# worker's graphs (tests that bring up graphs take a fresh domain each: ros_domains.next_domain).
from ros_domains import next_domain  # noqa: E402

os.environ['ROS_DOMAIN_ID'] = str(next_domain())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


SLOW_FILES_FIRST = ('test_experiments.py', 'test_nodes.py', 'test_coordination.py', 'test_continuous_time.py',
                    'test_hostile_input.py', 'test_ros_hygiene.py', 'test_uncertainty.py', 'test_replay_analyze.py',
                    'test_setpoint_tube.py', 'test_recorder.py')
"""The files that take longest (20-100 s each, `pytest --durations`), run first: the two xdist workers take whole
files in this order, so the short ones fill in at the end instead of one long file running alone. (The wall-clock
files run alone afterwards: ``wallclock`` marker, Makefile.)"""


def pytest_collection_modifyitems(config, items):
    """The slow files first (:data:`SLOW_FILES_FIRST`); every file's tests in their own order."""
    rank = {name: k for k, name in enumerate(SLOW_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture
def root():
    return ROOT


def repo_env(**extra):
    """The environment of the test process plus ``extra`` (strings)."""
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env
