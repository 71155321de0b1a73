"""Test set-up shared by the whole suite.

DDS stays on loopback, each run gets its own ROS domain, Rerun's analytics stay off, and
matplotlib draws off-screen, before anything imports rclpy.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))
os.environ.setdefault("CI", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The workspace root."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def install_dir() -> Path:
    """The colcon install space the suite tests (test.sh builds it first)."""
    path = REPO_ROOT / "install"
    if not (path / "setup.bash").exists():
        pytest.fail("no install space: run the suite through ./test.sh, which builds it")
    return path


@pytest.fixture()
def ros_context():
    """An rclpy context of its own for one in-process graph test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture()
def ros():
    """rclpy initialised (its default context) for one in-process test."""
    import rclpy

    rclpy.init()
    yield
    rclpy.try_shutdown()
