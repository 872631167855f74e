"""The physical world behind the board: the robot's body, motors, battery and its IMU.

Imported lazily (PEP 562): the firmware needs :class:`ImuSample` from ``plant.imu`` and must
not load the robot's physics with it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from esp32emu.plant.imu import Imu, ImuSample
    from esp32emu.plant.robot import Robot

__all__ = ["Imu", "ImuSample", "Robot"]

_LAZY = {"Imu": "esp32emu.plant.imu", "ImuSample": "esp32emu.plant.imu", "Robot": "esp32emu.plant.robot"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'esp32emu.plant' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
