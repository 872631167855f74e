"""Requests of the control socket, decoded and applied to an emulator.

One request is one JSON object on a line with a ``cmd`` key; the reply is
``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``. Every request is validated
completely before it changes anything.
"""

from __future__ import annotations

import json
from typing import Any

from esp32emu.emulator import Emulator
from esp32emu.errors import ControlError, EmuError
from esp32emu.faults import describe_faults, validate_fault

__all__ = ["COMMANDS", "handle_request", "parse_request", "STREAMS"]

#: What a subscriber can ask for.
STREAMS = ("telemetry", "event", "motor", "serial", "control")

COMMANDS = (
    "ping", "state", "profile", "faults", "fault", "clear", "rc", "hold", "stand", "release", "push",
    "reset", "send", "subscribe", "shutdown",
)  # fmt: skip


def parse_request(line: bytes) -> dict[str, Any]:
    """Decode one request line (raises ControlError with a readable reason)."""
    try:
        req = json.loads(line)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ControlError(f"not a JSON object: {exc}") from None
    except RecursionError:
        raise ControlError("not a JSON object: nested too deeply") from None
    if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
        raise ControlError('a request is a JSON object with a "cmd" string')
    if req["cmd"] not in COMMANDS:
        raise ControlError(f"unknown cmd {req['cmd']!r} (known: {', '.join(COMMANDS)})")
    return req


def _number(req: dict[str, Any], key: str) -> float:
    value = req.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ControlError(f"{req['cmd']}: {key!r} must be a number, got {value!r}")
    return float(value)


def _name(req: dict[str, Any]) -> str:
    value = req.get("name")
    if not isinstance(value, str):
        raise ControlError(f"{req['cmd']}: 'name' must be a fault name (string), got {value!r}")
    return value


def _channels(raw: Any) -> dict[int, int]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ControlError("rc: 'channels' must be an object like {\"5\": 2000}")
    out: dict[int, int] = {}
    for key, value in raw.items():
        name = str(key).lower().removeprefix("ch")
        if not (name.isascii() and name.isdigit() and len(name) <= 4):
            raise ControlError(f"rc: channel {key!r}: expected a channel number like 5 or ch5")
        if isinstance(value, bool) or not isinstance(value, int):
            raise ControlError(f"rc: ch{name}={value!r}: expected whole microseconds")
        out[int(name)] = value
    return out


def handle_request(emu: Emulator, req: dict[str, Any]) -> dict[str, Any]:
    """Apply one validated request; returns the reply (``subscribe`` is handled by the server)."""
    cmd = req["cmd"]
    try:
        if cmd == "ping":
            return {"ok": True, "pong": True}
        if cmd == "state":
            return {"ok": True, "state": emu.state()}
        if cmd == "profile":
            return {"ok": True, "profile": emu.profile.to_dict()}
        if cmd == "faults":
            return {"ok": True, "faults": describe_faults(), "active": emu.faults}
        if cmd == "fault":
            params = req.get("params") or {}
            if not isinstance(params, dict):
                raise ControlError("fault: 'params' must be an object")
            name = _name(req)
            validate_fault(name, params)  # before the call: a parameter called "name" is refused, not a clash
            full = emu.set_fault(name, **params)
            return {"ok": True, "fault": name, "params": full}
        if cmd == "clear":
            was = emu.clear_fault(_name(req))
            return {"ok": True, "fault": req.get("name"), "was_active": was}
        if cmd == "rc":
            up = req.get("up")
            if up is not None and not isinstance(up, bool):
                raise ControlError(f"rc: 'up' must be true or false, got {up!r}")
            emu.set_rc(up=up, channels=_channels(req.get("channels")))
            return {"ok": True, "up": emu.rc.up, "channels": emu.rc.channels}
        if cmd == "hold":
            emu.hold(_number(req, "deg"))
            return {"ok": True}
        if cmd == "stand":
            emu.stand()
            return {"ok": True}
        if cmd == "release":
            emu.release()
            return {"ok": True}
        if cmd == "push":
            emu.push(_number(req, "ns"))
            return {"ok": True}
        if cmd == "reset":
            kind = req.get("kind", "software")
            if kind not in ("software", "poweron", "usb"):
                raise ControlError(f"reset: kind {kind!r}: allowed software, poweron, usb")
            emu.reset(kind)
            return {"ok": True}
        if cmd == "send":
            line = req.get("line")
            if not isinstance(line, str):
                raise ControlError("send: 'line' must be a string")
            data = line.encode("latin-1", "replace")
            emu.feed(data if data.endswith(b"\n") else data + b"\n")
            return {"ok": True}
    except EmuError as exc:
        return {"ok": False, "error": str(exc)}
    raise ControlError(f"cmd {cmd!r} is not handled here")  # pragma: no cover
