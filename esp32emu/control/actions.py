"""The control actions catalogue: every verb of the control socket, defined once.

An :class:`ActionSpec` names a verb, its typed parameters (ranges, choices, help) and how it is
applied to an :class:`~esp32emu.emulator.Emulator`. Everything that acts on a board goes
through it: the control socket validates and dispatches with :meth:`ActionSpec.validate` and
:meth:`ActionSpec.run`, ``esp32emu ctl`` turns its words into a request with
:func:`ctl_request` and prints :func:`ctl_help`, a scenario step becomes requests with
:meth:`ActionSpec.step_requests`, and the TUI and the pytest handle build checked requests
with :func:`build_request`. Adding a verb is one entry in :data:`ACTIONS` (plus a test); the
docs table (``python -m esp32emu.docgen``) and ``ctl --help`` follow from it.

Validation is complete before anything changes, and every message names the verb, the field,
the value and what is allowed.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from esp32emu.errors import ControlRefused, did_you_mean
from esp32emu.faults import FAULTS, describe_faults, fault_spec, validate_fault
from esp32emu.firmware.banner import ResetKind
from esp32emu.firmware.crsf import RC_CHANNELS, RC_MAX_US, RC_MIN_US
from esp32emu.rc_link import RcLink
from esp32emu.streams import SUBSCRIBABLE

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator

__all__ = [
    "ACTIONS", "HOLD_LIMIT_DEG", "PUSH_LIMIT_NS", "RESET_KINDS", "ActionSpec", "Arg", "Fields", "Request",
    "build_request", "check_channel", "ctl_help", "ctl_request", "ctl_verbs", "scenario_verbs", "spec_for",
]  # fmt: skip

#: The kinds of board reset, in the order the docs list them.
#: The resets the control socket can ask for (a brownout is a fault: `fault brownout`).
RESET_KINDS: tuple[ResetKind, ...] = ("software", "poweron", "usb")
#: The largest impulse ``push`` applies, N·s either way.
PUSH_LIMIT_NS = 1000.0
#: The steepest pitch ``hold`` holds the robot at, degrees either way.
HOLD_LIMIT_DEG = 90.0

Fields = dict[str, Any]
#: A control request: ``(cmd, fields)`` as sent by :class:`~esp32emu.control.client.ControlClient`.
Request = tuple[str, Fields]
ArgKind = Literal["number", "text", "flag", "choice", "fault", "object", "channels", "streams"]


def check_channel(number: int, us: int) -> None:
    """Raise ControlRefused naming the allowed range unless ``ch<number>=<us>`` is a valid channel value."""
    try:
        RcLink.check_channel(number, us)
    except ValueError as exc:
        raise ControlRefused(str(exc)) from None


def _channels(verb: str, raw: Any) -> dict[int, int]:
    if not isinstance(raw, dict):
        raise ControlRefused(f"{verb}: 'channels' must be an object like {{\"5\": 2000}}")
    out: dict[int, int] = {}
    for key, value in raw.items():
        name = str(key).lower().removeprefix("ch")
        if not (name.isascii() and name.isdigit() and len(name) <= 4):
            raise ControlRefused(f"{verb}: channel {key!r}: expected a channel number like 5 or ch5")
        if isinstance(value, bool) or not isinstance(value, int):
            raise ControlRefused(f"{verb}: ch{name}={value!r}: expected whole microseconds")
        out[int(name)] = value
    for number, us in out.items():  # every channel is checked before any is set
        check_channel(number, us)
    return out


@dataclass(frozen=True, slots=True)
class Arg:
    """One field of a request: its JSON name, type, allowed values and help.

    A field that is absent (or ``null``) takes ``default``; without a default it stays absent,
    unless ``required``, in which case the absence is refused like a wrong value.
    """

    name: str
    kind: ArgKind
    help: str
    metavar: str = ""
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    choices: tuple[str, ...] = ()
    default: Any = None
    required: bool = False

    def allowed(self) -> str:
        """``-90 to 90 degrees``, ``software, poweron, usb``, or ``""`` for a free value."""
        if self.choices:
            return ", ".join(self.choices)
        if self.lo is not None and self.hi is not None:
            return f"{self.lo:g} to {self.hi:g}" + (f" {self.unit}" if self.unit else "")
        return ""

    def check(self, verb: str, value: Any) -> Any:
        """``value`` (a JSON value) checked and normalised; ControlRefused says what was wrong."""
        kind = self.kind
        if kind == "number":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ControlRefused(f"{verb}: {self.name!r} must be a number, got {value!r}")
            x = float(value)
            if self.lo is not None and self.hi is not None and not self.lo <= x <= self.hi:  # NaN included
                raise ControlRefused(f"{verb} {self.name}={x:g}: out of range, allowed {self.allowed()}")
            return x
        if kind == "flag":
            if not isinstance(value, bool):
                raise ControlRefused(f"{verb}: {self.name!r} must be true or false, got {value!r}")
            return value
        if kind == "text":
            if not isinstance(value, str):
                raise ControlRefused(f"{verb}: {self.name!r} must be a string, got {value!r}")
            return value
        if kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise ControlRefused(f"{verb}: {self.name} {value!r}: allowed {self.allowed()}")
            return value
        if kind == "fault":
            if not isinstance(value, str):
                raise ControlRefused(f"{verb}: {self.name!r} must be a fault name (string), got {value!r}")
            fault_spec(value)  # unknown: FaultError with a suggestion
            return value
        if kind == "object":
            if not isinstance(value, dict):
                raise ControlRefused(f"{verb}: {self.name!r} must be an object")
            return value
        if kind == "channels":
            return _channels(verb, value)
        # streams
        if not isinstance(value, list):
            raise ControlRefused(f"{verb}: {self.name!r} must be a list drawn from {', '.join(SUBSCRIBABLE)}")
        for s in value:  # the bad one is named: "must be drawn from" alone leaves the reader to spot it
            if s not in SUBSCRIBABLE:
                hint = did_you_mean(s, [str(x) for x in SUBSCRIBABLE]) if isinstance(s, str) else ""
                raise ControlRefused(f"{verb}: unknown stream {s!r}{hint}; streams: {', '.join(SUBSCRIBABLE)}")
        return list(value)

    def from_word(self, verb: str, word: str) -> Any:
        """A command-line word as this field's JSON value (the range is checked by :meth:`check`)."""
        if self.kind == "number":
            try:
                return float(word)
            except ValueError:
                raise ControlRefused(f"{verb}: expected a number, got {word!r}") from None
        return word

    def describe(self) -> str:
        """``deg`` (number, -90 to 90 degrees): for the docs table."""
        what = {"number": "number", "flag": "bool", "text": "string", "object": "object", "fault": "fault name"}
        detail = self.allowed() or what.get(self.kind, "")
        if self.kind == "channels":
            detail = f'`{{"5": 2000}}`: ch1 to ch{RC_CHANNELS}, {RC_MIN_US} to {RC_MAX_US} µs'
        elif self.kind == "streams":
            detail = "list of " + ", ".join(SUBSCRIBABLE)
        optional = "" if self.required else ", optional"
        return f"`{self.name}` ({detail}{optional})"


Apply = Callable[["Emulator", Fields], Fields]
Words = Callable[["ActionSpec", list[str]], Fields]
StepRequests = Callable[["ActionSpec", Any, Mapping[str, Any]], list[Fields]]


@dataclass(frozen=True, slots=True)
class ActionSpec:
    """One verb of the control plane.

    Attributes:
        name: the ``cmd`` of the request, the ``ctl`` word and the scenario step key.
        help: what it does, one line (``ctl --help``, the docs table).
        args: the request's fields, in the order ``ctl`` takes them as words.
        apply: does it to an emulator and returns the reply's fields; None for the verbs the
            control server itself handles (``subscribe``, ``shutdown``).
        reply: the reply's fields besides ``ok``, for the docs table.
        usage: the ``ctl`` words after the verb, when not simply the args' metavars.
        words: turns ``ctl`` words into fields, when not one word per arg.
        step: turns a scenario step's value into requests' fields; None (with ``scenario``
            False) for a verb that is not a scenario action.
        scenario: whether a scenario step can use it.
        ctl: whether ``esp32emu ctl`` offers it (``subscribe`` is ``ctl watch``).
        check: a check across fields, after each field's own.
        more_help: further ``ctl --help`` lines (usage, help).
    """

    name: str
    help: str
    args: tuple[Arg, ...] = ()
    apply: Apply | None = None
    reply: str = ""
    usage: str | None = None
    words: Words | None = None
    step: StepRequests | None = None
    scenario: bool = True
    ctl: bool = True
    check: Callable[[Fields], None] | None = None
    more_help: tuple[tuple[str, str], ...] = ()

    def arg(self, name: str) -> Arg:
        return next(a for a in self.args if a.name == name)

    # ------------------------------------------------------------------ validation
    def validate(self, req: Mapping[str, Any]) -> Fields:
        """The request's fields checked and normalised (raises ControlRefused).

        A field the verb does not take is refused, not ignored: a misspelt or misplaced field
        (``"knd"``, ``"chanels"``, a fault's ``"factor"`` outside ``"params"``) would otherwise
        leave its default in force and the request would quietly do something else.
        """
        self._refuse_unknown(req)
        out: Fields = {}
        for a in self.args:
            value = req.get(a.name)
            if value is None and not a.required:
                if a.default is not None:
                    out[a.name] = copy.copy(a.default)  # a fresh {} or [] per request
                continue
            out[a.name] = a.check(self.name, value)
        if self.check is not None:
            self.check(out)
        return out

    def _refuse_unknown(self, req: Mapping[str, Any]) -> None:
        """ControlRefused naming the first field (besides ``cmd``) that this verb does not take."""
        names = [a.name for a in self.args]
        for key in req:
            if key == "cmd" or key in names:
                continue
            takes = f"{self.name} takes {', '.join(names)}" if names else f"{self.name} takes no fields"
            hint = did_you_mean(str(key), names)
            if not hint and self.name == "fault":  # a fault's parameter given beside "params"
                hint = _fault_param_hint(req, str(key))
            raise ControlRefused(f"{self.name}: unknown field {key!r}{hint}; {takes}")

    def run(self, emu: Emulator, fields: Fields) -> Fields:
        """Apply validated fields; returns the reply (``ok`` included). EmuError if the board refuses."""
        if self.apply is None:
            raise ControlRefused(f"cmd {self.name!r} is not handled here")
        return {"ok": True, **self.apply(emu, fields)}

    # ------------------------------------------------------------------ ctl
    def cli_usage(self) -> str:
        """``hold DEG``, ``reset [software|poweron|usb]``: the ``ctl`` form of the verb."""
        if self.usage is not None:
            return f"{self.name} {self.usage}".rstrip()
        parts = [a.metavar if a.required else f"[{a.metavar}]" for a in self.args]
        return " ".join([self.name, *parts])

    def usage_error(self) -> ControlRefused:
        return ControlRefused(f"usage: esp32emu ctl {self.cli_usage()}")

    def from_words(self, words: list[str]) -> Fields:
        """``ctl`` words as request fields (checked where the words alone can be: numbers)."""
        if self.words is not None:
            return self.words(self, words)
        required = sum(1 for a in self.args if a.required)
        if not required <= len(words) <= len(self.args):
            raise self.usage_error()
        return {a.name: a.from_word(self.name, w) for a, w in zip(self.args, words, strict=False)}

    # ------------------------------------------------------------------ scenarios
    def step_requests(self, value: Any, step: Mapping[str, Any]) -> list[Fields]:
        """A scenario step ``<verb> = value`` as checked request fields (ValueError says what is wrong).

        The default reading: a verb without fields takes ``true``; a verb with fields takes the
        value of its first one (``hold = 5``, ``reset = "usb"``).
        """
        try:
            if self.step is not None:
                return self.step(self, value, step)
            if not self.args:
                if value is not True:
                    raise ValueError(f"write {self.name} = true")
                return [{}]
            return [self.validate({self.args[0].name: value})]
        except ControlRefused as exc:
            prefix = f"{self.name}: "
            text = str(exc)
            raise ValueError(text.removeprefix(prefix)) from None


# ---------------------------------------------------------------------- verb specifics
def _fault_words(spec: ActionSpec, words: list[str]) -> Fields:
    """``fault NAME key=value ...``: number parameters' words become numbers here.

    The socket refuses a string where a number goes (``{"volts": "4"}``), so the command line
    converts its words itself; an unknown fault or parameter is left for the daemon to name.
    """
    if not words:
        raise spec.usage_error()
    name = words[0]
    params: dict[str, Any] = dict(_kv(words[1:], f"fault {name}"))
    known = FAULTS.get(name)
    if known is not None:
        for key, word in params.items():
            param = known.param(key)
            if param is not None:
                params[key] = param.from_word(name, word)
    return {"name": name, "params": params}


def _fault_param_hint(req: Mapping[str, Any], key: str) -> str:
    """``" (a parameter of imu_noise: put it in "params")"`` when ``key`` is one of the fault's."""
    name = req.get("name")
    known = FAULTS.get(name) if isinstance(name, str) else None
    if known is None or known.param(key) is None:
        return ""
    return f' (a parameter of {name}: put it in "params", e.g. "params": {{"{key}": ...}})'


def _kv(items: Sequence[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ControlRefused(f"{what}: expected key=value, got {item!r}")
        out[key] = value
    return out


def _fault_check(fields: Fields) -> None:
    validate_fault(fields["name"], fields["params"])  # a parameter called "name" is refused, not a clash


def _fault_step(spec: ActionSpec, value: Any, step: Mapping[str, Any]) -> list[Fields]:
    if not isinstance(value, str) or not value:
        raise ValueError(f"expected a non-empty string, got {value!r}")
    fault_spec(value)
    params = step.get("params", {})
    if not isinstance(params, dict):
        raise ValueError('params: expected a table, e.g. params = { direction = "rx", rate = 1.0 }')
    try:
        full = validate_fault(value, params)
    except ControlRefused as exc:
        raise ValueError(f"params: {exc}") from None
    return [{"name": value, "params": full}]


def _rc_words(spec: ActionSpec, words: list[str]) -> Fields:
    if not words:
        raise spec.usage_error()
    fields: Fields = {}
    rest = list(words)
    if rest[0] in ("up", "down"):
        fields["up"] = rest.pop(0) == "up"
    channels: dict[str, int] = {}
    for key, value in _kv(rest, "rc").items():
        try:
            channels[key] = int(value)
        except ValueError:
            raise ControlRefused(f"rc {key}={value!r}: expected whole microseconds") from None
    if channels:
        fields["channels"] = channels
    return fields


def _rc_step(spec: ActionSpec, value: Any, step: Mapping[str, Any]) -> list[Fields]:
    if not isinstance(value, dict) or not value:
        raise ValueError("expected a table like { up = true, ch5 = 2000 }")
    channels = {k: v for k, v in value.items() if k != "up"}
    for key in channels:
        if not str(key).lower().removeprefix("ch").isdigit():
            hint = did_you_mean(str(key), ["up"])
            raise ValueError(f"unknown key {key!r}{hint} (up, ch1..ch{RC_CHANNELS})")
    return [spec.validate({"up": value.get("up"), "channels": channels})]


def _send_words(spec: ActionSpec, words: list[str]) -> Fields:
    if not words:
        raise spec.usage_error()
    return {"line": " ".join(words)}


def _send_step(spec: ActionSpec, value: Any, step: Mapping[str, Any]) -> list[Fields]:
    lines = [value] if isinstance(value, str) else value
    if not isinstance(lines, list) or not lines or not all(isinstance(x, str) for x in lines):
        raise ValueError('expected a line or a list of lines, e.g. send = "C200,0"')
    if any("\n" in x or "\r" in x for x in lines):
        raise ValueError("give lines without '\\n' or '\\r' (a list sends several)")
    return [{"line": line} for line in lines]


def _send_check(fields: Fields) -> None:
    """One request sends one line: a ``\\n`` or ``\\r`` inside would end it and start another.

    The firmware ends a command at either byte, so ``"H\\nA"`` would be two commands (it armed
    the board) from a request that reads as one; scenarios refuse it the same way.
    """
    if "\n" in fields["line"] or "\r" in fields["line"]:
        raise ControlRefused(
            f"send: 'line' must be one line, without \\n or \\r, got {fields['line']!r} (one request per line)"
        )


def _send(emu: Emulator, f: Fields) -> Fields:
    """Feed the line's UTF-8 bytes and its newline, as a terminal sends what is typed.

    UTF-8 because that is what ``ctl send €`` on a command line and the same text typed into the
    pty produce, so the board answers both alike (``err non_ascii``).
    """
    emu.feed(f["line"].encode("utf-8", "surrogatepass") + b"\n")
    return {}


def _set_fault(emu: Emulator, f: Fields) -> Fields:
    return {"fault": f["name"], "params": emu.set_fault(f["name"], **f["params"])}


def _set_rc(emu: Emulator, f: Fields) -> Fields:
    emu.set_rc(up=f.get("up"), channels=f.get("channels", {}))
    return {"up": emu.rc.up, "channels": emu.rc.channels}


def _empty_reply(do: Callable[[Emulator, Fields], object]) -> Apply:
    """An action whose reply has no fields besides ``ok``."""

    def apply(emu: Emulator, f: Fields) -> Fields:
        do(emu, f)
        return {}

    return apply


_FAULT_NAME = Arg("name", "fault", "a fault of the catalogue (`ctl faults`)", "NAME", required=True)

#: Every verb, in the order the docs list them.
ACTIONS: dict[str, ActionSpec] = {
    a.name: a
    for a in (
        ActionSpec(
            "ping", "is the daemon there", apply=lambda emu, f: {"pong": True}, reply='`"pong": true`', scenario=False
        ),
        ActionSpec(
            "state",
            "print the board snapshot as JSON: telemetry, timers, inputs, faults, the robot",
            apply=lambda emu, f: {"state": emu.state()},
            reply="`state`: the snapshot",
            scenario=False,
        ),
        ActionSpec(
            "profile",
            "print the resolved profile as JSON",
            apply=lambda emu, f: {"profile": emu.profile.to_dict()},
            reply="`profile`: the resolved profile",
            scenario=False,
        ),
        ActionSpec(
            "faults",
            "list the fault catalogue and active faults",
            apply=lambda emu, f: {"faults": describe_faults(), "active": emu.faults},
            reply="`faults`: the catalogue, `active`: name -> params",
            scenario=False,
        ),
        ActionSpec(
            "fault",
            "inject a fault, e.g. 'fault serial_drop direction=rx rate=1'",
            (_FAULT_NAME, Arg("params", "object", "the fault's parameters (`ctl faults`)", default={})),
            apply=_set_fault,
            reply="`fault`, `params` with defaults",
            usage="NAME [key=value ...]",
            words=_fault_words,
            step=_fault_step,
            check=_fault_check,
        ),
        ActionSpec(
            "clear",
            "clear a fault",
            (_FAULT_NAME,),
            apply=lambda emu, f: {"fault": f["name"], "was_active": emu.clear_fault(f["name"])},
            reply="`fault`, `was_active`",
        ),
        ActionSpec(
            "rc",
            "RC link up or down, and/or channels in microseconds",
            (
                Arg("up", "flag", "link up (frames flow) or down (the board's failsafe follows)"),
                Arg("channels", "channels", "channel number -> microseconds"),
            ),
            apply=_set_rc,
            reply=f"`up`, `channels` ({RC_CHANNELS} values)",
            usage="up|down | rc chN=US ...",
            words=_rc_words,
            step=_rc_step,
            more_help=(("rc ch5=2000 ch6=1000 ...", f"set RC channels in microseconds ({RC_MIN_US}..{RC_MAX_US})"),),
        ),
        ActionSpec(
            "hold",
            "pick the robot up and hold it still at a pitch",
            (Arg("deg", "number", "pitch", "DEG", -HOLD_LIMIT_DEG, HOLD_LIMIT_DEG, "degrees", required=True),),
            apply=_empty_reply(lambda emu, f: emu.hold(f["deg"])),
        ),
        ActionSpec(
            "stand",
            "set the robot upright on its stand (held at 0 deg, wheels stopped)",
            apply=_empty_reply(lambda emu, f: emu.stand()),
        ),
        ActionSpec("release", "let go of the robot", apply=_empty_reply(lambda emu, f: emu.release())),
        ActionSpec(
            "push",
            "horizontal impulse at the body's centre of mass, N*s, + forward",
            (Arg("ns", "number", "impulse", "NS", -PUSH_LIMIT_NS, PUSH_LIMIT_NS, "N·s", required=True),),
            apply=_empty_reply(lambda emu, f: emu.push(f["ns"])),
        ),
        ActionSpec(
            "reset",
            "reset the board",
            (Arg("kind", "choice", "which reset", "|".join(RESET_KINDS), choices=RESET_KINDS, default="software"),),
            apply=_empty_reply(lambda emu, f: emu.reset(f["kind"])),
        ),
        ActionSpec(
            "send",
            "send a line to the board as the Jetson would",
            (Arg("line", "text", "the line, without \\n or \\r (a newline is added)", "LINE", required=True),),
            apply=_send,
            words=_send_words,
            step=_send_step,
            check=_send_check,
        ),
        ActionSpec(
            "subscribe",
            "turn the connection into a stream (`ctl watch`)",
            (
                Arg("streams", "streams", "the streams to receive (default: all)", default=list(SUBSCRIBABLE)),
                Arg(
                    "history",
                    "flag",
                    "first replay every event and control message since start (the newest 256 KiB of them)",
                    default=False,
                ),
            ),
            reply="`streams`, `state` (and `history` when asked)",
            scenario=False,
            ctl=False,
        ),
        ActionSpec(
            "shutdown",
            "stop the daemon (as SIGTERM: link and socket removed)",
            reply='`"shutdown": true`',
            scenario=False,
        ),
    )
}

#: ``ctl`` words that are not socket verbs: usage and help, for ``ctl --help``.
CTL_EXTRA = (("watch [STREAM ...]", f"print the live stream ({' '.join(SUBSCRIBABLE)})"),)


def spec_for(cmd: str) -> ActionSpec:
    """The catalogue entry of ``cmd`` (ControlRefused listing the known verbs when there is none)."""
    spec = ACTIONS.get(cmd)
    if spec is None:
        raise ControlRefused(f"unknown cmd {cmd!r} (known: {', '.join(ACTIONS)})")
    return spec


def build_request(cmd: str, **fields: Any) -> Request:
    """A request checked as the daemon will check it, so a bad value fails here with the same message."""
    spec = spec_for(cmd)
    spec.validate(fields)
    return cmd, fields


def ctl_verbs() -> tuple[str, ...]:
    """The words ``esp32emu ctl`` understands."""
    return (*(a.name for a in ACTIONS.values() if a.ctl), *(u.split()[0] for u, _ in CTL_EXTRA))


def scenario_verbs() -> tuple[str, ...]:
    """The verbs a scenario step can use."""
    return tuple(a.name for a in ACTIONS.values() if a.scenario)


def ctl_request(action: str, words: list[str]) -> Request:
    """``esp32emu ctl ACTION WORDS...`` as a control request (checked locally where the words allow)."""
    spec = ACTIONS.get(action)
    if spec is None or not spec.ctl:
        verbs = ctl_verbs()
        raise ControlRefused(f"unknown action {action!r}{did_you_mean(action, verbs)} (actions: {' '.join(verbs)})")
    return action, spec.from_words(words)


def ctl_help() -> str:
    """The ``actions:`` section of ``esp32emu ctl --help``."""
    rows: list[tuple[str, str]] = []
    for spec in ACTIONS.values():
        if spec.ctl:
            rows.append((spec.cli_usage(), spec.help))
            rows += spec.more_help
    rows += CTL_EXTRA
    return "actions:\n" + "".join(f"  {usage:<29} {text}\n" for usage, text in rows)
