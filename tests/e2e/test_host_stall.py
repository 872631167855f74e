"""A suspended daemon (SIGSTOP … SIGCONT) halts the board instead of replaying the gap.

``A`` reaches the board, the host freezes for 4 s while the Jetson keeps heartbeating and
sends ``D`` 0.3 s in; on resume the board's clock continues from where it stopped, so the
arming hold (3 s here) cannot have completed: ``D`` aborts it. No ``jetson lost``/``active``
pair, no jump in the telemetry's board time, a stderr line, and ``state.stalls`` counts the
stall. The hold and the heartbeat timeout are long so that a test process starved of CPU for
a moment still stops the board inside them: what is checked is board time and order.
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import ev, lines, missing_lines, open_port, tel, wait_line, wait_state

FROZEN_S = 4.0
HOLD_MS = 3000  # shorter than the freeze: a board that replayed the gap would arm


@pytest.mark.smoke
def test_sigstop_halts_the_board_and_d_aborts_the_hold(tmp_path: Path, start_board: BoardFactory) -> None:
    prof = tmp_path / "long-hold.toml"
    prof.write_text(
        f'extends = "esp32s3-balance"\nname = "long-hold"\n[safety]\narm_hold_ms = {HOLD_MS}\n'
        f"[jetson]\nheartbeat_timeout_ms = {HOLD_MS}\n"
    )
    board = start_board(profile=str(prof))
    wait_state(board, lambda s: s["cal"] == 1)
    with open_port(board) as port:
        wait_line(port, tel(jet=1))
        port.write(b"H\nA\n")
        wait_line(port, ev("arming", src="jetson"), keepalive=b"H\n")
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
        seen = [item for item in lines(port, 1.5, keepalive=b"H\n") if isinstance(item, dict)]
        board.wait_for("arm_aborted", why="cmd", timeout=10)
    events = [d for d in seen if "ev" in d]
    assert any(d["ev"] == "arm_aborted" and d["why"] == "cmd" for d in events), events
    assert not any(d["ev"] == "armed" for d in events), events
    assert not any(d["ev"] == "jetson" for d in events), events  # no lost/active pair
    # Board time, from the control stream: the hold was aborted before it had run its 3 s
    # (the 4 s freeze was not board time), and the telemetry has no jump across the freeze.
    stamped = list(zip(board.event_times, board.events, strict=False))
    t_arming = max(t for t, e in stamped if e.get("ev") == "arming")
    t_aborted = max(t for t, e in stamped if e.get("ev") == "arm_aborted")
    assert 0 <= t_aborted - t_arming < HOLD_MS, (t_arming, t_aborted)
    telem = [d["t"] for d in board.telemetry if d["t"] >= t_arming]
    assert telem and telem[-1] > t_aborted and missing_lines(telem, 20) == 0
    # the loop's own record: one halt at least as long as the freeze (SIGSTOP guarantees it)
    stalls = board.state()["stalls"]
    assert stalls["count"] >= 1
    assert stalls["total_ms"] >= FROZEN_S * 1000 * 0.8
    assert board.stop() == 0
    err = board.stderr_text()
    assert "host stalled" in err and "board halted" in err, err


@pytest.mark.smoke
def test_a_healthy_daemon_reports_no_stall(board: BoardHandle) -> None:
    """Start-up work (numpy's import for the IMU noise) is not a stall of the running board."""
    with open_port(board) as port:
        wait_line(port, tel(cal=1))
    assert board.stop() == 0
    err = board.stderr_text()
    # Start-up must never stall the board (it used to halt at t=23 ms, inside the first control
    # ticks, for the whole numpy import, and nowhere else). A machine so busy that it stalls the
    # daemon all along (seen at a load of 35 on 2 cores: a stall every ~100 ms from t=0) may stall
    # it there too, which says nothing of start-up.
    resumed_at = [int(t) for t in re.findall(r"resumes at t=(\d+) ms", err)]
    early, later = [t for t in resumed_at if t < 100], [t for t in resumed_at if t >= 100]
    assert not early or len(later) >= 2, err
