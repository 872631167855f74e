"""CLI output for people and pipes: no traceback when the reader goes, readable ``ctl faults``."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", [["profile", "show", "esp32s3-balance"], ["profiles"]])
def test_a_reader_that_goes_away_is_not_an_error(argv: list[str]) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "esp32emu", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # like `| head` that already exited: every write gets EPIPE
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.wait(timeout=30) == 0
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
