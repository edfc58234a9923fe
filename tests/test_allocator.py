"""The C allocator's thresholds (allocator.py): set on glibc, a no-op elsewhere, never an error."""

import ctypes
import sys

import pytest

from daa_service import allocator


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt is Linux's")
def test_the_thresholds_are_set_on_glibc():
    assert allocator.tune() is True
    assert allocator.tune() is True  # again: the same thresholds, accepted again


def test_without_mallopt_nothing_is_set_and_nothing_fails(monkeypatch):
    def no_libc(name):
        raise OSError(f"{name}: not found")

    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    assert allocator.tune() is False
    monkeypatch.setattr(sys, "platform", "darwin")
    assert allocator.tune() is False
