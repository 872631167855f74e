"""Optional compiled build: ``ESP32EMU_MYPYC=1`` compiles the board's hot path with mypyc.

The strictly typed firmware and plant modules below compile to C extensions that Python
imports in place of the ``.py`` files (2-3x faster control steps, outputs bit-identical on
the virtual clock). Without the variable this is a plain pure-Python install. Needs mypy in
the build environment::

    pip install mypy setuptools wheel && ESP32EMU_MYPYC=1 pip install --no-build-isolation .

Metadata lives in pyproject.toml; this file only adds the extensions.
"""

from __future__ import annotations

import os

from setuptools import setup

COMPILED = [
    "esp32emu/plant/robot.py",
    "esp32emu/plant/imu.py",
    "esp32emu/firmware/attitude.py",
    "esp32emu/firmware/balance.py",
    "esp32emu/firmware/safety.py",
    "esp32emu/firmware/board.py",
]

ext_modules = []
if os.environ.get("ESP32EMU_MYPYC") == "1":
    from mypyc.build import mypycify

    ext_modules = mypycify(COMPILED, opt_level="3")

setup(ext_modules=ext_modules)
