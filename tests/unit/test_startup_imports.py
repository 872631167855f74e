"""``esp32emu --pty`` prints its port before importing what serving the port does not need.

The control plane's request handling (its verbs and the request decoder) is only needed once a
control request arrives; the daemon imports it right after the port line, before the board's
clock starts, so the port appears sooner and no request ever waits on an import. The board's
commands and faults are the core's own and come with the emulator; the core never imports the
control plane at all (``test_core_layers`` checks every import statement of it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

CONTROL_PLANE = {"esp32emu.control.actions", "esp32emu.control.protocol"}
#: The core's catalogues: loaded by the first command (their dataclasses cost ~10 % of start-up).
CATALOGUES = {"esp32emu.commands", "esp32emu.faults", "esp32emu.argspec"}

#: Not needed to print the port: the TOML parser (a shipped profile is parsed ahead of time,
#: esp32emu.profile_memo), shutil (argparse's width), difflib (only for a did-you-mean),
#: threading (imported when serving starts), string (only a template dialect uses it).
NOT_BEFORE_THE_PORT = {"tomllib", "tomli", "esp32emu.tomlfile", "shutil", "difflib", "threading", "string"}

#: Runs the daemon's start-up in a fresh interpreter and reports what was imported when the port
#: line was printed and once the daemon is ready to serve (it exits instead of serving).
_PROBE = r"""
import json, os, sys
import esp32emu.daemon as d
seen = {}
real_print = print

def spy_print(*args, **kwargs):
    if kwargs.get("file") is not sys.stderr and "port" not in seen:
        seen["port"] = sorted(m for m in sys.modules if m.startswith("esp32emu"))
        seen["port_stdlib"] = sorted(m for m in sys.modules if not m.startswith("esp32emu"))
    real_print(*args, **kwargs)

d.print = spy_print

def serve(self):
    seen["serve"] = sorted(m for m in sys.modules if m.startswith("esp32emu"))
    sys.stderr.write("PROBE " + json.dumps(seen) + "\n")

d.Daemon.serve = serve
from esp32emu.cli import main
main(["--pty", "--foreground", "--control", sys.argv[1]])
"""


def _probe(tmp_path: Path) -> dict[str, list[str]]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(tmp_path / "c.sock")],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("PROBE "))
    return json.loads(line[len("PROBE ") :])


def test_port_is_printed_before_the_control_plane_is_imported(tmp_path: Path) -> None:
    seen = _probe(tmp_path)
    assert "esp32emu.emulator" in seen["port"]  # the probe saw a real start-up
    assert (CONTROL_PLANE | CATALOGUES) & set(seen["port"]) == set()


def test_the_port_is_printed_before_the_toml_parser_shutil_difflib_threading_and_string(tmp_path: Path) -> None:
    seen = _probe(tmp_path)
    assert "esp32emu.emulator" in seen["port"]  # the probe saw a real start-up
    assert NOT_BEFORE_THE_PORT & set(seen["port"] + seen["port_stdlib"]) == set()


def test_the_pty_client_watch_needs_no_subprocess_before_the_port(tmp_path: Path) -> None:
    """libc's inotify is reached through dlopen(NULL): no ``ldconfig -p`` child, no subprocess import."""
    seen = _probe(tmp_path)
    assert "ctypes" in seen["port_stdlib"]  # the watch was made
    assert {"subprocess", "tempfile", "ctypes.util"} & set(seen["port_stdlib"]) == set()


def test_control_plane_is_imported_before_the_board_is_served(tmp_path: Path) -> None:
    seen = _probe(tmp_path)
    assert (CONTROL_PLANE | CATALOGUES).issubset(seen["serve"])


def test_library_emulator_never_imports_the_control_plane() -> None:
    """Faults, holds, pushes, RC and resets work with the core alone: no module of the control plane loads."""
    code = (
        "import sys, json; from esp32emu import Emulator, VirtualClock; "
        "emu = Emulator(clock=VirtualClock(), seed=1); emu.run_for(0.01); "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('esp32emu')))); "
        "emu.set_fault('imu_noise', factor=2.0); emu.hold(5.0); emu.push(0.5); emu.set_rc(up=True); "
        "emu.clear_fault('imu_noise'); emu.apply('reset', {'kind': 'usb'}); emu.run_for(0.01); "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('esp32emu'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    before, after = (set(json.loads(line)) for line in out.stdout.splitlines())
    assert "esp32emu.emulator" in before and CATALOGUES & before == set()  # built on first use
    assert after >= CATALOGUES  # the probe ran the commands
    loaded = before | after
    assert {m for m in loaded if m.startswith("esp32emu.control")} == set()
