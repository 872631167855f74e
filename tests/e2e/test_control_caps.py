"""The control socket caps its connections and the request bytes it holds, and says so.

A crowd of clients each sending most of a 1 MiB request without its newline once took the
daemon to 339 MB (300 connections): every connection could hold an unfinished request of up
to 1 MiB, and nothing bounded the number of connections. Now the connection past ``max_clients`` gets one JSON error
line and is closed, the bytes held across connections stay under ``max_buffered_bytes`` (the
connection holding the most is told and closed), and the board and every other client keep
being served. Real sockets, a real daemon.
"""

from __future__ import annotations

import contextlib
import json
import socket
from typing import Any

import pytest

from esp32emu.control.server import MAX_BUFFERED, MAX_CLIENTS, MAX_REQUEST
from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory

pytestmark = pytest.mark.e2e

#: Most of a request the largest a line may be, without its newline: held until the rest comes.
#: (Once finished it is answered as any request with a stray field: refused, naming ``pad``.)
UNFINISHED = b'{"cmd":"ping","pad":"' + b"x" * (MAX_REQUEST - 100)
ANSWERED = {"ok": False, "error": "ping: unknown field 'pad'; ping takes no fields"}


def _connect(d: BoardHandle) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(30)
    s.connect(d.control_path)
    return s


def _line(s: socket.socket) -> tuple[dict[str, Any] | None, bool]:
    """The next reply line (None if there is none), and whether the daemon closed afterwards."""
    buf = b""
    while b"\n" not in buf:
        try:
            chunk = s.recv(65536)
        except ConnectionResetError:  # closed with our unread request still in its buffer
            chunk = b""
        if not chunk:
            return (json.loads(buf) if buf.strip() else None), True
        buf += chunk
    return json.loads(buf.split(b"\n", 1)[0]), False


def _closed(s: socket.socket) -> bool:
    try:
        return s.recv(65536) == b""
    except ConnectionResetError:
        return True


def _ping(s: socket.socket) -> dict[str, Any] | None:
    s.sendall(b'{"cmd":"ping"}\n')
    return _line(s)[0]


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def test_the_connection_past_the_cap_gets_an_error_line_and_is_closed(start_board: BoardFactory) -> None:
    d = start_board(watch=False)
    figures = d.state()["control"]
    assert figures["max_clients"] == MAX_CLIENTS
    socks = [_connect(d) for _ in range(MAX_CLIENTS - figures["clients"])]  # the handle holds the rest
    try:
        assert all(_ping(s) == {"ok": True, "pong": True} for s in socks), "every connection up to the cap is served"
        with _connect(d) as extra:
            reply, closed = _line(extra)
            assert reply is not None and reply["ok"] is False, reply
            assert reply["error"].startswith(f"too many control connections: {MAX_CLIENTS} are open"), reply
            assert closed or _closed(extra)
        figures = d.state()["control"]
        assert figures["clients"] == MAX_CLIENTS and figures["refused_connections"] == 1, figures
        socks.pop().close()  # one leaves: the next comer is served again
        with _connect(d) as again:
            assert _ping(again) == {"ok": True, "pong": True}
        assert all(_ping(s) == {"ok": True, "pong": True} for s in socks), "the others were never disturbed"
    finally:
        for s in socks:
            s.close()


def test_unfinished_requests_are_held_up_to_the_cap_and_the_board_keeps_serving(start_board: BoardFactory) -> None:
    d = start_board(watch=False)
    assert d.proc is not None
    rss0 = _rss_kib(d.proc.pid)
    figures = d.state()["control"]
    assert figures["max_buffered_bytes"] == MAX_BUFFERED
    socks, peak = [], 0
    try:
        with d.serial() as ser:
            crowd = MAX_BUFFERED // len(UNFINISHED) + 8  # 8 more than the cap holds
            assert figures["clients"] + crowd <= MAX_CLIENTS
            for _ in range(crowd):
                s = _connect(d)
                socks.append(s)
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    s.sendall(UNFINISHED)  # may be closed mid-send: it was the one holding the most
                figures = d.state()["control"]
                peak = max(peak, figures["buffered_bytes"])
                assert figures["buffered_bytes"] <= MAX_BUFFERED, figures
            rss1 = _rss_kib(d.proc.pid)
            refused, served = 0, 0
            for s in socks:
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    s.sendall(b'"}\n')  # finish the request: a held one is answered now
                reply, _ = _line(s)
                assert reply is not None, "every connection gets an answer: its own, or why it was closed"
                if reply == ANSWERED:
                    served += 1
                else:
                    assert reply["ok"] is False and reply["error"].startswith("control socket full"), reply
                    assert _closed(s)
                    refused += 1
            held = MAX_BUFFERED // len(UNFINISHED)
            assert served == held and refused == len(socks) - held, (served, refused)
            assert d.state()["control"]["closed_over_buffer"] == refused
            assert peak > MAX_BUFFERED - len(UNFINISHED), "the cap was reached, not just approached"
            # the board kept its pace for a real client meanwhile, and still answers
            ser.reset_input_buffer()
            assert b'"st"' in ser.readline() + ser.readline()
            assert d.request("ping") == {"ok": True, "pong": True}
        assert rss1 - rss0 < 2 * MAX_BUFFERED // 1024, f"RSS grew {(rss1 - rss0) // 1024} MiB"
    finally:
        for s in socks:
            s.close()
