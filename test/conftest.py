"""Shared fixtures. Every process that uses rclpy runs with DDS discovery on
loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and a ROS_DOMAIN_ID of its
own test, so concurrent test runs never see each other's traffic."""

from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO / ".venv" / "numba-cache"))

_domains = itertools.count()


def next_domain_id() -> int:
    """A domain id 1..100, spread by pid so parallel pytest runs do not collide."""
    return 1 + (os.getpid() * 13 + next(_domains)) % 100


@pytest.fixture
def new_domain_id():
    """A new ROS_DOMAIN_ID on each call, for processes of one test that must not meet."""
    return next_domain_id


@pytest.fixture
def ros_env(monkeypatch) -> dict[str, str]:
    """Environment for rclpy subprocesses (and this process) of one test."""
    domain = str(next_domain_id())
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = domain
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="session")
def python_exe() -> str:
    return sys.executable


@pytest.fixture(scope="session")
def config_dir() -> Path:
    return REPO / "config"
