"""The LED test rig: host driver for the firmware in ``firmware/`` and its simulation.

``occjax.rig.driver``   pyserial driver (:class:`Rig`) for the line protocol (docs/rig-protocol.md)
``occjax.rig.sim``      build the firmware, run it under the simavr harness, pty bridges
``occjax.rig.waveform`` measure LED edge recordings: frequencies, symbol timing, decoding, flicker
``occjax.rig.capture``  capture a recording from a camera while the rig runs, with a rig log
"""

from occjax.rig.driver import (
    ChannelConfig,
    Rig,
    RigCommandError,
    RigError,
    RigProtocolError,
    RigTimeout,
    Status,
    Version,
)

__all__ = [
    "ChannelConfig",
    "Rig",
    "RigCommandError",
    "RigError",
    "RigProtocolError",
    "RigTimeout",
    "Status",
    "Version",
]
