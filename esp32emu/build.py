"""Which build of the board's hot path this interpreter runs: pure Python or compiled.

``setup.py`` compiles the modules of :data:`HOT_PATH` with mypyc when it builds a wheel on a
machine with a C compiler (``pip install .``), or when ``ESP32EMU_MYPYC=1`` asks for it (an
editable install too); about 8x fewer instructions per control step, outputs bit-identical on
the virtual clock. Python then imports each compiled module in place of the ``.py`` file
beside it: its import system tries extension modules before source files in the same
directory. So whether a module runs compiled is whether a compiled file for this interpreter
lies next to its source, which this module checks without importing anything
(``esp32emu --version`` stays instant).

A compiled module does not change when its ``.py`` file is edited; until it is rebuilt or
deleted the old code runs. Each compiled file carries a digest of the source it was
compiled from (:func:`compiled_from_c`, linked into it by ``setup.py``); :func:`stale_modules`
lists those whose ``.py`` beside them is another, and the daemon warns of them at start-up.
File times cannot tell: an installer writes the files of a wheel in any order.

A build that wanted to compile and could not (no C compiler) installs pure Python and leaves
the reason in the package (:data:`NOT_COMPILED_FILE`), for ``--version`` and the daemon's
start-up note: the installer does not show a build's output.

Standard library only: ``setup.py`` reads this file before any of the project's dependencies
are installed.
"""

from __future__ import annotations

import importlib.machinery
import zlib
from pathlib import Path

__all__ = [
    "COMPILED_FROM_TAG",
    "HOT_PATH",
    "NOT_COMPILED_FILE",
    "compiled_file",
    "compiled_from",
    "compiled_from_c",
    "compiled_modules",
    "describe",
    "not_compiled_because",
    "source_digest",
    "source_file",
    "stale_modules",
]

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

#: What precedes the source's digest (:func:`source_digest`: 8 hex digits) inside a compiled file.
COMPILED_FROM_TAG = b"esp32emu compiled from crc32:"

#: The file (in the package) where an install that could not compile says why, in a phrase that
#: completes "pure Python (...)", e.g. "no C compiler at install time".
NOT_COMPILED_FILE = "_not_compiled.txt"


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


def source_digest(source: Path) -> str:
    """The CRC-32 of a source file, in hex: enough to tell an edit, and cheap at every start
    (SHA-256 cost 6.4 M instructions for the hot path's sources, a sixth of ``python -c pass``;
    CRC-32 0.6 M)."""
    return f"{zlib.crc32(source.read_bytes()):08x}"


def compiled_from_c(digest: str) -> str:
    """C source that puts ``digest`` in a compiled module, where :func:`compiled_from` finds it."""
    tag = COMPILED_FROM_TAG.decode()
    return (
        "/* The source this module was compiled from: esp32emu --version compares it. */\n"
        f'__attribute__((used)) const char esp32emu_compiled_from[] = "{tag}{digest}";\n'
    )


def compiled_from(compiled: Path) -> str | None:
    """The digest of the source ``compiled`` was built from, if it carries one."""
    data = compiled.read_bytes()
    at = data.find(COMPILED_FROM_TAG)
    if at < 0:
        return None
    start = at + len(COMPILED_FROM_TAG)
    return data[start : start + 8].decode("ascii", "replace")


def stale_modules(root: Path | None = None) -> list[str]:
    """Compiled modules not compiled from the ``.py`` beside them (an edit since the build, or a
    compiled file that does not say what it was built from): their old code runs."""
    stale = []
    for module in HOT_PATH:
        compiled = compiled_file(module, root)
        if compiled is None:
            continue
        try:
            digest = source_digest(source_file(module, root))
        except FileNotFoundError:  # no source left to be stale against
            continue
        if compiled_from(compiled) != digest:
            stale.append(module)
    return stale


def not_compiled_because(root: Path | None = None) -> str | None:
    """Why the build that installed this package could not compile the hot path, if it could not."""
    try:
        return (root or _PACKAGE_ROOT).joinpath("esp32emu", NOT_COMPILED_FILE).read_text().strip() or None
    except OSError:
        return None


def describe(root: Path | None = None) -> str:
    """One line for ``--version`` and bug reports: which build runs, and whether it is stale."""
    compiled = compiled_modules(root)
    if not compiled:
        because = not_compiled_because(root)
        return f"pure Python ({because})" if because else "pure Python"
    text = f"hot path compiled with mypyc ({len(compiled)} of {len(HOT_PATH)} modules)"
    stale = stale_modules(root)
    if stale:
        text += f"; STALE, not compiled from the .py beside it: {', '.join(stale)}"
    return text
