import contextlib
import fcntl
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "sitl_fixtures"


@pytest.fixture
def fixtures() -> Path:
    return FIXTURES


@pytest.fixture
def autopilot_mav():
    """A pymavlink encoder speaking as the autopilot (system 1, component 1)."""
    from daa_service.link.codec import MavCodec

    return MavCodec(1, 1)


# Hypothesis: no per-example deadline (shared, noisy machines), and in CI a fixed sequence of examples so a
# submission's result does not depend on luck; locally, random exploration goes on finding new cases.
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def _real_autopilot(item) -> bool:
    return "sitl" in item.keywords or "px4" in item.keywords  # tests/sitl/ (ArduCopter), tests/px4/ (PX4)


def pytest_collection_modifyitems(config, items):
    """The real autopilots' campaigns (tests/sitl/, tests/px4/) last, once the rest is done, so their real-time
    flights meet the least competing CPU (and one after the other: ``one_autopilot_at_a_time``) — and the
    ArduCopter one skipped, saying why, without a SITL binary. The order is kept: xdist is told not to reorder
    modules."""
    items.sort(key=_real_autopilot)
    sitl = [item for item in items if "sitl" in item.keywords]
    if sitl:
        import sys

        sys.path.insert(0, str(ROOT / "tests" / "sitl"))
        import harness

        if harness.binary() is None:
            skip = pytest.mark.skip(reason="no ArduCopter SITL binary: set DAA_SITL_ARDUCOPTER to it, or place the "
                                           "shared sitl/ folder beside the project (../shared/sitl/arducopter)")
            for item in sitl:
                item.add_marker(skip)


@pytest.fixture(scope="session")
def one_autopilot_at_a_time(tmp_path_factory):
    """A context manager held while a real autopilot flies (tests/sitl/, tests/px4/): with two workers the two
    campaigns come last together, and side by side on two cores the ArduCopter SITL fell behind its 10× speed-up
    (its clock at 0.74×, the ownship stale, setpoints suspended: the oblique encounter lost well clear). A file
    lock in the run's shared temporary directory, so the second waits for the first."""
    base = tmp_path_factory.getbasetemp()
    path = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "real-autopilot.lock"

    @contextlib.contextmanager
    def held():
        with open(path, "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)
    return held


async def until(cond, clock, timeout_s):
    """Wait (in the clock's time) for a condition, failing after ``timeout_s``."""
    t0 = clock.now()
    while not cond():
        if clock.now() - t0 > timeout_s:
            raise AssertionError("condition not reached in time")
        await clock.sleep(0.05)
