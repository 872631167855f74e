"""A fault schedule laid over a scenario: faults set and cleared at fixed scenario times.

``esp32emu scenario FILE --virtual --inject 'gyro_bias:dps=3.2@500..2500' --inject 'brownout@900'``
runs FILE as written while the runner sets ``gyro_bias`` (dps 3.2) at 500 ms and clears it at
2500 ms, and browns the board out at 900 ms, in scenario ms (board uptime since the run started,
the clock a step's ``at`` is written in). The steps' own timing is untouched: the schedule runs
beside them like a heartbeat. This is how a campaign's random fault schedule is written down,
so a failing run's one-line command reproduces it exactly.

One item: ``FAULT[:KEY=VALUE,...]@START[..CLEAR]``. Faults and their parameters are those of the
fault catalogue (:mod:`esp32emu.faults`), checked here before anything runs; a momentary fault
(``brownout``, ``hangup``) takes no ``..CLEAR``; without one, another fault stays set to the end.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from esp32emu.control.actions import Request
from esp32emu.errors import ControlRefused, FaultError
from esp32emu.faults import fault_spec, validate_fault

__all__ = ["ScheduledFault", "format_schedule", "parse_injection"]

_ITEM = re.compile(
    r"^(?P<name>[a-z_]+)(?::(?P<params>[^@]*))?@(?P<start>\d+(?:\.\d+)?)(?:\.\.(?P<clear>\d+(?:\.\d+)?))?$"
)


@dataclass(frozen=True)
class ScheduledFault:
    """One fault of a schedule: set at ``start_ms`` with ``params``, cleared at ``clear_ms`` (or never)."""

    name: str
    params: tuple[tuple[str, Any], ...]
    start_ms: float
    clear_ms: float | None = None

    def __str__(self) -> str:
        """The ``--inject`` text of this fault (what :func:`parse_injection` reads back)."""
        text = self.name
        if self.params:
            text += ":" + ",".join(f"{k}={_word(v)}" for k, v in self.params)
        text += f"@{_word(self.start_ms)}"
        if self.clear_ms is not None:
            text += f"..{_word(self.clear_ms)}"
        return text

    def requests(self) -> list[tuple[float, Request]]:
        """(scenario ms, control request) pairs: the set, and the clear when there is one."""
        out: list[tuple[float, Request]] = [
            (self.start_ms, ("fault", {"name": self.name, "params": dict(self.params)}))
        ]
        if self.clear_ms is not None:
            out.append((self.clear_ms, ("clear", {"name": self.name})))
        return out


def _word(value: Any) -> str:
    """A number as its shortest text (``3.0`` -> ``3``), any other value as itself."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def parse_injection(text: str) -> ScheduledFault:
    """One ``--inject`` item (raises FaultError naming what is wrong; nothing is half-parsed)."""
    m = _ITEM.match(text.strip())
    if m is None:
        raise FaultError(f"--inject {text!r}: expected FAULT[:KEY=VALUE,...]@START_MS[..CLEAR_MS]")
    name = m["name"]
    spec = fault_spec(name)
    raw: dict[str, Any] = {}
    for word in filter(None, (m["params"] or "").split(",")):
        key, sep, value = word.partition("=")
        param = spec.param(key)
        if not sep or param is None:
            raise FaultError(f"--inject {text!r}: {name} has no parameter {key!r}")
        try:
            raw[key] = param.from_word(name, value)
        except ControlRefused as exc:  # "expected a number": said as the fault's error
            raise FaultError(f"--inject {text!r}: {exc}") from None
    validate_fault(name, raw)  # ranges and choices, as the control socket checks them
    try:
        start = float(m["start"])
        clear = float(m["clear"]) if m["clear"] is not None else None
    except ValueError:
        raise FaultError(f"--inject {text!r}: times are milliseconds, e.g. @500..2500") from None
    if clear is not None and spec.momentary:
        raise FaultError(f"--inject {text!r}: {name} is momentary: it takes no ..CLEAR time")
    if clear is not None and clear < start:
        raise FaultError(f"--inject {text!r}: cleared at {clear:g} ms before it is set at {start:g} ms")
    return ScheduledFault(name, tuple(raw.items()), start, clear)


def format_schedule(schedule: tuple[ScheduledFault, ...]) -> list[str]:
    """The ``--inject`` items of a schedule, in order."""
    return [str(f) for f in schedule]
