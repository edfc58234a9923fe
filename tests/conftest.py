import os
import sys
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
