"""A pty client at an extreme termios baud must not slow the board's loop down."""

from __future__ import annotations

import time

import pytest

from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import open_port

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize("baud", [4_000_000, 50])
def test_pings_stay_fast_with_a_pty_client_at_an_extreme_baud(baud: int, start_board: BoardFactory) -> None:
    d = start_board()
    try:
        with open_port(d, baud=baud, timeout=0.05) as port:
            deadline = time.monotonic() + 5
            while d.state()["serial"]["client_baud"] != baud and time.monotonic() < deadline:
                port.read(65536)
            pings = []
            for _ in range(10):
                port.read(65536)
                t0 = time.monotonic()
                d.request("ping")
                pings.append(time.monotonic() - t0)
            pings.sort()
            assert pings[5] < 0.3, pings  # the median was 2-4.6 s at 4 Mbaud
    finally:
        assert d.stop() == 0
