"""ROS_DOMAIN_IDs for the tests: every graph a test brings up gets a domain no other running test uses.

The suite runs on pytest-xdist workers (``setup.cfg``: two, one file per worker at a time), so two graphs can
run at once. Domains :data:`FIRST` .. :data:`FIRST` + :data:`COUNT` - 1 are split into one block per worker
(``PYTEST_XDIST_WORKER`` ``gwK`` of ``PYTEST_XDIST_WORKER_COUNT``); inside its block a worker takes the next domain
for each graph, starting from a pid-dependent place (a crashed earlier run's leftovers are unlikely to share it).
Two workers never share a domain; one worker's tests run one after another, each stopping its processes.
No ROS import: ``conftest.py`` uses it to give every worker its own default domain too.
"""

import itertools
import os

FIRST = 1
COUNT = 200
"""Domains FIRST .. FIRST + COUNT - 1 (Fast DDS: ports 7400 + 250 x domain, so below 232)."""

_counter = itertools.count()


def worker() -> tuple[int, int]:
    """(index, count) of this pytest-xdist worker; (0, 1) without xdist."""
    name = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    count = max(1, int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1')))
    index = int(name[2:]) if name.startswith('gw') and name[2:].isdigit() else 0
    return index % count, count


def next_domain() -> int:
    """The next ROS_DOMAIN_ID of this worker's block."""
    index, count = worker()
    span = max(1, COUNT // count)
    return FIRST + index * span + (os.getpid() * 7 + next(_counter)) % span
