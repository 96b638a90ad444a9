"""Shared helpers of the firmware and rig tests (no tests here): build once, skip without the
toolchain, fail instead under CI (OCCJAX_REQUIRE_FIRMWARE=1)."""

from __future__ import annotations

import os
import shutil

import pytest

from occjax.rig import sim

REQUIRE = os.environ.get("OCCJAX_REQUIRE_FIRMWARE") == "1"
PACKAGES = "Debian: gcc-avr avr-libc simavr libsimavr-dev libelf-dev"


def _unavailable(msg: str):
    if REQUIRE:
        pytest.fail(f"{msg} ({PACKAGES}); OCCJAX_REQUIRE_FIRMWARE=1 makes this a failure, not a skip")
    pytest.skip(f"{msg} ({PACKAGES})")


def require_firmware():
    """Build the AVR image and the simavr harness (and the host tier), or skip/fail."""
    missing = sim.missing_tools()
    if missing:
        _unavailable("firmware tier needs " + ", ".join(missing))
    sim.build("all")


def require_host_tier():
    """Build the host tier (gcc + make only)."""
    missing = [t for t in ("make", "gcc") if shutil.which(t) is None]
    if missing:
        _unavailable("host tier needs " + ", ".join(missing))
    sim.build("host")
