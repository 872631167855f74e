"""Several clients at once, baud notices, the partial-line knob and the err rate limit.

All on a virtual clock through in-memory ``loop`` transports (the interface every transport
implements), so nothing sleeps and every number is exact.
"""

from __future__ import annotations

import json
from typing import Any

from esp32emu import Emulator, VirtualClock
from esp32emu.firmware.err_limit import ErrLimiter
from esp32emu.transports.base import make_transport
from esp32emu.transports.loop import LoopPort, LoopTransport
from tests.unit.rig import profile_with


def two_clients(**serial: Any) -> tuple[Emulator, LoopPort, LoopPort]:
    profile = profile_with(serial=serial) if serial else profile_with()
    emu = Emulator(profile, clock=VirtualClock(), seed=3)
    a = make_transport("loop", emu.serial, None)
    b = make_transport("loop", emu.serial, None)
    assert isinstance(a, LoopTransport) and isinstance(b, LoopTransport)
    return emu, a.open(timeout=0.2), b.open(timeout=0.2)


def events(data: bytes) -> list[dict[str, Any]]:
    out = []
    for raw in data.split(b"\n"):
        if raw.startswith(b'{"ev"'):
            out.append(json.loads(raw))
    return out


# ====================================================================== several transports
def test_one_client_leaving_never_silences_another() -> None:
    emu, a, b = two_clients()
    emu.run_for(0.2)
    assert a._buf and b._buf  # both get the board's output
    b.close()  # e.g. a TCP client's connect + close
    a._buf.clear()
    emu.run_for(0.2)
    assert b'{"t":' in bytes(a._buf)
    assert emu.state()["serial"]["clients"] == 1


def test_every_clients_commands_reach_the_firmware() -> None:
    emu, a, b = two_clients()
    emu.run_for(1.3)  # calibrated
    a.write(b"H\n")
    b.write(b"E\n")
    emu.run_for(0.05)
    evs = [e["ev"] for e in emu.events()]
    assert "jetson" in evs and "estop" in evs


def test_each_client_gets_its_own_baud() -> None:
    emu, a, b = two_clients()
    b.baudrate = 9600
    a._buf.clear()
    b._buf.clear()
    emu.run_for(0.3)
    assert b'{"t":' in bytes(a._buf)
    assert b'{"t":' not in bytes(b._buf)  # garbled for the wrong-baud client only


# ====================================================================== baud notices
def test_a_wrong_baud_is_announced_once_per_change_and_kept_after_the_client_leaves() -> None:
    emu, a, b = two_clients()
    notes: list[str] = []
    emu.serial.notice_handlers.append(notes.append)
    b.baudrate = 9600
    emu.run_for(0.2)  # every crossing probes the baud: still one notice
    assert len(notes) == 1 and "9600" in notes[0] and "115200" in notes[0]
    b.baudrate = 57600
    assert len(notes) == 2 and "57600" in notes[1]
    b.baudrate = 115200
    assert len(notes) == 3 and "clean" in notes[2]
    b.baudrate = 9600
    a.close()
    b.close()
    s = emu.state()["serial"]
    assert s["client_baud"] is None and s["last_client_baud"] == 9600 and s["baud_mismatch"] is True
    assert s["board_baud"] == 115200 and s["baud_notices"] == 4


def test_usb_cdc_never_announces_a_baud() -> None:
    emu, _, b = two_clients(kind="usb_cdc", enforce_baud=False, pace=False)
    notes: list[str] = []
    emu.serial.notice_handlers.append(notes.append)
    b.baudrate = 300
    assert notes == [] and emu.state()["serial"]["baud_mismatch"] is False


# ====================================================================== partial line
def _partial_then_newline(**serial: Any) -> list[str]:
    profile = profile_with(serial=serial) if serial else profile_with()
    emu = Emulator(profile, clock=VirtualClock(), seed=3)
    t = make_transport("loop", emu.serial, None)
    assert isinstance(t, LoopTransport)
    port = t.open()
    emu.run_for(1.3)
    port.write(b"H\nA")  # the session ends with half a command
    emu.run_for(0.05)
    port.close()
    port = t.open()
    port.write(b"\n")
    emu.run_for(0.05)
    return [e["ev"] for e in emu.events()]


def test_the_partial_line_outlives_a_client_by_default_like_a_real_uart() -> None:
    assert "arming" in _partial_then_newline()


def test_clear_partial_on_open_forgets_it() -> None:
    assert "arming" not in _partial_then_newline(clear_partial_on_open=True)


# ====================================================================== err rate limit
def test_err_limiter_windows() -> None:
    lim = ErrLimiter(3)
    assert [lim.allow("unknown_cmd", t) for t in (0, 1, 2, 3, 4)] == [True, True, True, False, False]
    assert not lim.report_due(999) and lim.report_due(1000)
    assert lim.take_report(1000) == ("unknown_cmd", 2)
    assert lim.total == 2 and lim.pending == 0
    assert ErrLimiter(0).allow("bad_args", 0)


def test_an_echo_loop_is_answered_but_err_events_are_coalesced() -> None:
    emu, a, _ = two_clients(err_max_per_s=10)
    emu.run_for(1.3)
    a._buf.clear()
    for _ in range(300):  # 3 s of junk: 100 invalid lines a second
        a.write(b"X\n")
        emu.run_for(0.01)
    errs = [e for e in events(bytes(a._buf)) if e["ev"] == "err"]
    plain = [e for e in errs if "suppressed" not in e]
    summaries = [e for e in errs if "suppressed" in e]
    assert len(plain) <= 10 * 4
    assert summaries and all(s["why"] == "unknown_cmd" and s["suppressed"] > 0 for s in summaries)
    suppressed = emu.state()["serial"]["err_suppressed"]
    # every invalid line is accounted for: printed, or counted (the last window not yet reported)
    assert len(plain) + suppressed == 300
    assert sum(s["suppressed"] for s in summaries) <= suppressed
    a.write(b"H\n")  # valid commands keep working throughout
    emu.run_for(0.02)
    assert emu.board.jetson_active
