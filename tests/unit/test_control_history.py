"""The control server's event history stays bounded through a fault storm, on the virtual clock.

Every fault set or cleared is a control message, and the events it causes follow; the server
keeps them for late subscribers. Kept as dicts up to a count of 20,000 they grew the daemon by
0.3-0.5 MB a minute for the better part of an hour of faults. Now the kept JSON lines add up to
at most ``HISTORY_BYTES``: here a storm overflows a small limit many times over, and the
history, the memory Python holds and the replay a late subscriber gets are checked in counts
and board time, never wall time.
"""

from __future__ import annotations

import json

import pytest

from esp32emu.control import server as control_server
from stress.fault_storm import Storm, run_virtual

SMALL_LIMIT = 16 * 1024


def test_a_long_storm_keeps_the_history_within_its_bytes_and_memory_flat(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(control_server, "HISTORY_BYTES", SMALL_LIMIT)
    # 30 board seconds, a fault toggled every 10 ms; memory traced from 10 s on, sampled at 20 and 30 s
    res = run_virtual(0.5, seed=2, tick_ms=10, trace_from=10 / 60, sample_s=10)
    assert res.requests >= 3000
    for s in res.samples:
        assert s.history_bytes <= SMALL_LIMIT, s
        assert s.history_lines <= SMALL_LIMIT // 40, s  # no kept line is shorter than 40 bytes
    last = res.samples[-1]
    assert last.history_total > 20 * last.history_lines, "the storm overflowed the limit many times over"
    # What the board and the server hold did not grow with the faults: of the memory esp32emu's
    # code allocated after 10 s, what is still held is noise (kept as before, the history alone
    # would hold about 1 MiB more every 10 board seconds of this storm)
    first, last = res.samples
    assert first.esp32emu_kib < 128 and last.esp32emu_kib - first.esp32emu_kib < 32, res.samples


def test_a_storm_of_fault_requests_is_seeded() -> None:
    a, b = Storm(5), Storm(5)
    assert [a.tick() for _ in range(200)] == [b.tick() for _ in range(200)]
    assert a.requests >= 200


class _Loop:
    def add_reader(self, fd: int, cb: object, **kw: object) -> None: ...
    def remove_reader(self, fd: int) -> None: ...
    def add_writer(self, fd: int, cb: object) -> None: ...
    def remove_writer(self, fd: int) -> None: ...
    def call_later(self, delay: float, cb: object) -> None: ...


class _Socket:
    def __init__(self) -> None:
        self.sent = bytearray()

    def fileno(self) -> int:
        return 7

    def send(self, data: bytes) -> int:
        self.sent += data
        return len(data)

    def close(self) -> None: ...


def test_a_late_subscriber_after_an_overflow_gets_the_newest_lines_in_order_and_the_count_lost(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from esp32emu import Emulator, VirtualClock
    from esp32emu.control.protocol import handle_request

    monkeypatch.setattr(control_server, "HISTORY_BYTES", 4096)
    emu = Emulator(clock=VirtualClock(), seed=1)
    emu.keep_outputs = False
    srv = control_server.ControlServer(emu, _Loop(), "/nonexistent")  # type: ignore[arg-type]
    emu.add_listener(srv._on_emission)
    for i in range(300):  # 600 control messages, each naming its factor: the order shows
        handle_request(emu, {"cmd": "fault", "name": "imu_noise", "params": {"factor": float(i)}})
        handle_request(emu, {"cmd": "clear", "name": "imu_noise"})
    sock = _Socket()
    client = control_server._Client(sock)  # type: ignore[arg-type]
    srv.clients[client.fd] = client
    srv._request(client, b'{"cmd":"subscribe","streams":["control"],"history":true}')
    reply, *replayed = [json.loads(line) for line in bytes(sock.sent).splitlines()]
    kept = len(srv.history)
    assert reply["history"] == {"replayed": kept, "lost": srv.history_total - kept}
    assert 0 < kept < 600 and reply["history"]["lost"] > 0
    assert len(replayed) == kept and all(m["history"] is True and m["type"] == "control" for m in replayed)
    factors = [m["data"]["params"]["factor"] for m in replayed if m["data"].get("set")]
    assert factors == [float(i) for i in range(300 - len(factors), 300)], "the newest, oldest first"
    assert sum(len(line) for _, line in srv.history) == srv.history_bytes <= 4096
