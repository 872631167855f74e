"""The esp32emu every bench measures: the one installed for this Python, never a checkout beside it.

Run from a checkout (``python bench/bench_x.py``), Python puts ``bench/`` first on ``sys.path``,
so ``import esp32emu`` finds the installed package. A child started with ``python -m`` or
``python -c`` puts its working directory first instead, which from the checkout's root is the
source tree: pure Python even where the installed package is compiled. So daemons run as the
``esp32emu`` command installed beside this interpreter (what a user types), and a Python child
that imports esp32emu runs in :data:`CHILD_CWD`.

:func:`banner` prints which build runs and where it comes from, first thing in every bench.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import esp32emu
from esp32emu.build import describe

#: A working directory without an ``esp32emu`` package in it, for Python children.
CHILD_CWD = str(Path(__file__).resolve().parent)


def esp32emu_command() -> list[str]:
    """How to start the installed esp32emu: its command beside this interpreter, else on PATH."""
    beside = Path(sys.executable).with_name("esp32emu")
    found = str(beside) if beside.is_file() else shutil.which("esp32emu")
    if found is None:
        raise SystemExit(f"bench: no esp32emu command beside {sys.executable} or on PATH: pip install . first")
    return [found]


def banner() -> None:
    """One line: the version, the build (compiled or not, stale or not), where it was imported
    from, and the command the daemons run (with its own ``--version`` if that says otherwise)."""
    here = f"esp32emu {esp32emu.__version__} ({describe()})"
    command = esp32emu_command()
    theirs = subprocess.run([*command, "--version"], capture_output=True, text=True, check=True).stdout.strip()
    print(f"bench: {here} from {Path(esp32emu.__file__).parent}; daemons: {command[0]}", flush=True)
    if theirs != here:
        print(f"bench: WARNING: the daemons run another build: {theirs}", flush=True)
