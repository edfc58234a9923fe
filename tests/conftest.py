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


def pytest_collection_modifyitems(config, items):
    """The real-SITL tests (tests/sitl/, marker ``sitl``) last, so their CPU does not compete with the rest, and
    skipped, saying why, without a SITL binary."""
    items.sort(key=lambda item: "sitl" in item.keywords)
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


async def until(cond, clock, timeout_s):
    """Wait (in the clock's time) for a condition, failing after ``timeout_s``."""
    t0 = clock.now()
    while not cond():
        if clock.now() - t0 > timeout_s:
            raise AssertionError("condition not reached in time")
        await clock.sleep(0.05)
