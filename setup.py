"""Optional compiled build: ``ESP32EMU_MYPYC=1`` compiles the board's hot path with mypyc.

The strictly typed firmware and plant modules of ``esp32emu.build.HOT_PATH`` compile to C extensions that Python
imports in place of the ``.py`` files (about 8x fewer instructions per control step, outputs
bit-identical on the virtual clock). Without the variable this is a plain pure-Python install. Needs mypy in
the build environment::

    pip install mypy setuptools wheel && ESP32EMU_MYPYC=1 pip install --no-build-isolation .

``esp32emu --version`` says which build runs.

Metadata lives in pyproject.toml; this file only adds the extensions.
"""

from __future__ import annotations

import os
import runpy

from setuptools import setup

ext_modules = []
if os.environ.get("ESP32EMU_MYPYC") == "1":
    from mypyc.build import mypycify

    # The list lives in the package (esp32emu.build), which `esp32emu --version` reads back.
    hot_path = runpy.run_path(os.path.join("esp32emu", "build.py"))["HOT_PATH"]
    ext_modules = mypycify([m.replace(".", "/") + ".py" for m in hot_path], opt_level="3")

setup(ext_modules=ext_modules)
