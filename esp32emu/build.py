"""Which build of the board's hot path this interpreter runs: pure Python or compiled.

``setup.py`` compiles the modules of :data:`HOT_PATH` with mypyc when ``ESP32EMU_MYPYC=1``
(about 8x fewer instructions per control step, outputs bit-identical on the virtual clock).
Python then imports each compiled module in place of the ``.py`` file beside it: its import
system tries extension modules before source files in the same directory. So whether a module
runs compiled is whether a compiled file for this interpreter lies next to its source, which
this module checks without importing anything (``esp32emu --version`` stays instant).

A compiled module does not change when its ``.py`` file is edited; until it is rebuilt or
deleted the old code runs. :func:`stale_modules` finds those, and the daemon warns of them at
start-up.

Standard library only: ``setup.py`` reads :data:`HOT_PATH` from this file before any of the
project's dependencies are installed.
"""

from __future__ import annotations

import importlib.machinery
import re
from pathlib import Path

__all__ = ["HOT_PATH", "built_at", "compiled_file", "compiled_modules", "describe", "stale_modules"]

#: The modules a compiled build compiles: the firmware's control tick, the plant it drives, the
#: emulator's step that joins them, the types and helpers they call every tick, and the serial
#: link every line crosses. A call or attribute read between compiled modules is direct; one
#: into a pure-Python module (a dataclass ``__init__``, a ``round()``, a global) is generic and
#: costs about as much as the arithmetic around it, so everything the step touches is here
#: (callgrind, Python 3.11, a client attached: 36.5 k instructions per step with the first
#: eight, 10.35 k with these; 107 k pure Python).
HOT_PATH = (
    "esp32emu.boundary",
    "esp32emu.plant.robot",
    "esp32emu.plant.imu",
    "esp32emu.firmware.attitude",
    "esp32emu.firmware.calibration",
    "esp32emu.firmware.err_limit",
    "esp32emu.firmware.mode",
    "esp32emu.firmware.rounding",
    "esp32emu.firmware.balance",
    "esp32emu.firmware.safety",
    "esp32emu.firmware.board",
    "esp32emu.emulator",
    "esp32emu.rc_link",
    "esp32emu.serial_link",
)

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def source_file(module: str, root: Path | None = None) -> Path:
    """The ``.py`` file of ``module`` under ``root`` (the directory holding ``esp32emu/``;
    by default the one this package was imported from)."""
    return (root or _PACKAGE_ROOT).joinpath(*module.split(".")).with_suffix(".py")


def compiled_file(module: str, root: Path | None = None) -> Path | None:
    """The compiled module this interpreter would import for ``module``, if there is one."""
    source = source_file(module, root)
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = source.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None


def compiled_modules(root: Path | None = None) -> list[str]:
    """The modules of :data:`HOT_PATH` that run compiled here."""
    return [m for m in HOT_PATH if compiled_file(m, root) is not None]


#: How a compiled module names the shared library holding its code (``<hash>__mypyc``).
_GROUP_NAME = re.compile(rb"([0-9a-f]{20}__mypyc)\x00")


def built_at(compiled: Path, root: Path | None = None) -> float:
    """When the code behind ``compiled`` was built (its mtime, or its library's if later).

    mypyc puts a module's code in one shared library for the whole group (beside the package)
    and leaves in the module's own file a small shim that loads it. The shim does not change
    when the code does, so a rebuild that reuses ``build/`` (``setup.py build_ext --inplace``)
    keeps the shim with its old time and replaces only the library.
    """
    built = compiled.stat().st_mtime
    found = _GROUP_NAME.search(compiled.read_bytes())
    if found is not None:
        suffix = compiled.name.partition(".")[2]  # cpython-311-x86_64-linux-gnu.so
        library = (root or _PACKAGE_ROOT) / f"{found.group(1).decode()}.{suffix}"
        if library.is_file():
            built = max(built, library.stat().st_mtime)
    return built


def stale_modules(root: Path | None = None) -> list[str]:
    """Compiled modules whose ``.py`` file changed after they were built (the old code runs)."""
    stale = []
    for module in HOT_PATH:
        compiled = compiled_file(module, root)
        source = source_file(module, root)
        if compiled is not None and source.is_file() and source.stat().st_mtime > built_at(compiled, root):
            stale.append(module)
    return stale


def describe(root: Path | None = None) -> str:
    """One line for ``--version`` and bug reports: which build runs, and whether it is stale."""
    compiled = compiled_modules(root)
    if not compiled:
        return "pure Python"
    text = f"hot path compiled with mypyc ({len(compiled)} of {len(HOT_PATH)} modules)"
    stale = stale_modules(root)
    if stale:
        text += f"; STALE, edited since the build: {', '.join(stale)}"
    return text
