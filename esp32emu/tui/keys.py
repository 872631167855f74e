"""Single-key bindings of the dashboard: every fault, the RC transmitter, the robot supports.

A binding maps a key to a control request built from the current snapshot (a fault key
toggles: it clears the fault when it is active, else sets it with the catalogue's defaults), so
the mapping is pure and tested without a terminal. Fault names and defaults come from
:mod:`esp32emu.faults`, the one catalogue shared with the socket, ``ctl`` and scenarios.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from esp32emu.config import ModeConfig, RcConfig
from esp32emu.control.actions import Request, build_request
from esp32emu.faults import FAULTS
from esp32emu.firmware.crsf import RC_CENTRE_US, RC_CHANNELS, RC_MAX_US, RC_MIN_US

__all__ = [
    "BINDINGS", "MOTOR_DEAD_CYCLE", "QUIT", "STICK_STEP_US", "Binding", "RcThresholds", "Request", "decode_keys",
    "request_for", "WORLD_GROUP",
]  # fmt: skip

QUIT = "quit"
STICK_STEP_US = 100
PUSH_NS = 2.0

_ARROWS = {b"A": "up", b"B": "down", b"C": "right", b"D": "left"}
#: Control bytes that are keys: Tab opens the console, Enter sends a line, DEL/BS edit it.
_CONTROL_KEYS = {b"\t": "tab", b"\r": "enter", b"\n": "enter", b"\x7f": "backspace", b"\x08": "backspace"}


_PROFILE_RC, _PROFILE_MODE = RcConfig(), ModeConfig()


@dataclass(frozen=True, slots=True)
class RcThresholds:
    """Where the board reads CH5 as ON and CH6 as RC / ASSIST / AUTO: the profile's, so the keys agree."""

    ch5_on_us: int = _PROFILE_RC.ch5_on_us
    rc_below_us: int = _PROFILE_MODE.rc_below_us
    auto_above_us: int = _PROFILE_MODE.auto_above_us

    @classmethod
    def from_profile(cls, profile: Mapping[str, Any]) -> RcThresholds:
        """From a profile as the ``profile`` request returns it (missing keys keep the defaults)."""
        rc, mode, default = profile.get("rc") or {}, profile.get("mode") or {}, cls()
        return cls(
            int(rc.get("ch5_on_us", default.ch5_on_us)),
            int(mode.get("rc_below_us", default.rc_below_us)),
            int(mode.get("auto_above_us", default.auto_above_us)),
        )


@dataclass(frozen=True, slots=True)
class Binding:
    """A key, its legend label, its group (for the legend) and the fault it toggles, if any."""

    key: str
    label: str
    group: str
    fault: str | None = None
    params: tuple[tuple[str, Any], ...] = ()


def _f(key: str, fault: str, label: str | None = None, **params: Any) -> Binding:
    assert fault in FAULTS, fault
    return Binding(key, label or fault, "fault", fault, tuple(params.items()))


def _world(key: str, fault: str) -> Binding:
    assert fault in FAULTS, fault
    return Binding(key, fault, WORLD_GROUP, fault)


#: The group of the realistic world's fault keys: one entry in the legend for all of them.
WORLD_GROUP = "world"

BINDINGS: tuple[Binding, ...] = (
    _f("l", "rc_loss"),
    _f("x", "remote_estop"),
    _f("u", "imu_uncal"),
    _f("k", "imu_stuck"),
    _f("n", "imu_nan"),
    _f("z", "imu_noise"),
    _f("g", "gyro_bias"),
    _f("d", "serial_drop", "serial_drop rx", direction="rx"),
    _f("D", "serial_drop", "tx", direction="tx"),
    _f("c", "serial_corrupt", "serial_corrupt rx", direction="rx", rate=0.05),
    _f("C", "serial_corrupt", "tx", direction="tx", rate=0.05),
    _f("t", "serial_latency", "serial_latency rx", direction="rx"),
    _f("T", "serial_latency", "tx", direction="tx"),
    _f("w", "hangup", "hangup (wire pull)"),
    _f("b", "brownout"),
    _f("v", "battery_sag"),
    _f("m", "motor_dead", "motor_dead"),  # cycles off -> left -> right -> both -> off
    # The realistic world's faults share one legend entry ("f/j/e/L world"): 80 columns have
    # room for four lines of legend, not five.
    _world("f", "floor_slope"),
    _world("j", "bump"),
    _world("e", "esc_latency"),
    _world("L", "battery_low"),
    Binding("r", "rc_link", "rc"),
    Binding("5", "ch5", "rc"),
    Binding("6", "ch6", "rc"),
    Binding("arrows", "sticks", "rc"),
    Binding(" ", "centre", "rc"),
    Binding("p", "push+", "robot"),
    Binding("P", "push-", "robot"),
    Binding("S", "stand", "robot"),
    Binding("H", "hold robot", "robot"),
    Binding("R", "release", "robot"),
    Binding("!", "reset", "robot"),
    Binding("tab", "console", "ui"),
    Binding("q", "quit", "ui"),
)

#: ``m`` steps the dead motor through these sides (None: no motor dead).
MOTOR_DEAD_CYCLE: tuple[str | None, ...] = (None, "left", "right", "both")

_BY_KEY = {b.key: b for b in BINDINGS}
assert set(FAULTS) <= {b.fault for b in BINDINGS}, "every fault needs a key"


def decode_keys(data: bytes) -> list[str]:
    """Split raw terminal input into keys: printable characters and arrow names."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        b = data[i : i + 1]
        if b == b"\x1b":
            i += 1
            if data[i : i + 1] in (b"[", b"O"):
                # A CSI/SS3 sequence: parameter bytes, then one final byte in 0x40..0x7e.
                j = i + 1
                while j < len(data) and not 0x40 <= data[j] <= 0x7E:
                    j += 1
                final = data[j : j + 1]
                if j == i + 1 and final in _ARROWS:
                    keys.append(_ARROWS[final])
                i = j + 1
            else:
                keys.append("esc")  # a lone ESC: leaves the serial console
            continue
        if b in _CONTROL_KEYS:
            keys.append(_CONTROL_KEYS[b])
        elif b == b"\x03":
            keys.append(QUIT)  # ^C, in case the terminal delivers it as a byte
        elif 32 <= data[i] < 127:
            keys.append(b.decode())
        i += 1
    return keys


def _clamp(us: int) -> int:
    return max(RC_MIN_US, min(RC_MAX_US, us))


def _motor_dead_request(faults: Mapping[str, Mapping[str, Any]]) -> Request:
    active = faults.get("motor_dead")
    side = active.get("side") if active is not None else None
    nxt = (
        MOTOR_DEAD_CYCLE[(MOTOR_DEAD_CYCLE.index(side) + 1) % len(MOTOR_DEAD_CYCLE)]
        if side in MOTOR_DEAD_CYCLE
        else None
    )
    if nxt is None:
        return build_request("clear", name="motor_dead")
    return build_request("fault", name="motor_dead", params={"side": nxt})


def _fault_request(b: Binding, faults: Mapping[str, Mapping[str, Any]]) -> Request:
    assert b.fault is not None
    if b.fault == "motor_dead":
        return _motor_dead_request(faults)
    spec = FAULTS[b.fault]
    active = faults.get(b.fault)
    params = dict(b.params)
    if active is not None and not spec.momentary:
        same = all(active.get(k) == v for k, v in params.items() if k in ("direction", "side"))
        if same:
            return build_request("clear", name=b.fault)
    return build_request("fault", name=b.fault, params=params)


def _channels(**channels: int) -> Request:
    return build_request("rc", channels={k.removeprefix("ch"): v for k, v in channels.items()})


def _rc_request(key: str, state: Mapping[str, Any], rc: RcThresholds) -> Request | None:
    tx = list(state.get("rc_tx_channels") or [RC_CENTRE_US] * RC_CHANNELS)
    if key == "r":
        return build_request("rc", up=not bool(state.get("rc_up")))
    if key == "5":
        return _channels(ch5=RC_MIN_US if tx[4] > rc.ch5_on_us else RC_MAX_US)
    if key == "6":  # RC -> ASSIST -> AUTO -> RC
        ch6 = tx[5]
        nxt = RC_CENTRE_US if ch6 < rc.rc_below_us else (RC_MAX_US if ch6 <= rc.auto_above_us else RC_MIN_US)
        return _channels(ch6=nxt)
    if key in ("up", "down"):
        step = STICK_STEP_US if key == "up" else -STICK_STEP_US
        return _channels(ch2=_clamp(tx[1] + step))
    if key in ("left", "right"):
        step = -STICK_STEP_US if key == "left" else STICK_STEP_US
        return _channels(ch1=_clamp(tx[0] + step))
    if key == " ":
        return _channels(ch1=RC_CENTRE_US, ch2=RC_CENTRE_US)
    return None


_ROBOT: dict[str, Callable[[], Request]] = {
    "p": lambda: build_request("push", ns=PUSH_NS),
    "P": lambda: build_request("push", ns=-PUSH_NS),
    "S": lambda: build_request("stand"),
    "H": lambda: build_request("hold"),  # level: the catalogue's default
    "R": lambda: build_request("release"),
    "!": lambda: build_request("reset"),  # the catalogue's default kind: software
}


def request_for(
    key: str,
    state: Mapping[str, Any],
    faults: Mapping[str, Mapping[str, Any]],
    rc: RcThresholds | None = None,
) -> Request | str | None:
    """What pressing ``key`` does: a control request, :data:`QUIT`, or None (unbound).

    ``rc``: the board profile's CH5/CH6 thresholds (default: the shipped profile's).
    """
    if key in ("q", QUIT):
        return QUIT
    binding = _BY_KEY.get(key)
    if binding is not None and binding.fault is not None:
        return _fault_request(binding, faults)
    if key in _ROBOT:
        return _ROBOT[key]()
    return _rc_request(key, state, rc or RcThresholds())
