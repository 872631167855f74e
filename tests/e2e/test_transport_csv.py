"""A client written for the CSV example dialect drives the robot; only its parser differs.

``examples/csv_client.py`` *is* ``examples/jetson_client.py`` with another ``parse()``: it
imports the JSON client's workflow and swaps the board class whose ``read()`` parses lines.
Against the CSV profile it calibrates, arms, drives (the robot moves) and disarms; the
unchanged JSON client cannot make sense of the same board.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.e2e.conftest import BoardFactory

pytestmark = pytest.mark.e2e

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run_client(script: str, port: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(EXAMPLES / script), port, *args], capture_output=True, text=True, timeout=60
    )


def test_the_csv_client_arms_drives_and_disarms_a_csv_board(start_board: BoardFactory) -> None:
    d = start_board(profile="esp32s3-balance-csv")
    try:
        done = run_client("csv_client.py", d.link, "--drive-s", "1.5", "--speed", "300", "--timeout", "20")
        assert done.returncode == 0, done.stdout + done.stderr
        assert "armed; driving" in done.stdout and "done" in done.stdout
        top = float(done.stdout.split("top speed ")[1].split()[0])
        assert top > 0.05
    finally:
        assert d.stop() == 0


def test_the_json_client_unchanged_cannot_read_a_csv_board(start_board: BoardFactory) -> None:
    d = start_board(profile="esp32s3-balance-csv")
    try:
        done = run_client("jetson_client.py", d.link, "--timeout", "3")
        assert done.returncode != 0
        assert "armed" not in done.stdout
    finally:
        assert d.stop() == 0
