import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dds_utils import claim_domain_id, ros_env  # noqa: E402

# Claim a domain for this whole run before anything imports rclpy.
os.environ.update(ros_env(claim_domain_id()))

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def realdata() -> Path:
    if not REALDATA.exists():
        pytest.skip(f"real recordings not found at {REALDATA}")
    return REALDATA


@pytest.fixture
def ros_context():
    """An rclpy context + executor for a test-side participant, torn down after."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    yield ctx, ex
    ex.shutdown()
    rclpy.shutdown(context=ctx)
