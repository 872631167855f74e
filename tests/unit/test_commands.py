"""The board's commands: one catalogue, one entry point, and the Python methods read from it.

``Emulator.apply(command, args)`` is the one way to act on a board; ``emu.hold(5)``, the control
socket and the pytest handle all come through it. The methods users script against
(``Emulator.hold``, ``BoardHandle.reset``, ...) keep their names and signatures, and must take
the catalogue's arguments with the catalogue's defaults: a default written in one of them and
not in the catalogue (or the other way round) is a drift these tests name.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.argspec import ArgSpec
from esp32emu.commands import COMMANDS, Command, command
from esp32emu.control.protocol import handle_request
from esp32emu.errors import ControlRefused, FaultError
from esp32emu.faults import FAULTS
from esp32emu.testing.handle import BoardHandle

#: Python method -> (its command, method parameter -> the command's argument).
EMULATOR_METHODS: dict[str, tuple[str, dict[str, str]]] = {
    "set_fault": ("fault", {"name": "name"}),
    "clear_fault": ("clear", {"name": "name"}),
    "set_rc": ("rc", {"up": "up", "channels": "channels"}),
    "hold": ("hold", {"angle_deg": "deg"}),
    "stand": ("stand", {}),
    "release": ("release", {}),
    "push": ("push", {"impulse_ns": "ns"}),
    "reset": ("reset", {"kind": "kind"}),
}
#: BoardHandle's methods are named after their commands; ``**channels`` and ``**params`` are the
#: ``channels`` and ``params`` objects spread into keywords.
HANDLE_METHODS: dict[str, tuple[str, dict[str, str]]] = {
    "fault": ("fault", {"name": "name"}),
    "clear": ("clear", {"name": "name"}),
    "rc": ("rc", {"up": "up"}),
    "hold": ("hold", {"deg": "deg"}),
    "stand": ("stand", {}),
    "release": ("release", {}),
    "push": ("push", {"ns": "ns"}),
    "reset": ("reset", {"kind": "kind"}),
    "send": ("send", {"line": "line"}),
}


def _emu() -> Emulator:
    return Emulator(clock=VirtualClock(), seed=1)


def drifts(cls: type, methods: dict[str, tuple[str, dict[str, str]]]) -> list[str]:
    """Where ``cls``'s methods disagree with the catalogue: a default, a required argument, a name."""
    out: list[str] = []
    for method_name, (verb, params) in methods.items():
        spec = COMMANDS[verb]
        method: Callable[..., Any] = getattr(cls, method_name)
        signature = inspect.signature(method)
        for param, arg_name in params.items():
            if param not in signature.parameters:
                out.append(f"{cls.__name__}.{method_name} has no parameter {param!r}")
                continue
            arg = spec.arg(arg_name)
            default = signature.parameters[param].default
            if arg.required and default is not inspect.Parameter.empty:
                out.append(f"{cls.__name__}.{method_name}({param}) has a default; {verb} {arg_name} is required")
            elif not arg.required and default is inspect.Parameter.empty:
                out.append(f"{cls.__name__}.{method_name}({param}) is required; {verb} {arg_name} is optional")
            elif not arg.required and default != arg.default:
                out.append(
                    f"{cls.__name__}.{method_name}({param}={default!r}); {verb} {arg_name} defaults to {arg.default!r}"
                )
    return out


def test_the_emulator_s_and_the_handle_s_methods_take_the_catalogue_s_arguments_and_defaults() -> None:
    assert drifts(Emulator, EMULATOR_METHODS) == []
    assert drifts(BoardHandle, HANDLE_METHODS) == []


def test_the_handle_s_methods_are_named_after_their_commands_and_a_new_command_is_one_at_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert all(verb == method and COMMANDS[verb].scenario for method, (verb, _) in HANDLE_METHODS.items())
    assert set(HANDLE_METHODS) <= {name for name, spec in COMMANDS.items() if spec.scenario}
    handle = BoardHandle.__new__(BoardHandle)  # no daemon: the request is caught where it would be sent
    sent: list[tuple[str, dict[str, Any]]] = []
    monkeypatch.setattr(handle, "request", lambda cmd, **fields: sent.append((cmd, fields)) or {"ok": True})
    tilt = Command("tilt", "lean", (ArgSpec("deg", "number", "pitch", "DEG", -5.0, 5.0, required=True),))
    monkeypatch.setitem(COMMANDS, "tilt", tilt)
    assert handle.tilt(deg=2) == {"ok": True}
    with pytest.raises(ControlRefused, match="tilt deg=9: out of range, allowed -5 to 5"):
        handle.tilt(deg=9)  # checked by the catalogue before it is sent
    assert sent == [("tilt", {"deg": 2})]
    with pytest.raises(AttributeError, match="no attribute 'tlit'"):
        handle.tlit  # noqa: B018
    with pytest.raises(AttributeError, match="no attribute 'profile'"):
        handle.profile  # noqa: B018  (a query is no action: an unset attribute stays an AttributeError)


def test_a_default_written_beside_the_catalogue_is_a_drift(monkeypatch: pytest.MonkeyPatch) -> None:
    """``BoardHandle.hold(deg=0.0)`` had a default the catalogue did not: that is what is named."""
    hold = COMMANDS["hold"]
    required = ArgSpec("deg", "number", "pitch", "DEG", -90.0, 90.0, "degrees", required=True)
    monkeypatch.setitem(COMMANDS, "hold", Command(hold.name, hold.help, (required,), apply=hold.apply))
    assert drifts(BoardHandle, HANDLE_METHODS) == ["BoardHandle.hold(deg) has a default; hold deg is required"]
    reset = COMMANDS["reset"]
    usb = ArgSpec("kind", "choice", "which reset", choices=("software", "usb"), default="usb")
    monkeypatch.setitem(COMMANDS, "reset", Command(reset.name, reset.help, (usb,), apply=reset.apply))
    assert "Emulator.reset(kind='software'); reset kind defaults to 'usb'" in drifts(Emulator, EMULATOR_METHODS)


# ------------------------------------------------------------------ the entry point
def test_apply_validates_applies_and_replies() -> None:
    emu = _emu()
    assert emu.apply("hold", {"deg": 5}) == {}
    assert emu.robot.held
    assert emu.outputs[-1].data == {"action": "hold", "deg": 5.0}
    assert emu.apply("fault", {"name": "imu_noise", "params": {"factor": 3}}) == {
        "fault": "imu_noise",
        "params": {"factor": 3.0},
    }
    assert emu.faults == {"imu_noise": {"factor": 3.0}} and emu.imu.noise_factor == 3.0
    assert emu.apply("clear", {"name": "imu_noise"}) == {"fault": "imu_noise", "was_active": True}
    assert emu.apply("ping") == {"pong": True}
    assert emu.apply("rc", {"cmd": "rc", "up": True})["up"] is True  # a request's own "cmd" is no stray field


@pytest.mark.parametrize(
    ("verb", "args", "message"),
    [
        ("hold", {"deg": 91}, "hold deg=91: out of range, allowed -90 to 90 degrees"),
        ("push", {}, "push: 'ns' is missing, allowed -1000 to 1000 N·s"),
        ("reset", {"kind": "hard"}, "reset kind='hard': allowed software | poweron | usb"),
        ("hold", {"degs": 1}, "hold: unknown field 'degs' (did you mean 'deg'?); hold takes deg"),
        ("teleport", {}, "unknown cmd 'teleport' (known: ping, state, "),
    ],
)
def test_apply_refuses_a_bad_command_and_changes_nothing(verb: str, args: dict[str, Any], message: str) -> None:
    emu = _emu()
    emu.run_for(0.1)
    before = (len(emu.outputs), emu.robot.held, emu.robot.pitch_deg, emu.boots, dict(emu.faults))
    with pytest.raises(ControlRefused) as refused:
        emu.apply(verb, args)
    assert str(refused.value).startswith(message)
    assert (len(emu.outputs), emu.robot.held, emu.robot.pitch_deg, emu.boots, dict(emu.faults)) == before


def test_a_fault_parameter_is_refused_as_a_fault_error_by_every_way_in() -> None:
    emu = _emu()
    message = "imu_noise factor=2000: out of range, allowed 0 to 1000"
    for attempt in (
        lambda: emu.set_fault("imu_noise", factor=2000),
        lambda: emu.apply("fault", {"name": "imu_noise", "params": {"factor": 2000}}),
    ):
        with pytest.raises(FaultError, match=f"^{message}$"):
            attempt()
    assert handle_request(emu, {"cmd": "fault", "name": "imu_noise", "params": {"factor": 2000}}) == {
        "ok": False,
        "error": message,
    }
    assert emu.faults == {}


def test_the_python_methods_are_the_commands() -> None:
    """``emu.hold(5)`` and ``emu.apply("hold", {"deg": 5})`` leave two emulators bit-identical."""
    by_method, by_apply = _emu(), _emu()
    by_method.hold(5.0)
    by_method.push(0.5)
    by_method.set_rc(up=True, channels={5: 2000})
    by_method.set_fault("serial_drop", direction="tx", rate=0.5)
    by_method.reset("usb")
    by_method.release()
    for verb, args in (
        ("hold", {"deg": 5.0}),
        ("push", {"ns": 0.5}),
        ("rc", {"up": True, "channels": {"5": 2000}}),
        ("fault", {"name": "serial_drop", "params": {"direction": "tx", "rate": 0.5}}),
        ("reset", {"kind": "usb"}),
        ("release", {}),
    ):
        by_apply.apply(verb, args)
    for emu in (by_method, by_apply):
        emu.run_for(0.5)
    assert [(e.kind, e.t, e.data) for e in by_method.outputs] == [(e.kind, e.t, e.data) for e in by_apply.outputs]
    assert by_method.state() == by_apply.state()


def test_every_fault_parameter_and_every_command_argument_is_one_spec_type() -> None:
    assert all(isinstance(p, ArgSpec) for f in FAULTS.values() for p in f.params)
    assert all(isinstance(a, ArgSpec) for c in COMMANDS.values() for a in c.args)
    assert all(a.doc for c in COMMANDS.values() for a in c.args)
    assert command("hold") is COMMANDS["hold"]
