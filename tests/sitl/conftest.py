"""The real ArduCopter SITL suite (marker ``sitl``): skipped, saying why, when no SITL binary is given."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness  # noqa: E402


def pytest_collection_modifyitems(config, items):
    # Last: the unit and loopback tests answer first, and the SITL's CPU does not compete with them.
    items.sort(key=lambda item: "tests/sitl/" in item.nodeid.replace("\\", "/"))
    if harness.binary() is None:
        skip = pytest.mark.skip(reason="no ArduCopter SITL binary: set DAA_SITL_ARDUCOPTER, or place the shared "
                                       "sitl/ folder beside the project (../shared/sitl/arducopter)")
        for item in items:
            if "sitl" in item.keywords:
                item.add_marker(skip)
