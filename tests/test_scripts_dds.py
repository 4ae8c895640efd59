"""The command scripts find the user's running stack without a domain id copied by hand.

scripts/sim_stack.sh claims a private ROS_DOMAIN_ID and registers it; scripts/say.sh, run
with no ROS_DOMAIN_ID in a "second terminal", reaches that stack's speech_override. A second
registration whose stack has gone is skipped, and a user's own ROS_DOMAIN_ID still wins.
"""
from __future__ import annotations

import os
import subprocess
import time

import pytest

from dds_utils import REPO, NodeProcess

pytestmark = [pytest.mark.dds]


def _env(run_dir) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}   # as a fresh terminal has it
    env["LAPCAM_RUN_DIR"] = str(run_dir)
    return env


def _say(env, text: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "scripts/say.sh", text], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.timeout(300)
def test_say_reaches_the_running_sim_stack(tmp_path):
    run_dir = tmp_path / "run"
    env = _env(run_dir)
    env["LAPCAM_LOGDIR"] = str(tmp_path / "logs")
    stack = NodeProcess(["bash", "scripts/sim_stack.sh", "--small", "--duration", "600"], env, tmp_path, "stack")
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not list(run_dir.glob("stack-*")):
            assert stack.alive(), stack.log()[-2000:]
            time.sleep(0.2)
        files = list(run_dir.glob("stack-*"))
        assert len(files) == 1, stack.log()[-2000:]
        domain = files[0].name.split("-", 1)[1]
        assert domain != os.environ["ROS_DOMAIN_ID"]           # a private domain, not this test run's
        # a stale registration (its stack died) must not be chosen, though it is newer
        (run_dir / "stack-99").write_text("ROS_DOMAIN_ID=99\nLAPCAM_STACK_PID=999999999\nLAPCAM_STACK_WHAT=gone\n")
        answer = None
        while time.monotonic() < deadline:
            res = _say(env, "move a bit closer")
            if res.returncode == 0:
                answer = res
                break
            assert "no speech_override node is listening" in res.stderr or "no answer" in res.stdout, res.stderr
            assert stack.alive(), stack.log()[-2000:]
        assert answer is not None, "say.sh never reached the stack's speech_override"
        assert answer.stdout.startswith("ok"), answer.stdout
        assert f"ROS_DOMAIN_ID={domain}" in answer.stderr, answer.stderr
        assert not (run_dir / "stack-99").exists()            # cleaned up on the way
        # record.sh from the "second terminal" records the stack's topics
        bag = tmp_path / "bag"
        rec = NodeProcess(["bash", "scripts/record.sh", str(bag), "/joint_states"], env, tmp_path, "record")
        try:
            while time.monotonic() < deadline and "recording /joint_states [" not in rec.log():
                assert rec.alive(), rec.log()[-2000:]
                time.sleep(0.2)
            # the subscription matching the stack's publisher can take seconds on a busy machine
            while time.monotonic() < deadline and "first message on /joint_states" not in rec.log():
                assert rec.alive(), rec.log()[-2000:]
                time.sleep(0.2)
        finally:
            rec.stop(timeout=20)
        assert f"ROS_DOMAIN_ID={domain}" in rec.log(), rec.log()[-2000:]
        from lapcam_nodes.bag import BagReader
        assert BagReader(bag).topic_info()["/joint_states"].count > 0
        # the user's own domain wins: nobody listens there
        res = _say({**env, "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}, "stop")
        assert res.returncode == 1 and "no speech_override node is listening" in res.stderr, res.stderr
    finally:
        stack.stop(timeout=30)
    assert not list(run_dir.glob("stack-*")), "the stack left its registration behind"
