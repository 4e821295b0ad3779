"""Shared fixtures (the paper's two designs) and the suite's markers.

Markers, so that ``make test-fast`` (``-m "not process and not compile and not slow"``) can
leave out what takes long; ``make test`` runs everything. Shared helpers are in support.py.
"""

import os
import random
from pathlib import Path

import pytest
from hypothesis import settings

from parerr_ros.accuracy import load_design

DATA = Path(__file__).parent / "data"

# ROS isolation also for a bare `pytest` (the Makefile sets both): this machine only, and a
# domain of its own so parallel runs do not see each other's nodes. Set before any rclpy init;
# the node processes the tests start inherit it.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))

# Property tests draw the same examples on every run (a new random draw could fail a CI run
# that the change did not cause); HYPOTHESIS_PROFILE=explore draws new ones, to look for bugs.
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


MARKERS = {
    "process": "spawns a process (the node, a CLI command, a Python child) or starts the node",
    "compile": "compiles a numba kernel from scratch (a fresh cache: minutes)",
    "slow": "takes more than about 5 s on its own",
}


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


@pytest.fixture(scope="session")
def rpr():
    return load_design("paper-3rpr")


@pytest.fixture(scope="session")
def prr():
    return load_design("paper-3prr")


@pytest.fixture(scope="session", params=["paper-3rpr", "paper-3prr"])
def paper_design(request):
    return load_design(request.param)
