"""One argument of a command or a fault: its name, type, unit, range, default and help.

Every value a user hands the board from outside — a control request's field, a fault's
parameter, a ``ctl`` word, a scenario step's value — is checked by an :class:`ArgSpec` before
anything changes, so one wrong value is refused with the same message whichever way it came,
and the docs tables describe each argument from the same object that checks it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from esp32emu.errors import ControlRefused

__all__ = ["ArgKind", "ArgSpec"]

#: What an argument holds. ``custom`` is checked by the spec's own ``parse`` (a fault name, RC
#: channels, stream names: values whose allowed set lives in another catalogue).
ArgKind = Literal["number", "text", "flag", "choice", "object", "custom"]


#: The kinds that are one JSON type, taken as they come: the type and its name in a message.
_JSON_TYPES: dict[str, tuple[type, str]] = {
    "flag": (bool, "true or false"),
    "text": (str, "a string"),
    "object": (dict, "an object"),
}


@dataclass(frozen=True, slots=True)
class ArgSpec:
    """One argument.

    A field that is absent (or ``null``) takes ``default``; without a default it stays absent,
    unless ``required``, in which case the absence is refused like a wrong value.

    Attributes:
        name: the JSON field, the fault parameter's key.
        kind: what it holds (see :data:`ArgKind`).
        doc: what it means, for ``ctl --help`` and the docs tables.
        metavar: its ``ctl`` word in a usage line (``DEG``).
        lo, hi: the allowed range of a number (both or neither), unit included in messages.
        choices: the allowed words of a choice.
        default: the value an absent argument takes.
        required: absence is refused.
        parse: checks a ``custom`` value: ``parse(owner, value)`` returns it normalised or
            raises ControlRefused.
        detail: what a ``custom`` value is, for the docs tables.
    """

    name: str
    kind: ArgKind
    doc: str
    metavar: str = ""
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    choices: tuple[str, ...] = ()
    default: Any = None
    required: bool = False
    parse: Callable[[str, Any], Any] | None = None
    detail: str = ""

    def allowed(self) -> str:
        """``-90 to 90 degrees``, ``rx | tx | both``, or ``""`` for a free value."""
        if self.choices:
            return " | ".join(self.choices)
        if self.lo is not None and self.hi is not None:
            return f"{self.lo:g} to {self.hi:g}" + (f" {self.unit}" if self.unit else "")
        return ""

    def _refuse(self, owner: str, value: Any, problem: str) -> ControlRefused:
        """``imu_noise factor='5': expected a number, allowed 0 to 1000``."""
        allowed = self.allowed()
        return ControlRefused(f"{owner} {self.name}={value!r}: {problem}" + (f", allowed {allowed}" if allowed else ""))

    def check(self, owner: str, value: Any) -> Any:
        """``value`` (a JSON value, a TOML value or a Python argument) checked and normalised.

        ``owner`` (the verb or the fault) starts the message. A number must be a number:
        ``"5"`` is refused, so a typo in a client's JSON cannot pass as a different value;
        ``ctl`` turns its words into numbers itself (:meth:`from_word`) before it sends them.
        """
        kind = self.kind
        if kind == "number":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self._refuse(owner, value, "expected a number")
            try:
                x = float(value)
            except OverflowError:
                raise self._refuse(owner, value, "out of range") from None
            if self.lo is not None and self.hi is not None and not self.lo <= x <= self.hi:  # NaN included
                raise ControlRefused(f"{owner} {self.name}={x:g}: out of range, allowed {self.allowed()}")
            return x
        if kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise ControlRefused(f"{owner} {self.name}={value!r}: allowed {self.allowed()}")
            return value
        if kind in _JSON_TYPES:
            json_type, what = _JSON_TYPES[kind]
            if not isinstance(value, json_type):
                raise ControlRefused(f"{owner}: {self.name!r} must be {what}, got {value!r}")
            return value
        assert self.parse is not None, f"custom argument {self.name!r} without parse"
        return self.parse(owner, value)

    def from_word(self, owner: str, word: str) -> Any:
        """A command-line word as this argument's JSON value (the range is checked by :meth:`check`).

        A number's word becomes a float here, on the command line's side, so the socket can
        refuse strings where a number goes; other words stay strings for :meth:`check`.
        """
        if self.kind == "number":
            try:
                return float(word)
            except ValueError:
                raise self._refuse(owner, word, "expected a number") from None
        return word

    def describe(self) -> str:
        """``deg`` (``-90 to 90 degrees``, optional): for the docs tables."""
        what = {"number": "number", "flag": "bool", "text": "string", "object": "object"}
        detail = self.detail or self.allowed() or what.get(self.kind, "")
        optional = "" if self.required else ", optional"
        return f"`{self.name}` ({detail}{optional})"
