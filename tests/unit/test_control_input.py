"""The control server's request splitting, driven in-process with a fake socket and loop.

A deep pipeline must cost the same per request as a shallow one (the server once copied the
whole unanswered buffer for every request it took off it), and an oversized request gets one
reply however many reads it arrives in.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.control import server as control_server
from esp32emu.faults import FAULTS


class _FakeLoop:
    def __init__(self) -> None:
        self.soon: list[Callable[[], None]] = []

    def add_reader(self, fd: int, cb: Any) -> None: ...
    def remove_reader(self, fd: int) -> None: ...
    def add_writer(self, fd: int, cb: Any) -> None: ...
    def remove_writer(self, fd: int) -> None: ...

    def call_later(self, delay: float, cb: Callable[[], None]) -> None:
        self.soon.append(cb)

    def drain(self) -> None:
        while self.soon:
            batch, self.soon = self.soon, []
            for cb in batch:
                cb()


class _FakeSocket:
    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = chunks
        self.sent = bytearray()

    def fileno(self) -> int:
        return 99

    def recv(self, n: int) -> bytes:
        if not self.chunks:
            raise BlockingIOError
        return self.chunks.pop(0)

    def send(self, data: bytes) -> int:
        self.sent += data
        return len(data)

    def close(self) -> None: ...


def _serve(chunks: list[bytes]) -> list[dict[str, Any]]:
    emu = Emulator(load_profile("esp32s3-balance"), clock=VirtualClock(), seed=1)
    loop = _FakeLoop()
    srv = control_server.ControlServer(emu, loop, "/nonexistent")  # type: ignore[arg-type]
    sock = _FakeSocket(chunks)
    client = control_server._Client(sock)  # type: ignore[arg-type]
    srv.clients[client.fd] = client
    while sock.chunks:
        srv._readable(client)
        loop.drain()
    loop.drain()
    return [json.loads(line) for line in bytes(sock.sent).splitlines()]


def _pipeline_s(n: int) -> float:
    t0 = time.process_time()
    replies = _serve([b'{"cmd":"ping"}\n' * n])
    took = time.process_time() - t0
    assert len(replies) == n and all(r["ok"] for r in replies)
    return took


def test_a_deep_pipeline_costs_the_same_per_request_as_a_shallow_one() -> None:
    small = min(_pipeline_s(2000) for _ in range(3))
    big = min(_pipeline_s(30000) for _ in range(2))  # CPU time, the quickest of each: a busy neighbour only adds
    assert big < 50 * small + 0.3, (small, big)  # linear is 15x; the old per-request copy made it ~85x


def test_an_oversized_request_in_many_reads_gets_one_reply_then_the_next_request_is_served() -> None:
    pad = b"x" * 65536
    chunks = [b'{"cmd":"ping","pad":"'] + [pad] * 40 + [b'"}\n{"cmd":"ping"}\n']
    replies = _serve(chunks)
    assert len(replies) == 2, replies[:3]
    assert replies[0]["ok"] is False and "request too long" in replies[0]["error"]
    assert replies[1] == {"ok": True, "pong": True}


def test_requests_split_across_reads_are_reassembled_in_order() -> None:
    # ``clear`` of a fault that is not active changes nothing and its reply names the fault, so
    # the order shows (a stray field to tell pings apart is refused: verbs take only their fields).
    names = [sorted(FAULTS)[i % len(FAULTS)] for i in range(50)]
    data = b"".join(json.dumps({"cmd": "clear", "name": n}).encode() + b"\n" for n in names)
    replies = _serve([data[i : i + 7] for i in range(0, len(data), 7)])
    assert replies == [{"ok": True, "fault": n, "was_active": False} for n in names]
