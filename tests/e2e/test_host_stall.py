"""A suspended daemon (SIGSTOP … SIGCONT) halts the board instead of replaying the gap.

``A`` reaches the board, the host freezes for 1.5 s while the Jetson keeps heartbeating and
sends ``D`` 0.3 s in; on resume the board's clock continues from where it stopped, so the
arming hold cannot have completed: ``D`` aborts it. No ``jetson lost``/``active`` pair, a
stderr line, and ``state.stalls`` counts the stall.
"""

from __future__ import annotations

import os
import re
import signal
import time

from esp32emu.testing import BoardHandle
from tests.e2e.wire import ev, lines, open_port, tel, wait_line

FROZEN_S = 1.5


def test_sigstop_halts_the_board_and_d_aborts_the_hold(ready_board: BoardHandle) -> None:
    board = ready_board
    with open_port(board) as port:
        wait_line(port, tel(jet=1))
        port.write(b"A\n")
        wait_line(port, ev("arming", src="jetson"), keepalive=b"")
        t_before = board.state()["t"]
        assert board.proc is not None
        os.kill(board.proc.pid, signal.SIGSTOP)
        try:
            t_stop = time.monotonic()
            sent_d = False
            while time.monotonic() - t_stop < FROZEN_S:
                port.write(b"H\n")
                if not sent_d and time.monotonic() - t_stop >= 0.3:
                    port.write(b"D\n")
                    sent_d = True
                time.sleep(0.1)
        finally:
            os.kill(board.proc.pid, signal.SIGCONT)
        t_cont = time.monotonic()
        seen = [item for item in lines(port, 1.5, keepalive=b"H\n") if isinstance(item, dict)]
        wall_s = time.monotonic() - t_cont
    events = [d for d in seen if "ev" in d]
    assert any(d["ev"] == "arm_aborted" and d["why"] == "cmd" for d in events), events
    assert not any(d["ev"] == "armed" for d in events), events
    assert not any(d["ev"] == "jetson" for d in events), events  # no lost/active pair
    telem = [d["t"] for d in seen if "st" in d]
    # Board time from the hold's start to the last line is the time the host ran, not the
    # time it was frozen: well under the 0.5 s hold plus the frozen 1.5 s.
    assert telem[-1] - t_before < (wall_s + 0.5) * 1000, (t_before, telem[-1], wall_s)
    stalls = board.state()["stalls"]
    assert stalls["count"] >= 1
    assert stalls["total_ms"] >= FROZEN_S * 1000 * 0.8
    assert board.stop() == 0
    err = board.stderr_text()
    assert "host stalled" in err and "board halted" in err, err


def test_a_healthy_daemon_reports_no_stall(board: BoardHandle) -> None:
    """Start-up work (numpy's import for the IMU noise) is not a stall of the running board."""
    with open_port(board) as port:
        wait_line(port, tel(cal=1))
    assert board.stop() == 0
    err = board.stderr_text()
    # A busy machine may really stall the daemon later on; start-up must never (it used to
    # halt at t=23 ms, inside the first control ticks, for the whole numpy import).
    resumed_at = [int(t) for t in re.findall(r"resumes at t=(\d+) ms", err)]
    assert not [t for t in resumed_at if t < 100], err
