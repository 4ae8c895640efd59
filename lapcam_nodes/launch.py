"""Starting node processes the way the stack scripts do, for tests, benchmarks and campaigns.

ROS 2's `launch` is not in the Python wheels, so this is the small part of it lapcam needs:
a private ROS_DOMAIN_ID claimed with a lock file (the same files scripts/lib.sh uses, so two
runs on one machine never hear each other), localhost-only discovery, and node processes
in their own process group, stopped by their id.
"""
from __future__ import annotations

import fcntl
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lapcam_nodes.core.params import REPO_ROOT

REPO = REPO_ROOT       # the checkout: node processes start there (config/ paths are relative to it)
_LOCK_HANDLE = None


def claim_domain_id() -> int:
    """Take a domain id no other live run holds (the lock is released when this process exits)."""
    global _LOCK_HANDLE
    if _LOCK_HANDLE is not None:
        return int(os.environ["ROS_DOMAIN_ID"])
    ids = list(range(1, 101))
    random.Random(os.getpid() ^ int(time.time())).shuffle(ids)
    for i in ids:
        f = open(Path(tempfile.gettempdir()) / f"lapcam-ros-domain-{i}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _LOCK_HANDLE = f
        os.environ["ROS_DOMAIN_ID"] = str(i)
        return i
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..100")


def ros_env(domain_id: int) -> dict[str, str]:
    """This process's environment with the domain and localhost-only DDS settings."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        FASTRTPS_DEFAULT_PROFILES_FILE=str(REPO / "config" / "fastdds_localhost.xml"),
        RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""),
    )
    return env


class NodeProcess:
    """A node (or any command) in its own process group, stopped by its id."""

    def __init__(self, args: list[str], env: dict[str, str], log_dir: Path, name: str):
        self.name = name
        self.log_path = Path(log_dir) / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(args, env=env, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    @classmethod
    def module(cls, module: str, ros_args: list[str], env, log_dir, name=None):
        args = [sys.executable, "-m", module, "--ros-args", *ros_args]
        return cls(args, env, log_dir, name or module.rsplit(".", 1)[-1])

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def kill(self, sig=signal.SIGKILL) -> None:
        """Send one signal to the whole group (a fault injection: no waiting, no escalation)."""
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            for s, wait in ((sig, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(self.proc.pid, s)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._log.close()
        return self.proc.returncode
