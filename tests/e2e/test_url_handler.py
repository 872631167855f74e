"""``serial.serial_for_url("esp32emu://...")``: a board in this process, in real time, behind pyserial.

The clients here know nothing but pyserial's API (and ``port.board`` for the control plane).
Every figure asserted is board time (the telemetry's ``t``), a count or an order; the waits
are generous wall-clock timeouts only.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import serial

import esp32emu.urlhandler  # registers esp32emu://
from esp32emu.errors import ControlRefused, ControlUnreachable
from esp32emu.testing import BoardHandle
from esp32emu.transports.inprocess import INPUT_BUFFER, OUTPUT_BUFFER

#: Wall-clock seconds a wait may take on a loaded machine (never a figure that is asserted).
WAIT_S = 60.0
ARM_HOLD_MS = 500
TELEMETRY_PERIOD_MS = 20


def board_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("esp32emu board")]


@pytest.fixture(autouse=True)
def no_board_outlives_its_test() -> Iterator[None]:
    before = set(board_threads())
    yield
    left = [t for t in board_threads() if t not in before]
    assert not left, f"board threads still running: {left}"


def lines(port: serial.SerialBase) -> Iterator[dict[str, Any] | bytes]:
    """Every line the board sends, parsed (a line that is not JSON as its bytes)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        raw = port.readline()
        if not raw:
            continue
        try:
            yield json.loads(raw)
        except ValueError:
            yield raw
    raise AssertionError(f"no end to the wait after {WAIT_S} s")


def read_until(port: serial.SerialBase, pred: Callable[[dict[str, Any]], bool]) -> list[dict[str, Any]]:
    """The JSON lines up to and including the first one ``pred`` holds for."""
    seen: list[dict[str, Any]] = []
    for line in lines(port):
        if isinstance(line, dict):
            seen.append(line)
            if pred(line):
                return seen
    raise AssertionError("unreachable")


def event(name: str) -> Callable[[dict[str, Any]], bool]:
    return lambda line: line.get("ev") == name


def open_port(url: str, **kw: Any) -> serial.SerialBase:
    kw.setdefault("timeout", 1.0)
    return serial.serial_for_url(url, 115200, **kw)


def test_a_client_that_only_knows_serial_for_url_arms_after_the_hold_and_estops() -> None:
    with open_port("esp32emu://?profile=esp32s3-balance&seed=3") as port:
        read_until(port, event("ready"))
        port.write(b"H\nA\n")
        before = read_until(port, event("arming"))
        assert before[-2] == {"ev": "jetson", "link": "active"}
        t_before_arming = [line["t"] for line in before if "t" in line][-1]
        hold = read_until(port, event("armed"))
        assert hold[-1] == {"ev": "armed", "src": "jetson"}
        held = [line for line in hold if "t" in line]
        assert {line["st"] for line in held[:-1]} <= {"ARMING"}, "no other state between arming and armed"
        after = read_until(port, lambda line: "t" in line)
        assert after[-1]["st"] == "ARMED"
        # armed came after arming by the hold, counted in board time on either side of it
        assert ARM_HOLD_MS <= after[-1]["t"] - t_before_arming <= ARM_HOLD_MS + 2 * TELEMETRY_PERIOD_MS + 1
        port.write(b"E\n")
        stop = read_until(port, event("disarmed"))
        assert {"ev": "estop", "src": "jetson"} in stop
        assert stop[-1] == {"ev": "disarmed", "why": "estop"}
        assert port.board.state()["st"] == "DISARMED"


def test_telemetry_arrives_every_period_of_board_time_without_a_gap() -> None:
    with open_port("esp32emu://?seed=1") as port:
        stamps = [line["t"] for line in read_until(port, lambda line: line.get("t", 0) >= 3000) if "t" in line]
    steps = {b - a for a, b in itertools.pairwise(stamps)}
    assert steps == {TELEMETRY_PERIOD_MS}, f"telemetry periods seen: {sorted(steps)}"
    assert len(stamps) == (stamps[-1] - stamps[0]) // TELEMETRY_PERIOD_MS + 1


def test_telemetry_hz_in_the_url_sets_the_rate() -> None:
    with open_port("esp32emu://?seed=1&telemetry_hz=5") as port:
        stamps = [line["t"] for line in read_until(port, lambda line: line.get("t", 0) >= 1400) if "t" in line]
    assert {b - a for a, b in itertools.pairwise(stamps)} == {200}


def test_a_profile_given_as_a_file_path_runs_that_profile() -> None:
    path = Path(esp32emu.__file__).parent / "profiles" / "esp32s3-balance-csv.toml"
    with open_port(f"esp32emu://{path}?seed=2") as port:
        first = b""
        while not first.startswith(b"T,"):
            first = port.readline()
        assert first.endswith(b"\r\n") and first.count(b",") == 17
        assert port.board.state()["profile"] == "esp32s3-balance-csv"


def test_two_boards_in_one_process_are_independent() -> None:
    with open_port("esp32emu://?seed=1") as one, open_port("esp32emu://?seed=2") as two:
        for port in (one, two):
            read_until(port, event("ready"))
        one.write(b"H\nA\n")
        read_until(one, event("armed"))
        two.board.fault("imu_noise", factor=5)
        assert two.board.state()["st"] == "DISARMED"
        assert "imu_noise" not in one.board.state()["faults"]
        assert one.board.state()["st"] == "ARMED"
        assert len(board_threads()) >= 2
        one.close()
        assert two.board.state()["st"] == "DISARMED"  # the other board serves on
        assert read_until(two, lambda line: "t" in line)


def test_close_stops_the_board_thread_and_the_port_refuses_io() -> None:
    port = open_port("esp32emu://")
    board = port.board
    (thread,) = [t for t in board_threads() if t.name.endswith("esp32emu://")]
    read_until(port, lambda line: "t" in line)
    port.close()
    assert not thread.is_alive() and not board.running
    with pytest.raises(serial.PortNotOpenError):
        port.read(1)
    with pytest.raises(serial.PortNotOpenError):
        port.write(b"H\n")
    with pytest.raises(serial.PortNotOpenError):
        _ = port.board
    port.close()  # twice is fine, as on any pyserial port


def test_shutdown_stops_the_board_and_the_port_then_raises_serial_exception() -> None:
    with open_port("esp32emu://") as port:
        assert port.control("shutdown") == {"ok": True, "shutdown": True}
        deadline = time.monotonic() + WAIT_S
        while port.board.running and time.monotonic() < deadline:
            time.sleep(0.02)
        with pytest.raises(serial.SerialException, match="shut down"):
            while True:
                port.read(1)
        with pytest.raises(ControlUnreachable, match="not running"):
            port.board.state()


def test_reads_and_writes_keep_pyserials_timeouts() -> None:
    with open_port("esp32emu://?telemetry_hz=0", timeout=0) as port:
        assert port.read(1000) == b""  # non-blocking: nothing is there (events only, none yet)
        port.timeout = 2.0
        assert port.read_until(b"ready").endswith(b'{"ev":"ready')  # a timed read returns once it has its bytes
        port.timeout = 0.3
        rest = port.read(100_000)  # ... or what came before the time ran out, short of the size
        assert rest == b'"}\n'
        port.timeout = None
        port.write(b"H\n")
        port.flush()
        assert port.out_waiting == 0
        assert json.loads(port.readline()) == {"ev": "jetson", "link": "active"}  # blocks until the line


def test_reset_input_buffer_discards_what_the_client_has_not_read() -> None:
    with open_port("esp32emu://?seed=1") as port:
        read_until(port, lambda line: "t" in line)
        deadline = time.monotonic() + WAIT_S
        while port.in_waiting < 500 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert port.in_waiting >= 500
        port.reset_input_buffer()
        assert port.in_waiting < 500
        # what follows is the board's next line, whole: the buffered ones are gone
        assert json.loads(port.readline())["t"] > 0


def test_a_client_that_stops_reading_loses_whole_lines_counted() -> None:
    with open_port("esp32emu://?seed=1") as port:
        deadline = time.monotonic() + WAIT_S
        while port.board.state()["serial"]["tx_stall_lines"] < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert port.board.state()["serial"]["tx_stall_lines"] >= 3
        assert port.in_waiting <= INPUT_BUFFER
        kept = port.read(port.in_waiting).split(b"\n")
        assert kept[-1] == b""  # nothing torn: every line kept is whole
        assert all(json.loads(line) for line in kept[:-1])


def paced_profile(tmp_path: Path) -> str:
    path = tmp_path / "paced.toml"
    path.write_text('extends = "esp32s3-balance"\nname = "paced"\n[serial]\npace = true\n')
    return str(path)


def test_a_paced_line_blocks_a_flooding_writer_and_write_timeout_ends_it(tmp_path: Path) -> None:
    blob = b"H\n" * 20_000  # 40 kB: 3.5 s of a 115200 baud UART, far beyond what the CH343 takes at once
    with open_port(f"esp32emu://{paced_profile(tmp_path)}?telemetry_hz=0", write_timeout=0.3) as port:
        with pytest.raises(serial.SerialTimeoutException):
            port.write(blob)
        assert 0 < port.out_waiting <= OUTPUT_BUFFER
        port.reset_output_buffer()
        assert port.out_waiting == 0
        port.write_timeout = 0
        taken = port.write(blob)  # non-blocking: what fits now
        assert 0 < taken < len(blob)
        port.write_timeout = None
        port.reset_output_buffer()
        assert port.write(b"D\n") == 2  # blocking: all of it


def test_a_wrong_baud_is_garbage_both_ways_and_the_right_one_is_clean_again() -> None:
    with open_port("esp32emu://?seed=1") as port:
        read_until(port, lambda line: "t" in line)
        port.baudrate = 9600
        port.reset_input_buffer()
        garbled = [next(lines(port)) for _ in range(5)]
        assert all(isinstance(line, bytes) for line in garbled), garbled
        assert port.board.state()["serial"]["baud_mismatch"] is True
        port.baudrate = 115200
        port.reset_input_buffer()
        port.readline()  # the first may be cut where the reset fell
        assert isinstance(next(lines(port)), dict)
        assert port.board.state()["serial"]["baud_mismatch"] is False
        with pytest.raises(ValueError, match="invalid baud rate 7000000"):
            port.baudrate = 7_000_000


def test_dtr_and_rts_drive_the_auto_reset_circuit() -> None:
    with open_port("esp32emu://?telemetry_hz=0") as port:
        read_until(port, event("ready"))
        boots = port.board.state()["boots"]
        port.dtr = False
        port.rts = True  # EN held low
        port.rts = False  # released: the chip boots
        read_until(port, event("boot"))
        assert port.board.state()["boots"] == boots + 1
        read_until(port, event("ready"))


def test_ctl_access_takes_the_control_sockets_verbs_and_words() -> None:
    with open_port("esp32emu://?telemetry_hz=0") as port:
        assert port.board.ctl("fault imu_noise factor=5")["params"] == {"factor": 5.0}
        assert port.board.clear("imu_noise") is True
        port.board.hold(30)
        assert port.board.state()["robot"]["held"] is True
        port.board.stand()
        with pytest.raises(ControlRefused, match="unknown action 'stnad'"):
            port.board.ctl("stnad")
        with pytest.raises(ControlRefused, match="subscribe: the control stream is the socket's"):
            port.control("subscribe")
        port.board.send("H")
        assert json.loads(port.readline()) == {"ev": "jetson", "link": "active"}


@pytest.mark.parametrize(
    ("cmd", "fields"),
    [
        ("fault", {"name": "imu_noise", "params": {"factor": -1}}),
        ("fault", {"name": "imu_nosie"}),
        ("push", {"ns": "hard"}),
        ("hold", {"deg": 91}),
        ("rc", {"channels": {"5": 3000}}),
        ("frobnicate", {}),
        ("shutdown", {"now": True}),
    ],
)
def test_a_refused_request_says_what_the_control_socket_says(
    cmd: str, fields: dict[str, Any], board: BoardHandle
) -> None:
    with pytest.raises(ControlRefused) as socket_says:
        board.request(cmd, **fields)
    with open_port("esp32emu://?telemetry_hz=0") as port:
        with pytest.raises(ControlRefused) as port_says:
            port.control(cmd, **fields)
        assert port.board.running  # a refused shutdown stops nothing
    assert str(port_says.value) == str(socket_says.value)


def test_a_hangup_takes_the_port_away_for_its_length_and_the_open_port_is_served_again() -> None:
    with open_port("esp32emu://?seed=1") as port:
        read_until(port, lambda line: "t" in line)
        port.board.fault("hangup", ms=400)
        away = port.board.state()
        assert away["serial"]["connected"] is False
        port.reset_input_buffer()
        port.write(b"H\n")  # goes nowhere while the port is away
        deadline = time.monotonic() + WAIT_S
        while not port.board.state()["serial"]["connected"] and time.monotonic() < deadline:
            time.sleep(0.02)
        back = port.board.state()
        assert back["serial"]["connected"] is True
        # away for the fault's 400 ms of board time (the first snapshot came a moment after the fault)
        assert back["uptime_ms"] - away["uptime_ms"] >= 400 - 20
        assert back["jet"] == 0, "the H written while away never arrived (it would count for 500 ms)"
        assert isinstance(next(lines(port)), dict)


def test_a_cdc_board_reset_drops_the_port_off_the_bus_until_it_enumerates() -> None:
    with open_port("esp32emu://esp32s3-balance-cdc?telemetry_hz=0") as port:
        read_until(port, event("ready"))
        port.board.reset("software")
        assert port.board.state()["serial"]["connected"] is False
        read_until(port, event("ready"))  # the port is back and the board booted again
        assert port.board.state()["boots"] == 2


def test_cancel_read_ends_a_blocked_read_from_another_thread() -> None:
    with open_port("esp32emu://?telemetry_hz=0", timeout=None) as port:
        read_until(port, event("ready"))
        got: list[bytes] = []
        reader = threading.Thread(target=lambda: got.append(port.read(1)))
        reader.start()
        port.cancel_read()  # before or during the read: either way it returns
        reader.join(WAIT_S)
        assert not reader.is_alive() and got == [b""]
