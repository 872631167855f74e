"""What an ``expect`` step waits for: an event, a telemetry condition, or a motor frame.

A condition is a TOML table. ``{ event = "armed", src = "jetson" }`` matches an event by name
and fields; ``{ telemetry = { st = "ARMED", v = { gt = 0.2 } } }`` matches one telemetry
line; ``{ motor = { l = 0, r = 0 } }`` one motor frame. A field value is either a literal
(equality) or a table of comparisons, all of which must hold: ``eq``, ``ne``, ``lt``, ``le``,
``gt``, ``ge``, ``abs_lt``, ``abs_gt``, ``in`` (a list).
"""

from __future__ import annotations

import difflib
import math
import operator
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from esp32emu.fields import MOTOR_FRAME_KEYS, TELEMETRY_KEYS
from esp32emu.firmware.dialect import EVENT_FIELDS
from esp32emu.streams import Stream

__all__ = ["KINDS", "MOTOR_FIELDS", "OPS", "Condition", "did_you_mean", "parse_condition"]

#: Fields of a motor frame an expectation can test (``cut`` marks the extra frame of a cut).
MOTOR_FIELDS = MOTOR_FRAME_KEYS
#: Long names people write for the short telemetry keys, for the did-you-mean hint.
_TELEMETRY_HINTS = {
    "pitch": "p", "roll": "r", "yaw": "gz", "yaw_rate": "gz", "gyro_z": "gz", "speed": "v", "velocity": "v",
    "state": "st", "estop": "es", "battery": "bat", "calibrated": "cal", "jetson": "jet", "left": "ml",
    "right": "mr", "motor_left": "ml", "motor_right": "mr", "steer": "str", "time": "t",
}  # fmt: skip

KINDS = (Stream.EVENT, Stream.TELEMETRY, Stream.MOTOR)

OPS: dict[str, Callable[[Any, Any], bool]] = {
    "eq": operator.eq,
    "ne": operator.ne,
    "lt": operator.lt,
    "le": operator.le,
    "gt": operator.gt,
    "ge": operator.ge,
    "abs_lt": lambda a, b: abs(a) < b,
    "abs_gt": lambda a, b: abs(a) > b,
    "in": lambda a, b: a in b,
}
_SYMBOL = {
    "eq": "==",
    "ne": "!=",
    "lt": "<",
    "le": "<=",
    "gt": ">",
    "ge": ">=",
    "abs_lt": "|x| <",
    "abs_gt": "|x| >",
    "in": "in",
}


@dataclass(frozen=True)
class Test:
    """One field test: ``field OP value``."""

    field: str
    op: str
    value: Any

    def __call__(self, data: dict[str, Any]) -> bool:
        if self.field not in data:
            return False
        got = data[self.field]
        try:
            return bool(OPS[self.op](got, self.value))
        except TypeError:  # e.g. None < 5 (a NaN pitch is sent as null)
            return False

    def describe(self) -> str:
        if self.op == "eq":
            return f"{self.field}={self.value}"
        if self.op.startswith("abs_"):
            return f"|{self.field}| {_SYMBOL[self.op][-1]} {self.value}"
        return f"{self.field} {_SYMBOL[self.op]} {self.value}"


@dataclass(frozen=True)
class Condition:
    """A matcher for one stream item.

    Attributes:
        kind: ``event``, ``telemetry`` or ``motor``.
        name: the event name (``event`` conditions only).
        tests: field tests that must all hold.
    """

    kind: str
    name: str
    tests: tuple[Test, ...]

    def match(self, data: dict[str, Any]) -> bool:
        if self.kind == Stream.EVENT and data.get("ev") != self.name:
            return False
        return all(t(data) for t in self.tests)

    def describe(self) -> str:
        fields = " ".join(t.describe() for t in self.tests)
        head = f"event {self.name}" if self.kind == Stream.EVENT else self.kind
        return f"{head} {fields}".rstrip()


def did_you_mean(word: str, known: Iterable[str], hints: dict[str, str] | None = None) -> str:
    """`` (did you mean 'ready'?)`` for a near miss, else an empty string."""
    known = list(known)
    guess = (hints or {}).get(word.lower())
    if guess is None:
        close = difflib.get_close_matches(word, known, n=1, cutoff=0.6)
        guess = close[0] if close else None
    return f" (did you mean {guess!r}?)" if guess else ""


def _check_fields(table: dict[str, Any], known: Iterable[str], where: str, hints: dict[str, str] | None = None) -> None:
    known = tuple(known)
    for key in table:
        if key not in known:
            hint = did_you_mean(key, known, hints)
            raise ValueError(f"{where}.{key}: unknown field {key!r}{hint} (fields: {', '.join(known)})")


def _tests(table: dict[str, Any], where: str) -> tuple[Test, ...]:
    out: list[Test] = []
    for key, spec in table.items():
        if isinstance(spec, float) and not math.isfinite(spec):
            raise ValueError(f"{where}.{key}: {spec!r} can never be matched; give a finite number")
        if isinstance(spec, dict):
            if not spec:
                raise ValueError(f"{where}.{key}: empty comparison table")
            for op, value in spec.items():
                if op not in OPS:
                    raise ValueError(f"{where}.{key}: unknown comparison {op!r} (allowed: {', '.join(OPS)})")
                if op == "in" and not isinstance(value, list):
                    raise ValueError(f"{where}.{key}.in: expected a list")
                if op not in ("eq", "ne", "in") and (isinstance(value, bool) or not isinstance(value, (int, float))):
                    raise ValueError(f"{where}.{key}.{op}: expected a number, got {value!r}")
                if isinstance(value, float) and not math.isfinite(value):
                    raise ValueError(f"{where}.{key}.{op}: expected a finite number, got {value!r}")
                out.append(Test(key, op, value))
        elif isinstance(spec, list):
            raise ValueError(f"{where}.{key}: a list is ambiguous; write {{ in = [...] }}")
        else:
            out.append(Test(key, "eq", spec))
    return tuple(out)


def parse_condition(value: Any) -> Condition:
    """Validate an ``expect`` table (raises ValueError naming the offending key)."""
    if not isinstance(value, dict):
        raise ValueError(
            'expected a table: { event = "armed" }, { telemetry = { st = "ARMED" } } or { motor = { l = 0 } }'
        )
    kinds = [k for k in KINDS if k in value]
    if len(kinds) != 1:
        raise ValueError(f"name exactly one of {', '.join(KINDS)} (got {', '.join(value) or 'nothing'})")
    kind = kinds[0]
    if kind == Stream.EVENT:
        name = value["event"]
        if not isinstance(name, str) or not name:
            raise ValueError(f'event: expected an event name like "armed", got {name!r}')
        if name not in EVENT_FIELDS:
            hint = did_you_mean(name, EVENT_FIELDS)
            raise ValueError(f"event: unknown event {name!r}{hint} (events: {', '.join(EVENT_FIELDS)})")
        rest = {k: v for k, v in value.items() if k != Stream.EVENT}
        _check_fields(rest, (f for f in EVENT_FIELDS[name] if f != "ev"), f"event {name}")
        return Condition("event", name, _tests(rest, "event"))
    if len(value) != 1:
        extra = ", ".join(k for k in value if k != kind)
        raise ValueError(f"{kind}: put the fields inside the {kind} table (stray keys: {extra})")
    table = value[kind]
    if not isinstance(table, dict) or not table:
        example = "st" if kind == Stream.TELEMETRY else "l"
        raise ValueError(f"{kind}: expected a table of fields, e.g. {kind} = {{ {example} = 0 }}")
    if kind == Stream.TELEMETRY:
        _check_fields(table, TELEMETRY_KEYS, kind, _TELEMETRY_HINTS)
    else:
        _check_fields(table, MOTOR_FIELDS, kind, {"left": "l", "right": "r"})
    return Condition(kind, "", _tests(table, kind))
