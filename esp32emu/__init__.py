"""esp32emu: the ESP32-S3 BALANCE board of a self-balancing robot, emulated on a pty.

Library use runs the same firmware and physics faster than real time::

    from esp32emu import Emulator, VirtualClock
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.run_for(1.5)          # boot and calibrate
    emu.feed(b"H\\nA\\n")      # heartbeat and arm, as the Jetson would
    emu.run_for(0.6)
    assert emu.board.telemetry()["st"] == "ARMED"

The names below are imported on first use (PEP 562), so ``import esp32emu.firmware.board``
or the CLI's start-up does not pay for the emulator, the serial link and the control plane.
"""

from __future__ import annotations

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing: the plain start imports this
if TYPE_CHECKING:
    from typing import Any

    from esp32emu.clock import Clock, MonotonicClock, VirtualClock
    from esp32emu.emulator import Emulator
    from esp32emu.errors import (
        ControlError,
        ControlRefused,
        ControlTimeout,
        ControlUnreachable,
        EmuError,
        FaultError,
        ProfileError,
        TransportError,
    )
    from esp32emu.profile import Profile, load_profile

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_LAZY = {
    "Clock": "esp32emu.clock",
    "MonotonicClock": "esp32emu.clock",
    "VirtualClock": "esp32emu.clock",
    "Emulator": "esp32emu.emulator",
    "ControlError": "esp32emu.errors",
    "ControlRefused": "esp32emu.errors",
    "ControlTimeout": "esp32emu.errors",
    "ControlUnreachable": "esp32emu.errors",
    "EmuError": "esp32emu.errors",
    "FaultError": "esp32emu.errors",
    "ProfileError": "esp32emu.errors",
    "TransportError": "esp32emu.errors",
    "Profile": "esp32emu.profile",
    "load_profile": "esp32emu.profile",
}

__all__ = [
    "Clock",
    "ControlError",
    "ControlRefused",
    "ControlTimeout",
    "ControlUnreachable",
    "EmuError",
    "Emulator",
    "FaultError",
    "MonotonicClock",
    "Profile",
    "ProfileError",
    "TransportError",
    "VirtualClock",
    "load_profile",
    "__version__",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'esp32emu' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this hook
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
