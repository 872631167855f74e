"""Hostile control-socket clients: one reply per request, a validation message for every bad one.

Never "internal error", never a reply per 64 KB chunk of an oversized request (the cost of a
deep pipeline is measured in-process, in tests/unit/test_control_input.py).
"""

from __future__ import annotations

import json
import socket
from typing import Any

import pytest

from esp32emu.control.server import MAX_REQUEST
from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory

pytestmark = pytest.mark.e2e
NL = b"\n"


def _connect(d: BoardHandle) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(30)
    s.connect(d.control_path)
    return s


def _replies(s: socket.socket, n: int) -> list[dict[str, Any]]:
    buf = b""
    while buf.count(b"\n") < n:
        chunk = s.recv(1 << 20)
        assert chunk, f"connection closed after {buf.count(NL)} of {n} replies"
        buf += chunk
    lines = buf.split(b"\n")
    assert lines[n:] == [b""], f"more replies than requests: {lines[n:][:3]}"
    return [json.loads(line) for line in lines[:n]]


def test_a_10_mb_request_gets_exactly_one_reply(start_board: BoardFactory) -> None:
    d = start_board()
    try:
        with _connect(d) as s:
            s.sendall(b'{"cmd":"ping","pad":"' + b"x" * (10 << 20) + b'"}\n{"cmd":"ping"}\n')
            too_long, pong = _replies(s, 2)
        assert too_long["ok"] is False and "request too long" in too_long["error"]
        assert str(MAX_REQUEST) in too_long["error"]
        assert pong == {"ok": True, "pong": True}
    finally:
        assert d.stop() == 0


BAD = [
    ({"cmd": "fault", "name": "serial_drop", "params": {"name": 1}}, "no parameter 'name'"),
    ({"cmd": "fault", "name": 7}, "'name' must be"),
    ({"cmd": "clear", "name": None}, "'name' must be"),
    ({"cmd": "rc", "channels": {"²": 1500}}, "channel"),
    ({"cmd": "rc", "channels": {"5" * 5000: 1500}}, "channel"),
    ({"cmd": "rc", "channels": {"ch٣": 1500}}, "channel"),
]


def test_bad_requests_get_validation_messages_never_internal_errors(start_board: BoardFactory) -> None:
    d = start_board()
    try:
        with _connect(d) as s:
            lines = [json.dumps(req).encode() for req, _ in BAD] + [b"[" * 200_000 + b"]" * 200_000]
            s.sendall(b"\n".join(lines) + b"\n")
            replies = _replies(s, len(lines))
        for (req, expected), reply in zip(BAD, replies, strict=False):
            assert reply["ok"] is False, (req, reply)
            assert expected in reply["error"] and "internal error" not in reply["error"], (req, reply)
        assert replies[-1]["ok"] is False and "internal error" not in replies[-1]["error"]
        assert d.state()["faults"] == {}
        assert d.request("ping")["pong"] is True
    finally:
        assert d.stop() == 0
