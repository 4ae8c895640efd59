"""Helpers for tests that talk over real DDS between real processes.

Each pytest session claims its own ROS_DOMAIN_ID with an exclusive lock file, so
two runs on one machine never hear each other; discovery stays on localhost.
Processes started here are stopped by their id (process group) when the test ends.
"""
from __future__ import annotations

import time
from typing import Callable

# One implementation of the domain claim and of node processes, shared with the scripts.
from lapcam_nodes.launch import REPO, NodeProcess, claim_domain_id, ros_env  # noqa: F401


def wait_until(node, executor, predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Spin until predicate() holds; fail with a message naming what we waited for."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        executor.spin_once(timeout_sec=0.05)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
