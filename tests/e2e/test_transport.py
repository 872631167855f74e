"""The same Jetson protocol session over every transport: pty, tcp, rfc2217 and loop.

``pty``, ``tcp`` and ``rfc2217`` start the real daemon as a subprocess and talk to it with
pyserial exactly as a Jetson would (``serial.Serial(path)`` / ``serial_for_url(url)``);
``loop`` drives an in-process :class:`~esp32emu.Emulator` on a ``VirtualClock`` through the
in-memory transport, with the same pyserial-shaped client, so these tests read identically.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import serial

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.testing import BoardHandle
from esp32emu.transports.base import make_transport
from esp32emu.transports.loop import LoopTransport
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import BoardTimeBudget, wall_limit

pytestmark = [pytest.mark.e2e, pytest.mark.filterwarnings("ignore::DeprecationWarning:serial.rfc2217")]

KINDS = ("pty", "tcp", "rfc2217", "loop")
_FLAGS = {"tcp": ("--tcp", "127.0.0.1:0"), "rfc2217": ("--rfc2217", "0")}
#: How much longer than the board-time timeout a daemon's answer may take on the wall clock.
WALL_MARGIN = 5.0


class Rig:
    """One board and one client port, whatever the transport."""

    def __init__(
        self, kind: str, start_board: BoardFactory, *, profile: str = "esp32s3-balance", baud: int = 115200
    ) -> None:
        self.kind = kind
        self.daemon: BoardHandle | None = None
        self.emu: Emulator | None = None
        if kind == "loop":
            self.emu = Emulator(load_profile(profile), clock=VirtualClock(), seed=1)
            transport = make_transport("loop", self.emu.serial, None)
            assert isinstance(transport, LoopTransport)
            self.port: Any = transport.open(baudrate=baud, timeout=0.2)
            self.url = "loop://"
            return
        self.daemon = start_board(profile=profile, args=_FLAGS.get(kind, ()))
        if kind == "pty":
            self.url = self.daemon.port
        else:
            assert self.daemon.url is not None
            self.url = self.daemon.url
            assert self.url.startswith(f"{'socket' if kind == 'tcp' else 'rfc2217'}://127.0.0.1:"), self.url
        self.port = serial.serial_for_url(self.url, baudrate=baud, timeout=0.2)
        # As BoardHandle.serial() does: hand the port over once the daemon has noticed its new
        # client, or what a quick request (a reset) makes it print goes to nobody.
        deadline = time.monotonic() + 60
        while not self.daemon.state()["serial"].get("connected", True) and time.monotonic() < deadline:
            time.sleep(0.02)

    def now(self) -> float:
        return self.emu.clock.now() if self.emu is not None else time.monotonic()

    def reset(self) -> None:
        if self.emu is not None:
            self.emu.reset("poweron")
        else:
            assert self.daemon is not None
            self.daemon.request("reset", kind="poweron")

    def state(self) -> dict[str, Any]:
        if self.emu is not None:
            return self.emu.state()
        assert self.daemon is not None
        return self.daemon.state()

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def lines(self, timeout: float, keepalive: bytes = b"H\n") -> Iterator[dict[str, Any] | str]:
        """Decoded lines for ``timeout`` seconds, heartbeating every 0.2 s like a Jetson."""
        deadline = self.now() + timeout
        beat = 0.0
        while self.now() < deadline:
            if keepalive and self.now() >= beat:
                self.write(keepalive)
                beat = self.now() + 0.2
            raw = self.port.readline()
            if not raw:
                continue
            text = raw.decode("latin-1").strip()
            try:
                msg = json.loads(text)
            except ValueError:
                yield text
                continue
            yield msg if isinstance(msg, dict) else text

    def wait(self, pred: Callable[[dict[str, Any]], bool], timeout: float = 5.0) -> dict[str, Any]:
        """The first line matching ``pred``: ``timeout`` is board time on the virtual clock.

        A daemon's wait counts the board time its telemetry shows, within a wall limit: on a
        loaded CI machine its board runs late, and the test is about what arrives, not how fast.
        """
        limit = timeout if self.emu is not None else wall_limit(timeout)
        budget = BoardTimeBudget(timeout)
        seen: list[Any] = []
        for item in self.lines(limit):
            if isinstance(item, dict) and pred(item):
                return item
            seen.append(item)
            if self.emu is None and budget.spent(item):
                break
        raise AssertionError(f"{self.kind}: nothing matched in {timeout} s of board time; last: {seen[-6:]}")

    def close(self) -> None:
        self.port.close()
        if self.daemon is not None:
            assert self.daemon.stop() == 0


def ev(name: str, **fields: Any) -> Callable[[dict[str, Any]], bool]:
    return lambda d: d.get("ev") == name and all(d.get(k) == v for k, v in fields.items())


def tel(**fields: Any) -> Callable[[dict[str, Any]], bool]:
    return lambda d: "st" in d and all(d.get(k) == v for k, v in fields.items())


@pytest.fixture(params=KINDS)
def rig(request: pytest.FixtureRequest, start_board: BoardFactory) -> Iterator[Rig]:
    r = Rig(request.param, start_board)
    yield r
    r.close()


# ====================================================================== the protocol session
def test_boot_banner_then_boot_then_ready(rig: Rig) -> None:
    # A round trip on the client's own line first: the board answers this client, so the daemon
    # has attached it and handled what its open sent before the reset prints the banner. The
    # reset goes by the control socket, which can overtake a loaded client's open (at a load of
    # 13 the RFC 2217 client saw none of the banner).
    rig.write(b"X\n")
    rig.wait(ev("err"))
    rig.reset()
    seen: list[Any] = []
    for item in rig.lines(5.0 if rig.emu is not None else 5.0 * WALL_MARGIN):
        seen.append(item)
        if isinstance(item, dict) and item.get("ev") == "ready":
            break
    texts = [s for s in seen if isinstance(s, str)]
    assert "ESP-ROM:esp32s3-20210327" in texts
    assert "rst:0x1 (POWERON),boot:0x8 (SPI_FAST_FLASH_BOOT)" in texts
    assert any(t.startswith("I (") and "ESP-IDF v5.1.2" in t for t in texts)
    boot = next(i for i, s in enumerate(seen) if isinstance(s, dict) and s.get("ev") == "boot")
    rom = seen.index("ESP-ROM:esp32s3-20210327")
    assert rom < boot < len(seen) - 1
    assert seen[boot]["profile"] == "esp32s3-balance"
    assert seen[-1] == {"ev": "ready"}


@pytest.mark.smoke
def test_heartbeat_and_arm_go_arming_then_armed(rig: Rig) -> None:
    rig.wait(tel(cal=1))
    rig.write(b"H\nA\n")
    rig.wait(ev("arming", src="jetson"), timeout=1.0)
    rig.wait(ev("armed", src="jetson"), timeout=2.0)
    rig.wait(tel(st="ARMED"), timeout=1.0)


def test_estop_latches_and_refuses_arming(rig: Rig) -> None:
    rig.wait(tel(cal=1))
    rig.write(b"E\n")
    rig.wait(ev("estop", src="jetson"), timeout=1.0)
    rig.wait(tel(es=1), timeout=1.0)
    rig.write(b"A\n")
    rig.wait(ev("arm_refused", why="estop"), timeout=1.0)


def test_a_bad_line_is_an_err_event_and_changes_nothing(rig: Rig) -> None:
    rig.wait(tel())
    rig.write(b"X\n")
    rig.wait(ev("err", why="unknown_cmd"), timeout=1.0)
    rig.write(b"C1\n")
    rig.wait(ev("err", why="bad_args"), timeout=1.0)
    assert rig.state()["st"] in ("CAL", "DISARMED")


# ====================================================================== TCP specifics
def test_a_second_tcp_client_replaces_the_first(start_board: BoardFactory) -> None:
    rig = Rig("tcp", start_board)
    try:
        rig.wait(tel())
        second = serial.serial_for_url(rig.url, timeout=0.2)
        try:
            deadline = time.monotonic() + 3.0
            with pytest.raises(serial.SerialException):  # the first one reads EOF
                while time.monotonic() < deadline:
                    rig.port.read(4096)
            second.write(b"X\n")
            deadline = time.monotonic() + 3.0
            while b'"why":"unknown_cmd"' not in second.readline():
                assert time.monotonic() < deadline
        finally:
            second.close()
    finally:
        rig.close()


def test_tcp_reconnects_any_number_of_times(start_board: BoardFactory) -> None:
    rig = Rig("tcp", start_board)
    try:
        for _ in range(5):
            rig.port.close()
            rig.port = serial.serial_for_url(rig.url, timeout=0.2)
            rig.wait(tel(), timeout=2.0)
        assert rig.daemon is not None and rig.daemon.returncode is None
    finally:
        rig.close()


def test_a_cable_pull_drops_the_tcp_client_and_refuses_until_the_port_is_back(start_board: BoardFactory) -> None:
    """The hangup lasts 3 s, so that the refused connection comes while the cable is out even
    from a test process starved of CPU for a moment; the daemon's timer brings it back, and a
    timer never fires early: that lower bound holds on any machine."""
    rig = Rig("tcp", start_board)
    try:
        rig.wait(tel())
        assert rig.daemon is not None
        pulled = time.monotonic()
        rig.daemon.request("fault", name="hangup", params={"ms": 3000})
        deadline = time.monotonic() + 30.0
        with pytest.raises(serial.SerialException):
            while time.monotonic() < deadline:
                rig.port.read(4096)
        rig.port.close()
        with pytest.raises(serial.SerialException):
            serial.serial_for_url(rig.url, timeout=0.2)
        deadline = time.monotonic() + 30.0
        while True:
            try:
                rig.port = serial.serial_for_url(rig.url, timeout=0.2)
                break
            except serial.SerialException:
                assert time.monotonic() < deadline, "the port never came back"
                time.sleep(0.02)
        assert time.monotonic() - pulled >= 3.0  # the device really was away for the hangup
        rig.wait(tel(), timeout=2.0)
    finally:
        rig.close()


# ====================================================================== RFC 2217 specifics
def test_rfc2217_open_does_not_reset_but_a_dtr_rts_pulse_does(start_board: BoardFactory) -> None:
    rig = Rig("rfc2217", start_board)
    try:
        rig.wait(tel())
        assert rig.state()["boots"] == 1
        rig.port.dtr = False
        rig.port.rts = True  # EN low: chip held in reset
        time.sleep(0.05)
        rig.port.rts = False  # EN released: the chip boots
        seen = []
        for item in rig.lines(3.0):
            seen.append(item)
            if isinstance(item, dict) and item.get("ev") == "boot":
                break
        assert "rst:0x1 (POWERON),boot:0x8 (SPI_FAST_FLASH_BOOT)" in seen
        assert rig.state()["boots"] == 2
    finally:
        rig.close()


@pytest.mark.parametrize("kind", ["pty", "rfc2217"])
def test_wrong_baud_garbles_both_ways_until_the_client_fixes_it(kind: str, start_board: BoardFactory) -> None:
    rig = Rig(kind, start_board, baud=9600)
    try:
        junk = b""
        deadline = time.monotonic() + 1.0 * WALL_MARGIN
        while time.monotonic() < deadline and len(junk) < 200:
            rig.write(b"H\nA\n")
            junk += rig.port.read(4096)
        assert junk, "a wrong baud still delivers (garbage) bytes"
        assert b'"st"' not in junk and b'"ev"' not in junk
        s = rig.state()
        assert s["serial"]["client_baud"] == 9600
        assert s["jet"] == 0 and s["st"] in ("CAL", "DISARMED")  # the board never understood H or A
        rig.port.baudrate = 115200  # mid-session, same open port
        rig.wait(tel(cal=1), timeout=3.0)
        rig.write(b"H\nA\n")
        rig.wait(ev("arming"), timeout=1.0)
        assert rig.state()["serial"]["client_baud"] == 115200
    finally:
        rig.close()


def test_network_transports_listen_on_localhost_unless_told(start_board: BoardFactory) -> None:
    d = start_board(args=("--tcp", "0", "--rfc2217", "0"))
    try:
        urls = d.endpoints[1:]
        assert urls[0].startswith("socket://127.0.0.1:"), (urls, d.returncode)
        assert urls[1].startswith("rfc2217://127.0.0.1:"), (urls, d.returncode)
    finally:
        assert d.stop() == 0
