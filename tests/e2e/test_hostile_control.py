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
    ({"cmd": "clear", "name": None}, "clear: 'name' is missing"),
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


#: Fields the verb does not take: each was ignored, and the request did something else.
MISPLACED = [
    ({"cmd": "fault", "name": "imu_noise", "factor": 50}, ["'factor'", '"params"', "fault takes name, params"]),
    (
        {"cmd": "rc", "up": True, "chanels": {"5": 2000}},
        ["'chanels'", "did you mean 'channels'?", "rc takes up, channels"],
    ),
    ({"cmd": "reset", "knd": "poweron"}, ["'knd'", "did you mean 'kind'?", "reset takes kind"]),
    ({"cmd": "hold", "deg": 5, "id": 1}, ["'id'", "hold takes deg"]),
    ({"cmd": "shutdown", "now": True}, ["'now'", "shutdown takes no fields"]),
]


def test_a_field_the_verb_does_not_take_is_refused_and_changes_nothing(start_board: BoardFactory) -> None:
    d = start_board()
    try:
        before = d.state()
        with _connect(d) as s:
            s.sendall(b"".join(json.dumps(req).encode() + NL for req, _ in MISPLACED))
            replies = _replies(s, len(MISPLACED))
        for (req, expected), reply in zip(MISPLACED, replies, strict=True):
            assert reply["ok"] is False, (req, reply)
            for part in expected:
                assert part in reply["error"], (req, reply)
        after = d.state()
        assert after["faults"] == {} and after["rc_up"] == before["rc_up"] is False
        assert after["boots"] == before["boots"] and after["robot"]["held"] == before["robot"]["held"]
        assert d.request("ping")["pong"] is True  # the shutdown with a stray field did not stop it
    finally:
        assert d.stop() == 0


def test_a_last_request_without_its_newline_is_answered_at_eof(start_board: BoardFactory) -> None:
    """``printf '{"cmd":"ping"}' | socat - UNIX-CONNECT:...``: the client shuts its side after
    the bytes; the request is answered, not dropped in silence."""
    d = start_board()
    s = _connect(d)
    try:
        s.sendall(b'{"cmd":"state"}\n{"cmd":"ping"}')
        s.shutdown(socket.SHUT_WR)
        first, second = _replies(s, 2)
        assert first["ok"] and "st" in first["state"]
        assert second["ok"] and "state" not in second
        assert s.recv(100) == b""  # then the daemon closes the connection
    finally:
        s.close()
