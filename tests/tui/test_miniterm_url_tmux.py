"""pyserial's miniterm on an ``esp32emu://`` URL, typed into a real terminal (tmux).

The command is the one docs/python-api.md gives, with only ``.venv/bin/`` replaced by this
test's interpreter; the keys are what a person types. What the board answered is read off the
screen in order; the transcript is printed (``pytest -s``) and kept beside the test's tmp files.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest

from tests.tui.tmux import Tmux

pytestmark = [pytest.mark.tui, pytest.mark.e2e]

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 60.0


def documented_miniterm_command() -> str:
    text = (ROOT / "docs" / "python-api.md").read_text()
    m = re.search(r"^\.venv/bin/python -m esp32emu\.urlhandler\.miniterm .*esp32emu://.*$", text, re.M)
    assert m, "docs/python-api.md lost its miniterm command line"
    return m[0]


def screen_events(screen: str) -> list[dict[str, object]]:
    """The board's lines on the screen, in order: miniterm with ``--eol LF`` shows each on a row
    of its own (the documented URL asks for events only, which fit a row)."""
    out: list[dict[str, object]] = []
    for row in screen.splitlines():
        row = row.strip()
        if row.startswith("{") and row.endswith("}"):
            out.append(json.loads(row))
    return out


def wait_events(term: Tmux, want: list[dict[str, str]]) -> list[dict[str, object]]:
    """Wait until the screen shows every event of ``want`` in that order; returns all it shows."""
    deadline = time.monotonic() + WAIT_S
    seen: list[dict[str, object]] = []
    while time.monotonic() < deadline:
        seen = screen_events(term.history())
        it = iter(seen)
        if all(any(line == w for line in it) for w in want):
            return seen
        time.sleep(0.1)
    raise AssertionError(f"{want} not on screen in order after {WAIT_S} s:\n{term.history()}")


def test_miniterm_on_an_esp32emu_url_arms_after_a_heartbeat_and_estops(tmp_path: Path) -> None:
    command = documented_miniterm_command().replace(".venv/bin/python", sys.executable, 1)
    term = Tmux(command, width=100, height=40)
    try:
        wait_events(term, [{"ev": "ready"}])
        term.send("H", "Enter")
        wait_events(term, [{"ev": "ready"}, {"ev": "jetson", "link": "active"}])
        term.send("A", "Enter")
        wait_events(term, [{"ev": "arming", "src": "jetson"}, {"ev": "armed", "src": "jetson"}])
        term.send("E", "Enter")
        seen = wait_events(
            term,
            [
                {"ev": "jetson", "link": "active"},
                {"ev": "arming", "src": "jetson"},
                {"ev": "armed", "src": "jetson"},
                {"ev": "estop", "src": "jetson"},
                {"ev": "disarmed", "why": "estop"},
            ],
        )
        term.send("C-]")  # miniterm's quit key
        assert term.wait_exit(WAIT_S) == 0
        transcript = term.history()
    finally:
        term.kill()
    (tmp_path / "miniterm-transcript.txt").write_text(f"$ {command}\n{transcript}")
    print(f"$ {command}\n{transcript}")
    names = [line.get("ev") for line in seen]
    assert names.index("armed") < names.index("estop") < names.index("disarmed")
    assert "--- Miniterm on esp32emu://" in transcript
    assert not [json.dumps(line) for line in seen if "t" in line], "the documented URL asks for events only"
