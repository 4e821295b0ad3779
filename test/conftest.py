"""Shared fixtures: the paper's two designs and the synthetic test designs."""

from pathlib import Path

import pytest

from parerr_ros.accuracy import load_design

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def rpr():
    return load_design("paper-3rpr")


@pytest.fixture(scope="session")
def prr():
    return load_design("paper-3prr")


@pytest.fixture(scope="session", params=["paper-3rpr", "paper-3prr"])
def paper_design(request):
    return load_design(request.param)
