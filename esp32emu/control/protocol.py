"""Requests of the control socket, decoded and applied to an emulator.

One request is one JSON object on a line with a ``cmd`` key; the reply is
``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``. Every request is validated
completely before it changes anything. The verbs, their fields and what they do are the
board's commands (:mod:`esp32emu.commands`, applied through :meth:`Emulator.apply
<esp32emu.emulator.Emulator.apply>`) and the server's own (:mod:`esp32emu.control.actions`);
this module only decodes lines and dispatches.
"""

from __future__ import annotations

import json
from typing import Any

from esp32emu.control.actions import ACTIONS, spec_for
from esp32emu.emulator import Emulator
from esp32emu.errors import ControlRefused, EmuError
from esp32emu.streams import SUBSCRIBABLE

__all__ = ["COMMANDS", "MAX_INT_DIGITS", "handle_request", "parse_request", "STREAMS"]

#: What a subscriber can ask for.
STREAMS = SUBSCRIBABLE

COMMANDS = tuple(ACTIONS)

#: Most digits a whole number in a request may have. No field needs more than a few (channels
#: are 4-digit microseconds); the bound also keeps every integer convertible to a float.
MAX_INT_DIGITS = 64


class _NumberTooLong(Exception):
    def __init__(self, digits: int) -> None:
        super().__init__(digits)
        self.digits = digits


def _parse_int(text: str) -> int:
    """``json``'s integer conversion, refusing a number too long before converting it.

    Without it a 5000-digit number fails inside ``int()`` with Python's advice to call
    ``sys.set_int_max_str_digits()``, meaningless to a client (and on interpreters without
    that limit the conversion is quadratic in the length).
    """
    digits = len(text) - text.startswith("-")
    if digits > MAX_INT_DIGITS:
        raise _NumberTooLong(digits)
    return int(text)


def parse_request(line: bytes) -> dict[str, Any]:
    """Decode one request line (raises ControlRefused with a readable reason)."""
    try:
        req = json.loads(line, parse_int=_parse_int)
    except _NumberTooLong as exc:
        raise ControlRefused(f"number too long: {exc.digits} digits, allowed at most {MAX_INT_DIGITS}") from None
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
    cmd = req["cmd"]
    if spec_for(cmd).apply is None:
        raise ControlRefused(f"cmd {cmd!r} is not handled here")
    try:
        return {"ok": True, **emu.apply(cmd, req)}
    except EmuError as exc:
        return {"ok": False, "error": str(exc)}
