"""The worked example of docs/extending.md still works: applied to a copy of esp32emu, it passes.

The document says adding a verb is one entry in ``commands.py`` and adding a fault one entry in
``faults.py`` (plus a key in ``tui/keys.py``). This test takes the code blocks out of
the document, puts them exactly there in a copy of the package (nowhere else), and runs the
document's own tests against that copy in a fresh interpreter. A catalogue that stops being the
one place to edit, or a document that drifts from the code, fails here.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import esp32emu

#: The document's tests run 3 s of board time on the virtual clock: CPU-bound, slow on a loaded machine.
pytestmark = pytest.mark.timeout(900)

DOC = Path(__file__).resolve().parents[2] / "docs" / "extending.md"
PACKAGE = Path(esp32emu.__file__).resolve().parent

#: What the document's tests need to be imported with (the document shows only their bodies).
_TEST_IMPORTS = """\
from esp32emu import Emulator, VirtualClock
from esp32emu.cli import _ctl_request
from esp32emu.control.actions import ctl_help
from esp32emu.control.protocol import handle_request
from esp32emu.scenario.model import parse_scenario
"""


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)


def _split(block: str, entry: str) -> tuple[str, str]:
    """A block's module-level helpers, and its catalogue entry (the text from ``entry(``)."""
    at = block.index(f"\n{entry}(")
    return block[:at].strip() + "\n", block[at:].strip()


def _insert(path: Path, before: str, text: str, *, after_marker: str = "") -> None:
    """Put ``text`` before the first ``before`` found after ``after_marker`` in ``path``."""
    source = path.read_text()
    start = source.index(after_marker) if after_marker else 0
    at = source.index(before, start)
    path.write_text(source[:at] + text + source[at:])


def _entry(text: str) -> str:
    return textwrap.indent(text.rstrip(",") + ",", " " * 8) + "\n"


def test_the_documented_verb_and_fault_work_when_added_where_the_document_says(tmp_path: Path) -> None:
    verb, fault, tests = _blocks()
    copy = tmp_path / "esp32emu"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))

    helpers, entry = _split(verb, "Command")
    commands = copy / "commands.py"
    source = commands.read_text()
    widened = source.replace(
        "from esp32emu.firmware.crsf import RC_CHANNELS, RC_MAX_US, RC_MIN_US",
        "from esp32emu.firmware.crsf import RC_CENTRE_US, RC_CHANNELS, RC_HALF_SPAN_US, RC_MAX_US, RC_MIN_US",
    )
    assert widened != source, "the crsf import of commands.py changed: update docs/extending.md"
    commands.write_text(widened)
    _insert(commands, "_FAULT_NAME = ", helpers + "\n\n")
    _insert(commands, "    )\n}\n", _entry(entry), after_marker="COMMANDS: dict")

    helpers, entry = _split(fault, "FaultSpec")
    faults = copy / "faults.py"
    _insert(faults, "FAULTS: dict", helpers + "\n\n")
    _insert(faults, "    )\n}\n", _entry(entry), after_marker="FAULTS: dict")

    key_line = re.search(r'`(_f\("\w", "imu_unplugged"\))`', DOC.read_text())
    assert key_line, "docs/extending.md no longer shows the fault's key line"
    _insert(copy / "tui" / "keys.py", "\n", f"\n    {key_line.group(1)},", after_marker='_f("m", "motor_dead"')

    script = tmp_path / "run_example.py"
    script.write_text(
        _TEST_IMPORTS
        + "\n\n"
        + tests
        + "\n\ntest_sticks_sets_ch2_and_ch1_from_fractions_on_every_surface()"
        + "\ntest_imu_unplugged_blanks_the_imu_and_plugging_back_recalibrates()"
        + "\nassert 'sticks SPEED [STEER]' in ctl_help(), ctl_help()"
        + "\nimport esp32emu.tui.keys  # its table checks at load that every fault has a key"
        + "\nprint('example ok')\n"
    )
    run = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0 and "example ok" in run.stdout, run.stderr[-3000:]


def test_the_copy_is_what_runs(tmp_path: Path) -> None:
    """The example's run would prove nothing if the interpreter imported the installed package."""
    copy = tmp_path / "esp32emu"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    run = subprocess.run(
        [sys.executable, "-c", "import esp32emu; print(esp32emu.__file__)"],
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert Path(run.stdout.strip()).resolve() == (copy / "__init__.py").resolve(), run.stderr
