"""The firmware is pure: no I/O, no threads, no wall clock (ARCHITECTURE.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import esp32emu.firmware

FORBIDDEN = {"os", "socket", "threading", "select", "selectors", "time", "subprocess", "signal", "asyncio"}


def test_firmware_imports_nothing_that_does_io_or_reads_the_clock() -> None:
    root = Path(esp32emu.firmware.__file__).parent
    offenders = []
    files = [*sorted(root.glob("*.py")), root.parent / "fields.py"]  # the field table the board reads
    assert len(files) >= 7
    for path in files:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_importing_the_firmware_loads_no_emulator_or_io_module() -> None:
    """The real import closure, in a fresh interpreter: firmware, config, boundary types and the field table only."""
    import json
    import subprocess
    import sys

    code = (
        "import sys, json; import esp32emu.firmware.board; "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('esp32emu'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = set(json.loads(out))
    allowed_outside_firmware = {
        "esp32emu",
        "esp32emu.boundary",
        "esp32emu.config",
        "esp32emu.errors",
        "esp32emu.fields",
    }
    extra = {m for m in loaded if not m.startswith("esp32emu.firmware")} - allowed_outside_firmware
    assert extra == set(), f"importing esp32emu.firmware.board also loaded {sorted(extra)}"
    code_io = (
        "import sys; import esp32emu.firmware.board; "
        "print(sorted({'selectors', 'socket', 'termios'} & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code_io], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
