"""The serial line on a virtual clock: pacing, back-pressure, TX overflow, baud, client changes.

Everything here runs through the in-memory ``loop`` transport, the same interface the pty,
TCP and RFC 2217 transports implement, so no fd is opened and nothing sleeps.
"""

from __future__ import annotations

import json
from typing import Any

from esp32emu import Emulator, VirtualClock
from esp32emu.serial_link import RX_WINDOW
from esp32emu.transports.base import make_transport
from esp32emu.transports.loop import LoopPort, LoopTransport
from tests.unit.rig import profile_with

BAUD = 115200
RATE = BAUD / 10  # bytes per second on the wire


def rig(seed: int = 1, **serial: Any) -> tuple[Emulator, LoopTransport, LoopPort]:
    profile = profile_with(serial=serial) if serial else profile_with()
    emu = Emulator(profile, clock=VirtualClock(), seed=seed)
    transport = make_transport("loop", emu.serial, None)
    assert isinstance(transport, LoopTransport)
    return emu, transport, transport.open(timeout=0.2)


def json_lines(data: bytes) -> list[dict[str, Any]]:
    out = []
    for raw in data.split(b"\n"):
        try:
            msg = json.loads(raw)
        except ValueError:
            continue
        if isinstance(msg, dict):
            out.append(msg)
    return out


def flood_lines(n: int) -> list[bytes]:
    """Distinct, valid drive commands: their order is visible in the bytes."""
    return [f"C{i % 1000},{i // 1000}\n".encode() for i in range(n)]


# ====================================================================== pacing: RX
def test_a_paced_flood_is_delivered_at_baud_over_10_in_order_and_complete() -> None:
    emu, _, port = rig(pace=True)
    emu.run_for(1.2)  # calibrated
    delivered: list[tuple[int, bytes]] = []
    emu.serial.board_taps.append(lambda data: delivered.append((emu.now_us, data)))
    stream = b"".join(flood_lines(20_000))
    sent = 0
    # a client that writes whenever the CH343 accepts more (a blocking write, as on a pty)
    for _ in range(10_000):  # 10 s of board time
        room = emu.serial.rx_room()
        if room:
            port.write(stream[sent : sent + room])
            sent += min(room, len(stream) - sent)
        emu.run_for(0.001)
    got = b"".join(d for _, d in delivered)
    assert stream.startswith(got)  # nothing lost, nothing reordered
    assert sent - len(got) <= RX_WINDOW  # the rest is still in the window
    t0 = delivered[0][0]
    after_1s = sum(len(d) for t, d in delivered if t > t0 + 1_000_000)
    rate = after_1s / ((delivered[-1][0] - t0 - 1_000_000) / 1e6)
    assert abs(rate - RATE) / RATE < 0.01, rate
    assert not [e for e in emu.events() if e["ev"] == "err"]
    # the firmware acted on the last whole line it got
    last = got[: got.rindex(b"\n")].rsplit(b"\n", 1)[-1]
    spd, steer = (int(x) for x in last[1:].split(b","))
    assert emu.board.jetson_drive == (spd, steer)


def test_each_line_of_a_chunk_arrives_when_its_own_last_byte_is_through() -> None:
    emu, _, port = rig(pace=True)
    times: list[tuple[int, bytes]] = []
    emu.serial.board_taps.append(lambda data: times.append((emu.now_us, data)))
    t0 = emu.now_us
    port.write(b"H\n" * 3)
    emu.run_for(0.01)
    assert [d for _, d in times] == [b"H\n"] * 3
    for k, (t, _) in enumerate(times, 1):
        due = t0 + k * 2 * 1e6 / RATE
        assert due <= t < due + 1000  # released by the first 1 ms step after it is due


def test_back_pressure_never_accepts_more_than_the_window() -> None:
    emu, _, port = rig(pace=True)
    assert emu.serial.rx_room() == RX_WINDOW
    port.write(b"H\n" * (RX_WINDOW // 2))
    assert emu.serial.rx_room() == 0
    assert emu.serial.seconds_until_rx_room() > 0.05
    emu.run_for(0.5)
    assert emu.serial.rx_room() == RX_WINDOW


def test_unpaced_links_deliver_at_once_and_never_push_back() -> None:
    emu, _, port = rig(pace=False)
    got: list[bytes] = []
    emu.serial.board_taps.append(got.append)
    port.write(b"H\n" * 10_000)
    assert b"".join(got) == b"H\n" * 10_000
    assert emu.serial.rx_room() > 1_000_000


def test_usb_cdc_is_never_paced() -> None:
    emu, _, _ = rig(kind="usb_cdc", pace=True)
    assert not emu.serial.paced


# ====================================================================== pacing: TX
def test_tx_faster_than_the_line_drops_whole_lines_and_counts_them() -> None:
    profile = profile_with(serial={"pace": True, "baud": 9600}, telemetry={"hz": 100})
    emu = Emulator(profile, clock=VirtualClock(), seed=1)
    transport = make_transport("loop", emu.serial, None)
    assert isinstance(transport, LoopTransport)
    port = transport.open(baudrate=9600)
    emu.run_for(5.0)
    data = bytes(port._buf)
    stats = emu.state()["serial"]
    assert stats["tx_overflow_lines"] > 100 and stats["tx_overflow_bytes"] > 10_000
    # what did arrive is whole lines at the wire's pace (960 B/s), never a torn line
    assert all(line.startswith(b"{") and line.endswith(b"}") for line in data.split(b"\n")[:-1])
    assert abs(len(data) / 5.0 - 960) < 960 * 0.05 + profile.serial.tx_buffer / 5.0
    assert stats["tx_backlog"] <= profile.serial.tx_buffer


def test_default_telemetry_fits_a_paced_115200_line() -> None:
    emu, _, port = rig(pace=True)
    emu.run_for(3.0)
    assert emu.state()["serial"]["tx_overflow_lines"] == 0
    assert len([m for m in json_lines(bytes(port._buf)) if "st" in m]) >= 145


# ====================================================================== clients
def test_output_while_disconnected_is_dropped_not_queued() -> None:
    emu, transport, port = rig(pace=True)
    port.close()
    emu.run_for(1.0)
    assert emu.state()["serial"]["tx_dropped_no_client"] > 5000
    port = transport.open()
    assert port.in_waiting == 0
    first = json.loads(port.readline())
    assert first.get("t", 1000) >= 1000 and first.get("ev") != "boot"


def test_a_disconnect_discards_tx_in_flight() -> None:
    emu, transport, port = rig(pace=True)
    emu.run_for(0.021)  # a telemetry line is on the wire
    assert emu.serial.tx_backlog() > 0
    port.close()
    assert emu.serial.tx_backlog() == 0
    port = transport.open()
    assert port.readline().startswith(b"{")  # a fresh, whole line


def test_detach_by_another_transport_leaves_the_current_client_alone() -> None:
    emu, _, port = rig()
    other = make_transport("loop", emu.serial, None)
    emu.serial.detach(other.write)
    assert emu.serial.owns(port._transport.write)
    assert emu.state()["serial"]["connected"]


def test_latency_never_reorders_bytes() -> None:
    emu, _, port = rig()
    got: list[bytes] = []
    emu.serial.board_taps.append(got.append)
    emu.set_fault("serial_latency", direction="rx", ms=50)
    port.write(b"C1,0\n")
    emu.clear_fault("serial_latency")
    port.write(b"C2,0\n")
    emu.run_for(0.1)
    assert got == [b"C1,0\n", b"C2,0\n"]


# ====================================================================== baud
def test_wrong_client_baud_garbles_both_ways_and_fixing_it_mid_session_works() -> None:
    emu, _, port = rig()
    emu.run_for(1.2)
    port.baudrate = 9600
    port.reset_input_buffer()
    emu.run_for(0.5)
    junk = bytes(port._buf)
    assert junk and not json_lines(junk)
    port.write(b"H\nA\n")
    emu.run_for(0.1)
    assert emu.board.telemetry()["st"] == "DISARMED"
    assert not any(e["ev"] in ("arming", "jetson") for e in emu.events())
    port.baudrate = 115200
    port.reset_input_buffer()
    port.readline()  # the rest of a line already on the wire
    assert "st" in json.loads(port.readline())
    port.write(b"H\nA\n")
    emu.run_for(0.05)
    assert emu.board.telemetry()["st"] == "ARMING"


def test_enforce_baud_off_ignores_the_client_rate() -> None:
    _, _, port = rig(enforce_baud=False)
    port.baudrate = 9600
    port.reset_input_buffer()
    port.readline()
    assert "st" in json.loads(port.readline())


def test_usb_cdc_ignores_the_client_rate() -> None:
    emu, _, port = rig(kind="usb_cdc")
    port.baudrate = 300
    assert not emu.serial.baud_mismatch()
