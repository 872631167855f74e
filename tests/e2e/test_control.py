"""Control-plane robustness against the real daemon: many clients, rude clients, bad input.

Whatever a control client does — connect by the dozen, pipeline thousands of requests, stop
reading, vanish mid-request, send garbage — the board keeps its output on the pty and the
daemon forgets the client cleanly (its fds go away).
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError
from esp32emu.testing import BoardHandle
from tests.e2e.test_faults_harness import Jetson, StreamTap, calibrated_board
from tests.e2e.wire import missing_lines

pytestmark = pytest.mark.e2e


@pytest.fixture
def rig() -> Iterator[tuple[BoardHandle, Jetson]]:
    """A calibrated board and a Jetson on its port."""
    with calibrated_board(seed=5) as pair:
        yield pair


def _sockets(pid: int) -> int:
    """Socket fds the daemon holds (listening socket + one per client)."""
    n = 0
    for name in os.listdir(f"/proc/{pid}/fd"):
        try:
            if os.readlink(f"/proc/{pid}/fd/{name}").startswith("socket:"):
                n += 1
        except OSError:
            pass
    return n


def _wait_sockets(pid: int, want: int, timeout: float = 5.0) -> int:
    deadline = time.monotonic() + timeout
    n = _sockets(pid)
    while n != want and time.monotonic() < deadline:
        time.sleep(0.05)
        n = _sockets(pid)
    return n


def _raw(d: BoardHandle) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(d.control_path)
    return s


def _lines(s: socket.socket, n: int) -> list[dict[str, object]]:
    buf = b""
    while buf.count(b"\n") < n:
        chunk = s.recv(1 << 16)
        if not chunk:
            break
        buf += chunk
    return [json.loads(x) for x in buf.split(b"\n")[:n]]


def _still_serving(d: BoardHandle, j: Jetson) -> None:
    """The board still talks on the pty and answers on the socket."""
    mark = j.mark()
    j.wait_for(lambda m: "st" in m, 3, mark=mark)
    assert d.request("ping")["pong"] is True
    assert d.returncode is None


def test_many_clients_at_once(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    base = _sockets(d.proc.pid)
    errors: list[BaseException] = []
    replies: list[int] = []
    lock = threading.Lock()

    def worker(i: int) -> None:
        try:
            with ControlClient(d.control_path, timeout=10) as c:
                for _ in range(20):
                    st = c.request("state")["state"]
                    assert st["profile"] == "esp32s3-balance"
                with lock:
                    replies.append(i)
        except BaseException as exc:
            with lock:
                errors.append(exc)

    subscribers = [StreamTap(d.control_path, ["telemetry"]) for _ in range(10)]
    try:
        t_start = d.state()["t"]
        threads = [threading.Thread(target=worker, args=(i,)) for i in range(60)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert not errors, errors[:3]
        assert len(replies) == 60
        for tap in subscribers:  # none starved while the others requested: every line, in order
            tap.wait_for(lambda m: m.get("type") == "telemetry" and m["t"] >= t_start + 500, 5)
            ts = [m["t"] for _, m in tap.of("telemetry")]
            assert missing_lines(ts, 20) == 0 and not [m for _, m in tap.msgs if "dropped" in m]
        _still_serving(d, j)
    finally:
        for tap in subscribers:
            tap.close()
    assert _wait_sockets(d.proc.pid, base) == base, "the daemon kept sockets of finished clients"


@pytest.mark.smoke
def test_pipelined_requests_all_answered_in_order(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    s = _raw(d)
    try:
        s.sendall(b'{"cmd":"ping"}\n' * 2000)  # ping takes no fields: a numbering field is refused
        replies = _lines(s, 2000)
        assert len(replies) == 2000 and all(r["ok"] for r in replies)
    finally:
        s.close()
    _still_serving(d, j)


def test_garbage_requests_get_errors_not_crashes(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    bad = [
        b"not json",
        b"[1,2,3]",
        b'{"cmd":42}',
        b'{"cmd":"nope"}',
        b'{"cmd":"fault","name":"serial_drop","params":[1]}',
        b'{"cmd":"fault","name":"serial_drop","params":{"rate":[1]}}',
        b'{"cmd":"fault","name":{"x":1}}',
        b'{"cmd":"rc","up":"yes"}',
        b'{"cmd":"rc","channels":{"ch99":1500}}',
        b'{"cmd":"rc","channels":{"5":1e9}}',
        b'{"cmd":"hold","deg":NaN}',
        b'{"cmd":"push","ns":Infinity}',
        b'{"cmd":"reset","kind":["software"]}',
        b'{"cmd":"send","line":null}',
        b'{"cmd":"subscribe","streams":"all"}',
        b"\xff\xfe\x00garbage",
    ]
    s = _raw(d)
    try:
        s.sendall(b"\n".join(bad) + b"\n")
        replies = _lines(s, len(bad))
        assert [r["ok"] for r in replies] == [False] * len(bad)
        assert all("internal error" not in str(r["error"]) for r in replies), replies
    finally:
        s.close()
    assert d.state()["faults"] == {}
    _still_serving(d, j)


def test_client_vanishing_mid_request_is_forgotten(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    base = _sockets(d.proc.pid)
    for _ in range(20):
        # Half a request, then gone.
        s = _raw(d)
        s.sendall(b'{"cmd":"sta')
        s.close()
        # A request whose reply has nowhere to go (reset by peer).
        s = _raw(d)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        s.sendall(b'{"cmd":"state"}\n' * 50)
        s.close()
        # Subscribed, then gone without a word.
        s = _raw(d)
        s.sendall(b'{"cmd":"subscribe"}\n')
        s.close()
    assert _wait_sockets(d.proc.pid, base) == base, "vanished clients were not forgotten"
    _still_serving(d, j)


def test_half_closed_client_still_gets_its_replies(rig: tuple[BoardHandle, Jetson]) -> None:
    d, _ = rig
    s = _raw(d)
    try:
        s.sendall(b'{"cmd":"ping"}\n{"cmd":"state"}\n')
        s.shutdown(socket.SHUT_WR)
        replies = _lines(s, 2)
        assert replies[0]["pong"] is True and "state" in replies[1]
        assert s.recv(10) == b""  # and then the daemon closes its side
    finally:
        s.close()


def test_client_that_never_reads_replies_is_throttled_not_fatal(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    s = _raw(d)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.setblocking(False)
    sent = 0
    deadline = time.monotonic() + 3
    chunk = b'{"cmd":"state"}\n' * 100
    while time.monotonic() < deadline:
        try:
            sent += s.send(chunk)
        except BlockingIOError:
            time.sleep(0.01)  # the daemon stopped reading us: backpressure
    try:
        _still_serving(d, j)
        assert sent < len(chunk) * 10_000
    finally:
        s.close()
    _still_serving(d, j)


def _drain(sock: socket.socket, seconds: float) -> list[dict[str, Any]]:
    """Read a stalled subscriber's backlog, then live traffic for ``seconds``; close it; the messages."""
    sock.settimeout(1)
    buf = b""
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            data = sock.recv(1 << 20)
            if not data:
                break
            buf += data
    except TimeoutError:
        pass
    finally:
        sock.close()
    return [json.loads(x) for x in buf.split(b"\n")[:-1]]


def test_stalled_subscriber_drops_oldest_and_counts(rig: tuple[BoardHandle, Jetson]) -> None:
    d, j = rig
    stalled = _raw(d)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b'{"cmd":"subscribe"}\n')
    # Make plenty of stream traffic: each `send` is serial-in, an event (arming, then arm_aborted)
    # and serial-out. (Bad lines would do less: the board rate-limits its err events.)
    with ControlClient(d.control_path) as flood:
        for i in range(3000):
            flood.request("send", line="AD"[i % 2])
    _still_serving(d, j)
    msgs = _drain(stalled, 2.0)
    counts = [m["dropped"] for m in msgs if "dropped" in m]
    assert len(msgs) <= 4096 + 3000, "a stalled subscriber's queue was not bounded"
    assert counts and max(counts) > 3000, "drops were not counted in the stream"
    assert counts == sorted(counts)


def test_subscribe_with_history_replays_every_event_since_boot_then_goes_live(
    rig: tuple[BoardHandle, Jetson],
) -> None:
    """A subscriber that connects after calibration still gets ``boot`` and ``ready``, once each."""
    d, j = rig  # calibrated: boot and ready are long gone on the live stream
    with ControlClient(d.control_path, timeout=5.0) as late:
        reply = late.subscribe(["event"], history=True)
        assert reply["history"]["replayed"] >= 2 and reply["history"]["lost"] == 0
        replayed = [next(late.messages()) for _ in range(reply["history"]["replayed"])]
        names = [m["data"]["ev"] for m in replayed if m["type"] == "event"]
        assert names[0] == "boot" and "ready" in names
        assert all(m["history"] is True for m in replayed)
        j.send("X")  # unknown command: a live err event, after the history and not marked
        live = next(m for m in late.messages() if m["type"] == "event")
        assert live["data"] == {"ev": "err", "why": "unknown_cmd"} and "history" not in live
    with ControlClient(d.control_path, timeout=5.0) as plain:  # without history: live only, as before
        assert "history" not in plain.subscribe(["event"])
        with pytest.raises(ControlError, match="'history' must be true or false"):
            plain.request("subscribe", streams=["event"], history="yes")


def test_a_subscriber_too_slow_for_the_samples_still_gets_every_event(rig: tuple[BoardHandle, Jetson]) -> None:
    """Overflowing a subscriber's queue costs it telemetry/serial samples, not its events."""
    d, j = rig
    slow = _raw(d)
    slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    slow.sendall(b'{"cmd":"subscribe","history":true}\n')
    flood = _raw(d)
    flood.settimeout(120)
    try:
        # pipelined: 5000 serial samples fill the queue, then an err event, then 5000 more samples
        # that would push that event out of a queue dropping oldest-first
        flood.sendall(b'{"cmd":"send","line":"H"}\n' * 5000 + b'{"cmd":"send","line":"X"}\n')
        flood.sendall(b'{"cmd":"send","line":"H"}\n' * 5000)
        assert len(_lines(flood, 10001)) == 10001
    finally:
        flood.close()
    _still_serving(d, j)
    msgs = _drain(slow, 3.0)
    names = [m["data"]["ev"] for m in msgs if m.get("type") == "event"]
    assert max(m.get("dropped", 0) for m in msgs) > 1000, "the queue never overflowed: no test"
    assert names[:2] == ["boot", "ready"] and "jetson" in names and "err" in names, names
