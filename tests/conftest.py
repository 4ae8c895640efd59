import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dds_utils import claim_domain_id, ros_env  # noqa: E402

# Claim a domain for this whole run before anything imports rclpy.
os.environ.update(ros_env(claim_domain_id()))

#: The real recordings (read in place, never copied): one setting, LAPCAM_REALDATA,
#: default ../shared/realdata beside the checkout. Tests that use them take the `realdata`
#: fixture and carry the `realdata` marker (`pytest -m realdata` runs just those).
REALDATA = Path(os.environ.get("LAPCAM_REALDATA",
                               Path(__file__).resolve().parents[1].parent / "shared" / "realdata"))
IN_CI = os.environ.get("CI", "").lower() == "true"


@pytest.fixture(scope="session")
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real recordings not found at {REALDATA} (set LAPCAM_REALDATA)")
    return REALDATA


def pytest_configure(config):
    config.addinivalue_line("markers", "realdata: reads the real recordings (LAPCAM_REALDATA, default ../shared/realdata)")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "realdata" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.realdata)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI (CI=true) a skip is a failure: a missing recording or audio tool must not turn
    a safety or vision test into a silent pass."""
    outcome = yield
    report = outcome.get_result()
    if IN_CI and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.longrepr = f"skipped under CI=true, which counts as a failure: {reason}"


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
