"""``esp32emu --pty`` prints its port before importing what serving the port does not need.

A plain start (:mod:`esp32emu.launch`) prints it before the command line, the profile code, the
emulator or numpy are imported at all. A start with more to check first (a profile file,
``--telemetry-hz``, ``--record``...) prints it after those checks, but still before the control
plane's request handling (its verbs and the request decoder), which the daemon imports right
after the port line, before the board's clock starts, so no request ever waits on an import.
The board's commands and faults are the core's own and come with the emulator; the core never
imports the control plane at all (``test_core_layers`` checks every import statement of it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CONTROL_PLANE = {"esp32emu.control.actions", "esp32emu.control.protocol"}
#: The core's catalogues: loaded by the first command (their dataclasses cost ~10 % of start-up).
CATALOGUES = {"esp32emu.commands", "esp32emu.faults", "esp32emu.argspec"}

#: Not needed to print the port: the TOML parser (a shipped profile is parsed ahead of time,
#: esp32emu.profile_memo), shutil (argparse's width), difflib (only for a did-you-mean),
#: threading (imported when serving starts), string (only a template dialect uses it).
NOT_BEFORE_THE_PORT = {"tomllib", "tomli", "esp32emu.tomlfile", "shutil", "difflib", "threading", "string"}

#: What a plain start has not imported when it prints the port: everything that is not binding
#: a socket and opening a pty (``socket`` too: the launch binds through ``_socket``; and
#: ``typing``, which no module of the launch imports).
NOT_BEFORE_A_PLAIN_PORT = {
    "esp32emu.cli", "esp32emu.daemon", "esp32emu.emulator", "esp32emu.profile", "esp32emu.config",
    "esp32emu.control.server", "esp32emu.transports.pty", "esp32emu.firmware", "esp32emu.plant",
    "numpy", "argparse", "socket", "selectors", "typing", "json", "dataclasses", "ctypes", "pathlib",
}  # fmt: skip

#: The daemon's arguments: a plain start, and one that checks its telemetry rate against the
#: profile first (the ordinary way).
PLAIN = ["--pty", "--foreground"]
ORDINARY = ["--pty", "--foreground", "--telemetry-hz", "50"]

#: Runs the daemon's start-up in a fresh interpreter, as the ``esp32emu`` command does, and
#: reports what the interpreter had imported before it, what was imported when the port line
#: was written, and once the daemon is ready to serve (it exits instead of serving).
_PROBE = r"""
import sys

seen = {"interpreter": sorted(sys.modules)}  # what any Python here starts with (.pth files too)


def serve(self):
    import json

    seen["serve"] = sorted(m for m in sys.modules if m.startswith("esp32emu"))
    sys.stderr.write("PROBE " + json.dumps(seen) + "\n")


class Spy:  # stdout: notes what is imported when the first line is written

    def __init__(self, real):
        self.real = real

    def write(self, text):
        if "port" not in seen:
            seen["port"] = sorted(m for m in sys.modules if m.startswith("esp32emu"))
            seen["port_stdlib"] = sorted(m for m in sys.modules if not m.startswith("esp32emu"))
            import esp32emu.daemon  # only now: the snapshot is taken

            esp32emu.daemon.Daemon.serve = serve
        return self.real.write(text)

    def flush(self):
        self.real.flush()

    def fileno(self):
        return self.real.fileno()


sys.stdout = Spy(sys.stdout)
from esp32emu.launch import main

main(["--control", sys.argv[1], *sys.argv[2:]])
"""


def _probe(tmp_path: Path, argv: list[str]) -> dict[str, list[str]]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(tmp_path / "c.sock"), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("PROBE "))
    return json.loads(line[len("PROBE ") :])


def test_a_plain_start_prints_the_port_having_imported_only_what_opens_it(tmp_path: Path) -> None:
    seen = _probe(tmp_path, PLAIN)
    assert "esp32emu.port_claims" in seen["port"]  # the probe saw a plain start
    imported = set(seen["port"] + seen["port_stdlib"]) - set(seen["interpreter"])
    assert {m for m in imported if m in NOT_BEFORE_A_PLAIN_PORT or m.split(".")[0] == "numpy"} == set()
    assert "esp32emu.emulator" in seen["serve"]  # and the same daemon then came up


def test_an_ordinary_start_prints_the_port_after_its_checks(tmp_path: Path) -> None:
    seen = _probe(tmp_path, ORDINARY)
    assert {"esp32emu.cli", "esp32emu.profile", "esp32emu.emulator"} <= set(seen["port"])


@pytest.mark.parametrize("argv", [PLAIN, ORDINARY], ids=["plain", "ordinary"])
def test_port_is_printed_before_the_control_plane_is_imported(tmp_path: Path, argv: list[str]) -> None:
    seen = _probe(tmp_path, argv)
    assert (CONTROL_PLANE | CATALOGUES) & set(seen["port"]) == set()


@pytest.mark.parametrize("argv", [PLAIN, ORDINARY], ids=["plain", "ordinary"])
def test_the_port_is_printed_before_the_toml_parser_shutil_difflib_threading_and_string(
    tmp_path: Path, argv: list[str]
) -> None:
    seen = _probe(tmp_path, argv)
    assert NOT_BEFORE_THE_PORT & set(seen["port"] + seen["port_stdlib"]) == set()


def test_the_pty_client_watch_needs_no_subprocess_before_the_port(tmp_path: Path) -> None:
    """libc's inotify is reached through dlopen(NULL): no ``ldconfig -p`` child, no subprocess import."""
    seen = _probe(tmp_path, ORDINARY)
    assert "ctypes" in seen["port_stdlib"]  # the watch was made
    assert {"subprocess", "tempfile", "ctypes.util"} & set(seen["port_stdlib"]) == set()


@pytest.mark.parametrize("argv", [PLAIN, ORDINARY], ids=["plain", "ordinary"])
def test_control_plane_is_imported_before_the_board_is_served(tmp_path: Path, argv: list[str]) -> None:
    seen = _probe(tmp_path, argv)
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
