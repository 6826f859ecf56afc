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


@pytest.fixture
def root():
    return ROOT


def repo_env(**extra):
    """The environment of the test process plus ``extra`` (strings)."""
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env
