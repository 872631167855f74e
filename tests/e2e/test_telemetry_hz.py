"""``--telemetry-hz N``: a slower telemetry stream (or none) for people reading a terminal."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import lines, open_port, wait_state

pytestmark = pytest.mark.e2e


def _read(d: BoardHandle, seconds: float) -> list[object]:
    with open_port(d) as port:
        return list(lines(port, seconds, keepalive=b"H\n"))


def test_zero_sends_events_only(start_board: BoardFactory) -> None:
    d = start_board(args=("--telemetry-hz", "0"))
    try:
        wait_state(d, lambda s: s["cal"] == 1)
        got = _read(d, 1.5)
        assert {"ev": "jetson", "link": "active"} in got  # events still flow
        assert not [x for x in got if isinstance(x, dict) and "st" in x]
        assert d.request("profile")["profile"]["telemetry"]["hz"] == 0
    finally:
        assert d.stop() == 0


def test_two_hz_sends_two_lines_a_second(start_board: BoardFactory) -> None:
    d = start_board(args=("--telemetry-hz", "2"))
    try:
        wait_state(d, lambda s: s["cal"] == 1)
        got: list[dict[str, object]] = []
        with open_port(d) as port:  # 6 lines: 2.5 s of board time, however long the wall clock takes
            for item in lines(port, 60.0, keepalive=b"H\n"):
                if isinstance(item, dict) and "st" in item:
                    got.append(item)
                    if len(got) == 6:
                        break
        ts = [x["t"] for x in got]
        assert len(ts) == 6 and all(b - a == 500 for a, b in itertools.pairwise(ts)), ts  # type: ignore[operator]
    finally:
        assert d.stop() == 0


@pytest.mark.parametrize("value", ["7", "-1", "2000", "fast"])
def test_a_bad_rate_is_a_usage_error(value: str, tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "esp32emu", "--pty", "--control", str(tmp_path / "c.sock"), "--telemetry-hz", value],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert r.returncode == 2
    assert "usage:" in r.stderr and "--telemetry-hz" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "c.sock").exists()
