"""The board's commands: every action on an emulated robot, defined once, as data.

A :class:`Command` names a verb, its arguments (:class:`~esp32emu.argspec.ArgSpec`: type, unit,
range, default, help) and what it does to an :class:`~esp32emu.emulator.Emulator`. The one
entry point is :meth:`Emulator.apply(command, args) <esp32emu.emulator.Emulator.apply>`: it
looks the verb up in :data:`COMMANDS`, validates every argument before anything changes
(ControlRefused names the verb, the field, the value and what is allowed) and applies it,
returning the reply's fields. Every surface goes through it: the control socket, ``esp32emu
ctl`` (its words and ``--help``), scenario steps, the TUI keys, the pytest handle, the
emulator's own Python methods (``emu.hold(5)`` is ``emu.apply("hold", {"deg": 5})``) and the
docs tables (``python -m esp32emu.docgen``). Anything else that acts on a board (a live
dashboard's command channel, say) should call ``emu.apply`` too, or check a request first with
:func:`command` and :meth:`Command.validate`.

Adding a verb is one entry in :data:`COMMANDS` and its test; adding a fault or a fault
parameter is one entry in :data:`esp32emu.faults.FAULTS`. This module belongs to the core: it
imports nothing of the control plane, the CLI, the TUI, scenarios or the daemon. The two verbs
only the daemon's control server can carry out (``subscribe``, ``shutdown``) are defined there,
with this module's types.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from esp32emu.argspec import ArgSpec
from esp32emu.errors import ControlRefused, did_you_mean
from esp32emu.faults import FAULTS, describe_faults, fault_spec, validate_fault
from esp32emu.firmware.banner import ResetKind
from esp32emu.firmware.crsf import RC_CHANNELS, RC_MAX_US, RC_MIN_US
from esp32emu.rc_link import RcLink

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator

__all__ = [
    "COMMANDS", "HOLD_LIMIT_DEG", "PUSH_LIMIT_NS", "RESET_KINDS", "Command", "Fields", "check_channel", "command",
]  # fmt: skip

#: The resets a command can ask for (a brownout is a fault: ``fault brownout``), in docs order.
RESET_KINDS: tuple[ResetKind, ...] = ("software", "poweron", "usb")
#: The largest impulse ``push`` applies, N·s either way.
PUSH_LIMIT_NS = 1000.0
#: The steepest pitch ``hold`` holds the robot at, degrees either way.
HOLD_LIMIT_DEG = 90.0

Fields = dict[str, Any]
Apply = Callable[["Emulator", Fields], Fields]
Words = Callable[["Command", list[str]], Fields]
StepRequests = Callable[["Command", Any, Mapping[str, Any]], list[Fields]]


@dataclass(frozen=True, slots=True)
class Command:
    """One verb.

    Attributes:
        name: the ``cmd`` of a control request, the ``ctl`` word and the scenario step key.
        help: what it does, one line (``ctl --help``, the docs table).
        args: its arguments, in the order ``ctl`` takes them as words.
        apply: does it to an emulator (arguments validated) and returns the reply's fields;
            None for a verb only the control server carries out (``subscribe``, ``shutdown``).
        reply: the reply's fields besides ``ok``, for the docs table.
        usage: the ``ctl`` words after the verb, when not simply the args' metavars.
        words: turns ``ctl`` words into fields, when not one word per arg.
        step: turns a scenario step's value into requests' fields, when not the first arg's.
        scenario: whether a scenario step can use it.
        ctl: whether ``esp32emu ctl`` offers it (``subscribe`` is ``ctl watch``).
        check: a check across fields, after each field's own; it may normalise them.
        more_help: further ``ctl --help`` lines (usage, help).
    """

    name: str
    help: str
    args: tuple[ArgSpec, ...] = ()
    apply: Apply | None = None
    reply: str = ""
    usage: str | None = None
    words: Words | None = None
    step: StepRequests | None = None
    scenario: bool = True
    ctl: bool = True
    check: Callable[[Fields], None] | None = None
    more_help: tuple[tuple[str, str], ...] = ()

    def arg(self, name: str) -> ArgSpec:
        return next(a for a in self.args if a.name == name)

    # ------------------------------------------------------------------ validation
    def validate(self, req: Mapping[str, Any]) -> Fields:
        """The request's fields checked and normalised (raises ControlRefused); ``cmd`` is ignored.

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
            if value is None:
                raise ControlRefused(f"{self.name}: {a.name!r} is missing" + _allowed(a))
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

    # ------------------------------------------------------------------ ctl
    def cli_usage(self) -> str:
        """``hold [DEG]``, ``reset [software|poweron|usb]``: the ``ctl`` form of the verb."""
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
            raise ValueError(str(exc).removeprefix(f"{self.name}: ").removeprefix(f"{self.name} ")) from None


def _allowed(arg: ArgSpec) -> str:
    allowed = arg.allowed()
    return f", allowed {allowed}" if allowed else ""


def command(name: str) -> Command:
    """The catalogue entry of ``name`` (ControlRefused listing the known verbs when there is none)."""
    spec = COMMANDS.get(name)
    if spec is None:
        raise ControlRefused(f"unknown cmd {name!r} (known: {', '.join(COMMANDS)})")
    return spec


# ---------------------------------------------------------------------- rc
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


def _kv(items: Sequence[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ControlRefused(f"{what}: expected key=value, got {item!r}")
        out[key] = value
    return out


def _rc_words(spec: Command, words: list[str]) -> Fields:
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


def _rc_step(spec: Command, value: Any, step: Mapping[str, Any]) -> list[Fields]:
    if not isinstance(value, dict) or not value:
        raise ValueError("expected a table like { up = true, ch5 = 2000 }")
    channels = {k: v for k, v in value.items() if k != "up"}
    for key in channels:
        if not str(key).lower().removeprefix("ch").isdigit():
            hint = did_you_mean(str(key), ["up"])
            raise ValueError(f"unknown key {key!r}{hint} (up, ch1..ch{RC_CHANNELS})")
    return [spec.validate({"up": value.get("up"), "channels": channels})]


def _set_rc(emu: Emulator, f: Fields) -> Fields:
    channels: dict[int, int] = f.get("channels", {})
    for number, us in channels.items():
        emu.rc.set_channel(number, us)
    if f.get("up") is not None:
        emu.rc.set_up(f["up"], emu.now_us)
    emu.control_emission({"action": "rc", "up": emu.rc.up, "channels": dict(channels)})
    return {"up": emu.rc.up, "channels": emu.rc.channels}


# ---------------------------------------------------------------------- faults
def _fault_name(verb: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ControlRefused(f"{verb}: 'name' must be a fault name (string), got {value!r}")
    fault_spec(value)  # unknown: FaultError with a suggestion
    return value


def _fault_words(spec: Command, words: list[str]) -> Fields:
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


def _fault_check(fields: Fields) -> None:
    """The parameters checked and completed with their defaults (a parameter called "name" is no clash)."""
    fields["params"] = validate_fault(fields["name"], fields["params"])


def _fault_step(spec: Command, value: Any, step: Mapping[str, Any]) -> list[Fields]:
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


def _set_fault(emu: Emulator, f: Fields) -> Fields:
    name, full = f["name"], f["params"]
    spec = FAULTS[name]
    if not spec.momentary:
        emu.faults[name] = full
    # Announced before it acts, so a stream shows the cause before its effects (a brownout's
    # boot, a remote e-stop's estop event) and with the board time it happened at.
    emu.control_emission({"action": "fault", "fault": name, "set": True, "params": full})
    spec.effect(emu, full, True)
    return {"fault": name, "params": full}


def _clear_fault(emu: Emulator, f: Fields) -> Fields:
    name = f["name"]
    params = emu.faults.pop(name, None)
    emu.control_emission({"action": "fault", "fault": name, "set": False})
    if params is not None:
        FAULTS[name].effect(emu, params, False)
    return {"fault": name, "was_active": params is not None}


# ---------------------------------------------------------------------- the robot, the board, the line
def _by_hand(verb: str) -> Apply:
    """The operator's hand on the robot: ``Robot.<verb>(*args)``, announced as ``{"action": verb, **args}``."""

    def apply(emu: Emulator, f: Fields) -> Fields:
        getattr(emu.robot, verb)(*f.values())
        emu.control_emission({"action": verb, **f})
        return {}

    return apply


def _reset(emu: Emulator, f: Fields) -> Fields:
    """``software``: the firmware says ``disarmed reset`` first (unless it is off: a brownout)."""
    kind: ResetKind = f["kind"]
    if kind == "software" and emu.board_on_us is None:
        emu.board.shutdown_notice()
        emu.dispatch()
    emu.control_emission({"action": "reset", "kind": kind})
    emu.boot_new_board(kind)
    return {}


def _send_words(spec: Command, words: list[str]) -> Fields:
    if not words:
        raise spec.usage_error()
    return {"line": " ".join(words)}


def _send_step(spec: Command, value: Any, step: Mapping[str, Any]) -> list[Fields]:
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


_FAULT_NAME = ArgSpec(
    "name", "custom", "a fault of the catalogue (`ctl faults`)", "NAME", required=True, parse=_fault_name,
    detail="fault name",
)  # fmt: skip

#: Every verb of the board, in the order the docs list them.
COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command(
            "ping", "is the daemon there", apply=lambda emu, f: {"pong": True}, reply='`"pong": true`', scenario=False
        ),
        Command(
            "state",
            "print the board snapshot as JSON: telemetry, timers, inputs, faults, the robot",
            apply=lambda emu, f: {"state": emu.state()},
            reply="`state`: the snapshot",
            scenario=False,
        ),
        Command(
            "profile",
            "print the resolved profile as JSON",
            apply=lambda emu, f: {"profile": emu.profile.to_dict()},
            reply="`profile`: the resolved profile",
            scenario=False,
        ),
        Command(
            "faults",
            "list the fault catalogue and active faults",
            apply=lambda emu, f: {"faults": describe_faults(), "active": emu.faults},
            reply="`faults`: the catalogue, `active`: name -> params",
            scenario=False,
        ),
        Command(
            "fault",
            "inject a fault, e.g. 'fault serial_drop direction=rx rate=1'",
            (_FAULT_NAME, ArgSpec("params", "object", "the fault's parameters (`ctl faults`)", default={})),
            apply=_set_fault,
            reply="`fault`, `params` with defaults",
            usage="NAME [key=value ...]",
            words=_fault_words,
            step=_fault_step,
            check=_fault_check,
        ),
        Command("clear", "clear a fault", (_FAULT_NAME,), apply=_clear_fault, reply="`fault`, `was_active`"),
        Command(
            "rc",
            "RC link up or down, and/or channels in microseconds",
            (
                ArgSpec("up", "flag", "link up (frames flow) or down (the board's failsafe follows)"),
                ArgSpec(
                    "channels",
                    "custom",
                    "channel number -> microseconds",
                    parse=_channels,
                    detail=f'`{{"5": 2000}}`: ch1 to ch{RC_CHANNELS}, {RC_MIN_US} to {RC_MAX_US} µs',
                ),
            ),
            apply=_set_rc,
            reply=f"`up`, `channels` ({RC_CHANNELS} values)",
            usage="up|down | rc chN=US ...",
            words=_rc_words,
            step=_rc_step,
            more_help=(("rc ch5=2000 ch6=1000 ...", f"set RC channels in microseconds ({RC_MIN_US}..{RC_MAX_US})"),),
        ),
        Command(
            "hold",
            "pick the robot up and hold it still at a pitch (level by default)",
            (ArgSpec("deg", "number", "pitch", "DEG", -HOLD_LIMIT_DEG, HOLD_LIMIT_DEG, "degrees", default=0.0),),
            apply=_by_hand("hold"),
        ),
        Command("stand", "set the robot upright on its stand (held at 0 deg, wheels stopped)", apply=_by_hand("stand")),
        Command("release", "let go of the robot", apply=_by_hand("release")),
        Command(
            "push",
            "horizontal impulse at the body's centre of mass, N*s, + forward",
            (ArgSpec("ns", "number", "impulse", "NS", -PUSH_LIMIT_NS, PUSH_LIMIT_NS, "N·s", required=True),),
            apply=_by_hand("push"),
        ),
        Command(
            "reset",
            "reset the board",
            (ArgSpec("kind", "choice", "which reset", "|".join(RESET_KINDS), choices=RESET_KINDS, default="software"),),
            apply=_reset,
        ),
        Command(
            "send",
            "send a line to the board as the Jetson would",
            (ArgSpec("line", "text", "the line, without \\n or \\r (a newline is added)", "LINE", required=True),),
            apply=_send,
            words=_send_words,
            step=_send_step,
            check=_send_check,
        ),
    )
}
