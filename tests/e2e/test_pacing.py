"""CH343 pacing through the real daemon: a flooding Jetson is served at baud/10, losslessly.

The client writes ``C`` lines as fast as pyserial lets it for 10 s. The paced CH343 accepts a
small window ahead of its UART and then stops reading the pty, so the client's blocking write
waits — the same back-pressure a real USB-UART bridge applies — and every line reaches the
firmware, in order, at no more than 115200/10 = 11 520 bytes per second of board time.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import open_port, wait_state

pytestmark = pytest.mark.e2e

RATE = 115200 / 10
FLOOD_S = 10.0
MAX_LINE = 64  # serial.max_line: the longest line the link releases at once


def paced_profile(tmp_path: Path) -> str:
    path = tmp_path / "paced.toml"
    path.write_text('name = "paced"\nversion = 1\nextends = "esp32s3-balance"\n[serial]\npace = true\n')
    return str(path)


def test_a_10s_flood_is_processed_at_baud_over_10_with_no_line_lost(tmp_path: Path, start_board: BoardFactory) -> None:
    d = start_board(profile=paced_profile(tmp_path))
    port = open_port(d, timeout=0.1)
    lines = [f"C{i % 1000},{i // 1000}\n".encode() for i in range(40_000)]
    written = {"bytes": 0, "lines": 0}
    received: list[bytes] = []
    stop = threading.Event()

    def writer() -> None:
        end = time.monotonic() + FLOOD_S
        i = 0
        while time.monotonic() < end and i < len(lines):
            block = b"".join(lines[i : i + 32])
            port.write(block)  # blocks while the CH343 pushes back
            written["bytes"] += len(block)
            i += 32
        written["lines"] = i

    def reader() -> None:
        while not stop.is_set():
            received.append(port.read(65536))

    try:
        wait_state(d, lambda s: s["cal"] == 1)
        threads = [threading.Thread(target=writer), threading.Thread(target=reader)]
        for t in threads:
            t.start()
        time.sleep(1.5)
        samples = [d.state()]
        for _ in range(4):
            time.sleep(1.8)
            samples.append(d.state())
        threads[0].join(timeout=FLOOD_S + 5)
        assert not threads[0].is_alive()
        first, last = samples[0], samples[-1]
        delivered = last["serial"]["rx_delivered"] - first["serial"]["rx_delivered"]
        board_s = (last["uptime_ms"] - first["uptime_ms"]) / 1000
        print(f"paced RX: {delivered / board_s:.0f} B/s of board time (UART {RATE:.0f}), {written['lines']} lines")
        # Never faster than the UART, in board time (uptime_ms is the board's clock): at most
        # baud/10 bytes a second, give or take the one line in flight at either end. (Slower
        # happens where the machine starves the flooding client or the daemon: how close to
        # the UART the throughput comes is bench/bench_pacing.py's to report.)
        assert delivered <= RATE * board_s + 2 * MAX_LINE, (delivered, board_s)
        assert delivered > 0
        # order: the drive setpoint the firmware holds only ever moves forward through the flood
        idx = [s["jetson_drive"][0] + 1000 * s["jetson_drive"][1] for s in samples]
        assert idx == sorted(idx) and idx[0] < idx[-1]
        # nothing lost: every byte written reaches the firmware, and no line was mangled
        final = wait_state(d, lambda s: s["serial"]["rx_delivered"] >= written["bytes"], timeout=5.0)
        assert final["serial"]["rx_delivered"] == final["serial"]["rx_bytes"] == written["bytes"]
        time.sleep(0.3)
        stop.set()
        threads[1].join(timeout=2)
        out = b"".join(received)
        assert b'"ev":"err"' not in out
        assert final["serial"]["tx_overflow_lines"] == 0  # 50 Hz telemetry fits the paced line
    finally:
        stop.set()
        port.close()
        assert d.stop() == 0
