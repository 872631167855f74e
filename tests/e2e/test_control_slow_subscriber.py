"""Control clients that never read must not cost the board a line or a moment of board time.

Two subscribers to every stream stop reading while the board runs 10 s of board time. Another,
well-behaved subscriber and a Jetson on the pty must see every telemetry line and motor frame
of that time, one period (20 ms of board time) apart: a board held up by a stalled client's
socket shows as a stream that stops (the wait for board time runs out) or as lost lines. The
stalled clients themselves get what the contract promises once they read again: their
oldest messages dropped, never more than counted in ``dropped``.

Nothing here depends on how fast the machine is: board time, counts and order only. How
evenly the lines arrive on the wall clock is ``bench/bench_slow_subscriber.py``'s to report
(p50/p99/max period error, against a bare pty board measured in the same run).
"""

from __future__ import annotations

import json
import socket
from typing import Any

import pytest

from tests.e2e.test_faults_harness import Jetson, StreamTap, start_daemon
from tests.e2e.wire import missing_lines

pytestmark = pytest.mark.e2e

PERIOD_MS = 20  # telemetry.hz and firmware.motor_hz are 50 in the default profile
BOARD_S = 10
STALLED = 2
WAIT_S = 60.0  # a wait on the wall clock for what the board has already sent: only a hang fails it


def _stalled_subscriber(control: str) -> socket.socket:
    """A subscriber to every stream that never reads (a small receive buffer: it fills at once)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(control)
    s.sendall(b'{"cmd":"subscribe"}\n')
    return s


def _drain(s: socket.socket, until_t: int) -> list[dict[str, Any]]:
    """What a stalled subscriber has queued, read at last: up to its first message stamped at
    or after board time ``until_t`` (the backlog is through; the stream itself goes on)."""
    s.settimeout(WAIT_S)
    buf = b""
    msgs: list[dict[str, Any]] = []
    while not msgs or msgs[-1].get("t", -1) < until_t:
        chunk = s.recv(1 << 20)
        assert chunk, "the daemon closed a stalled subscriber"
        *lines, buf = (buf + chunk).split(b"\n")
        msgs += [json.loads(line) for line in lines]
    return msgs


@pytest.mark.timeout(240)
def test_stalled_subscribers_cost_no_line_and_no_board_time() -> None:
    with start_daemon(seed=11) as d:
        jetson = Jetson(d.port)
        good = StreamTap(d.control_path, ["telemetry", "motor"])
        stalled: list[socket.socket] = []
        try:
            jetson.wait_for(lambda m: "st" in m, 10)
            good.wait_for(lambda m: m.get("type") == "telemetry", 10)
            before = d.state()
            stalled = [_stalled_subscriber(d.control_path) for _ in range(STALLED)]
            t0 = before["t"]
            t1 = t0 + BOARD_S * 1000
            # 10 s of board time; the wait allows a starved board 4x that on the wall clock
            good.wait_for(lambda m: m.get("type") == "telemetry" and m["t"] >= t1, BOARD_S)
            jetson.wait_for(lambda m: "st" in m and m["t"] >= t1, BOARD_S)
            after = d.state()
            tel = [m["t"] for _, m in good.of("telemetry") if t0 <= m["t"] <= t1]
            mot = [m["t"] for _, m in good.of("motor") if t0 <= m["t"] <= t1]
            pty = [m["t"] for m in jetson.telemetry() if t0 <= m["t"] <= t1]
            drained = [_drain(s, after["t"]) for s in stalled]
        finally:
            for s in stalled:
                s.close()
            good.close()
            jetson.close()
        # the well-behaved subscriber: every message of the 10 s, each one period after the last
        assert len(tel) >= BOARD_S * 1000 // PERIOD_MS and missing_lines(tel, PERIOD_MS) == 0, tel[:3]
        assert len(mot) >= BOARD_S * 1000 // PERIOD_MS and missing_lines(mot, PERIOD_MS) == 0, mot[:3]
        assert not [m for _, m in good.msgs if "dropped" in m]
        # the Jetson: every telemetry line, unless this test process itself stopped reading the
        # pty long enough to fill it; the board drops such lines whole and counts each one
        stall_drops = after["serial"]["tx_stall_lines"] - before["serial"]["tx_stall_lines"]
        assert len(pty) > BOARD_S * 1000 // PERIOD_MS // 2
        assert missing_lines(pty, PERIOD_MS) <= stall_drops, (missing_lines(pty, PERIOD_MS), stall_drops)
        # the stalled ones: still served, their queue bounded, a gap only where a drop is counted
        for msgs in drained:
            stalled_tel = [m["t"] for m in msgs if m.get("type") == "telemetry" and m["t"] >= t0]
            dropped = max((m.get("dropped", 0) for m in msgs), default=0)
            assert stalled_tel, "a stalled subscriber got nothing once it read again"
            assert missing_lines(stalled_tel, PERIOD_MS) <= dropped
        assert d.returncode is None
        print(f"host stalls the board halted through: {after['stalls']}; pty stall drops: {stall_drops}")
