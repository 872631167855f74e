"""A pty client at an extreme termios baud must not slow the board's loop down.

A 4 Mbaud client once cost the loop seconds per line (the pings took 2-4.6 s): the board then
no longer keeps its time. So the check is board time: with such a client attached and read,
2 s of it pass (within a wait that only a stuck loop runs out of), every telemetry line one
period after the last, and requests are answered. How long a ping takes is the bench's.
"""

from __future__ import annotations

import pytest

from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import missing_lines, open_port, run_board_for, wait_state

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize("baud", [4_000_000, 50])
def test_the_board_keeps_its_time_with_a_pty_client_at_an_extreme_baud(baud: int, start_board: BoardFactory) -> None:
    d = start_board()
    try:
        with open_port(d, baud=baud, timeout=0.05) as port:
            wait_state(d, lambda s: s["serial"]["client_baud"] == baud, timeout=30)
            telemetry = run_board_for(d, 2000, meanwhile=lambda: port.read(65536))
            assert d.request("ping")["pong"] is True
            assert d.state()["serial"]["baud_mismatch"] is True
        assert len(telemetry) >= 2000 // 20 - 1 and missing_lines(telemetry, 20) == 0, telemetry[:5]
    finally:
        assert d.stop() == 0
