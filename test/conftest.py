"""Shared test helpers."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def root():
    return ROOT


def repo_env(**extra):
    """The environment of the test process plus ``extra`` (strings)."""
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env
