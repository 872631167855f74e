"""Requests of the control socket, decoded and applied to an emulator.

One request is one JSON object on a line with a ``cmd`` key; the reply is
``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``. Every request is validated
completely before it changes anything. The verbs, their fields and what they do are the
catalogue of :mod:`esp32emu.control.actions`; this module only decodes lines and dispatches.
"""

from __future__ import annotations

import json
from typing import Any

from esp32emu.control.actions import ACTIONS, spec_for
from esp32emu.emulator import Emulator
from esp32emu.errors import ControlRefused, EmuError
from esp32emu.streams import SUBSCRIBABLE

__all__ = ["COMMANDS", "handle_request", "parse_request", "STREAMS"]

#: What a subscriber can ask for.
STREAMS = SUBSCRIBABLE

COMMANDS = tuple(ACTIONS)


def parse_request(line: bytes) -> dict[str, Any]:
    """Decode one request line (raises ControlRefused with a readable reason)."""
    try:
        req = json.loads(line)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ControlRefused(f"not a JSON object: {exc}") from None
    except RecursionError:
        raise ControlRefused("not a JSON object: nested too deeply") from None
    if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
        raise ControlRefused('a request is a JSON object with a "cmd" string')
    spec_for(req["cmd"])  # unknown: the known verbs are listed
    return req


def handle_request(emu: Emulator, req: dict[str, Any]) -> dict[str, Any]:
    """Validate and apply one request; returns the reply (``subscribe`` is handled by the server)."""
    spec = spec_for(req["cmd"])
    try:
        return spec.run(emu, spec.validate(req))
    except EmuError as exc:
        return {"ok": False, "error": str(exc)}
