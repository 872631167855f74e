"""Clients nobody here wrote, against the real daemon: the port behaves like /dev/esp32 for all.

A plain C termios program (what a C++ ROS node does: no flush on open), socat, pyserial (which
flushes on open) and a raw ``os.open``. For each: the arm/drive/e-stop session, a reopen that
must not deliver lines from before it opened, a stall that must lose whole lines only (and
count them), and a wrong baud that garbles the line, leaves the board safe and is named on the
daemon's stderr and in ``ctl state``.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from tests.e2e.clients import build_termios_client, json_lines, need, read_stderr, run_c
from tests.e2e.daemon import Daemon, ev, tel, wait_line

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def cclient(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_termios_client(tmp_path_factory.mktemp("cc"))


@pytest.fixture
def rboard(tmp_path: Path) -> Iterator[Daemon]:
    d = Daemon(tmp_path)
    d.wait_state(lambda s: s["cal"] == 1)
    yield d
    d.stop()


def session_steps() -> list[str]:
    beat = ["w:H", "r:150"]
    return ["w:H", "w:A", "r:150", *beat * 5, "w:C200,0", "r:150", "w:E", "r:150", "w:Z", "r:150", "w:D", "r:300"]


def check_session(objs: list[dict[str, object]]) -> None:
    evs = [o["ev"] for o in objs if "ev" in o]
    for name in ("arming", "armed", "estop", "estop_cleared"):
        assert name in evs, evs
    assert evs.index("arming") < evs.index("armed") < evs.index("estop") < evs.index("estop_cleared")
    tels = [o for o in objs if "st" in o]
    t_arming = next(o["t"] for o in tels if o["st"] == "ARMING")
    t_armed = next(o["t"] for o in tels if o["st"] == "ARMED")
    assert isinstance(t_arming, int) and isinstance(t_armed, int)
    assert 400 <= t_armed - t_arming <= 650  # the 500 ms hold, in board time


# ====================================================================== the session
def test_c_termios_client_session(rboard: Daemon, cclient: str) -> None:
    out = run_c(cclient, rboard.link, 115200, *session_steps())
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    check_session(objs)


def test_socat_session(rboard: Daemon) -> None:
    socat = need("socat")
    proc = subprocess.Popen(
        [socat, "STDIO", f"{rboard.link},raw,echo=0,b115200"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdin is not None
    try:
        for step in session_steps():
            if step.startswith("w:"):
                proc.stdin.write(step[2:].encode() + b"\n")
                proc.stdin.flush()
            else:
                time.sleep(float(step[2:]) / 1000)
    finally:
        proc.terminate()  # socat keeps reading a tty after its stdin ends
        out, _ = proc.communicate(timeout=10)
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    check_session(objs)


def test_pyserial_session_with_cr_line_endings(rboard: Daemon) -> None:
    """Enter in a terminal program sends CR: the board takes it as a line ending."""
    with rboard.open() as port:
        port.write(b"H\rA\r")
        wait_line(port, ev("arming"), keepalive=b"H\r")
        wait_line(port, ev("armed"), keepalive=b"H\r")
        port.write(b"C100,0\r\nE\r")
        wait_line(port, ev("estop"), keepalive=b"H\r")
        port.write(b"Z\r")
        wait_line(port, ev("estop_cleared"), keepalive=b"H\r")
    assert rboard.state()["serial"]["rx_bytes"] > 0


# ====================================================================== no stale lines
def test_c_client_reopening_gets_no_stale_lines(rboard: Daemon, cclient: str) -> None:
    """E and Z replies left unread by a closing client never reach the next opener."""
    run_c(cclient, rboard.link, 115200, "w:H", "w:E", "w:Z", "s:300")  # reads nothing
    assert rboard.state()["es"] == 0  # the commands did arrive (E then Z)
    time.sleep(1.0)
    t_open = rboard.state()["t"]
    out = run_c(cclient, rboard.link, 115200, "r:300")
    objs, bad = json_lines(out)
    assert not bad
    assert not [o for o in objs if o.get("ev") in ("estop", "estop_cleared", "jetson")], objs[:5]
    assert objs and all(o["t"] >= t_open - 30 for o in objs if "t" in o), [o.get("t") for o in objs][:5]


def test_socat_writer_then_reader_gets_no_stale_lines(rboard: Daemon) -> None:
    socat = need("socat")
    subprocess.run(
        [socat, "-u", "STDIN", f"{rboard.link},raw,echo=0,b115200"], input=b"E\nZ\n", timeout=20, check=True
    )  # fmt: skip
    time.sleep(0.5)
    reader = subprocess.Popen([socat, "-u", f"{rboard.link},raw,echo=0,b115200", "STDOUT"], stdout=subprocess.PIPE)
    time.sleep(0.5)
    reader.terminate()
    out, _ = reader.communicate(timeout=10)
    objs, _ = json_lines(out)
    assert objs and not [o for o in objs if o.get("ev") in ("estop", "estop_cleared")], objs[:5]


def test_raw_open_after_a_pyserial_session_sees_nothing_from_before(rboard: Daemon) -> None:
    with rboard.open() as port:
        port.write(b"E\nZ\n")
        time.sleep(0.3)  # replies and telemetry pile up unread
    time.sleep(1.0)
    fd = os.open(rboard.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        try:
            waiting = os.read(fd, 65536)
        except BlockingIOError:
            waiting = b""
    finally:
        os.close(fd)
    assert waiting == b""


def test_short_seeded_reopen_stress(rboard: Daemon) -> None:
    """The by-hand stress (stress/reopen_cycles.py), short: stale and torn lines, fds, RSS."""
    from stress._rig import Rig
    from stress.reopen_cycles import run

    rig = Rig.__new__(Rig)  # reuse this test's daemon
    rig.proc, rig.port, rig.control = rboard.proc, rboard.port, rboard.control
    rep = run(80, seed=7, rig=rig, gaps_ms=(0.0, 300.0))
    assert rep.raw_sessions > 20 and rep.pyserial_sessions > 20
    assert rep.torn_lines == 0
    # stale bytes are only possible when a client reopens before the daemon has seen the
    # last close (a millisecond or two on an idle machine); after a real pause there are none
    assert "after_300ms" not in rep.by_gap, rep.by_gap
    assert rep.fds[-1] <= rep.fds[0] + 1


# ====================================================================== whole lines only
def test_c_client_stalling_then_reading_sees_only_whole_lines(rboard: Daemon, cclient: str) -> None:
    before = rboard.state()["serial"]
    out = run_c(cclient, rboard.link, 115200, "r:100", "s:5000", "r:800")
    after = rboard.state()["serial"]
    objs, bad = json_lines(out)
    assert not bad, bad[:3]
    assert len(objs) > 50
    dropped = after["tx_stall_lines"] - before["tx_stall_lines"]
    assert dropped > 0, "5 s of telemetry overflow the pty: lines are dropped, whole, and counted"
    assert after["tx_overflow_lines"] - before["tx_overflow_lines"] == dropped


@pytest.mark.parametrize("pace", [False, True])
def test_slow_reader_loses_whole_lines_counted_exactly(pace: bool) -> None:
    from stress.slow_reader import run

    rep = run(5.0, pace=pace, chunk=128, quiet_s=2.0)  # ~1.3 KB/s against ~8 KB/s of telemetry
    assert rep.torn == 0
    assert rep.stall_dropped > 0
    assert rep.released == rep.received + rep.stall_dropped, rep


# ====================================================================== wrong baud
def test_c_client_at_the_wrong_baud_garbage_safe_board_and_named(rboard: Daemon, cclient: str) -> None:
    read_stderr(rboard.proc)
    steps = ["r:200"] + ["w:H", "w:A", "r:100"] * 5
    out = run_c(cclient, rboard.link, 9600, *steps)
    if out.startswith(b'{"t":'):  # a line sent between the client's open() and its tcsetattr(): old baud
        out = out.split(b"\n", 1)[1] if b"\n" in out else b""
    assert out and b'{"t":' not in out  # garbage, as on a real UART
    s = rboard.state()
    assert s["st"] == "DISARMED" and s["jet"] == 0  # nothing the garbage said was obeyed
    assert s["serial"]["last_client_baud"] == 9600 and s["serial"]["baud_mismatch"] is True
    deadline = time.monotonic() + 5
    err = ""
    while "9600" not in err and time.monotonic() < deadline:
        err += read_stderr(rboard.proc)
        time.sleep(0.05)
    notes = [line for line in err.splitlines() if "9600" in line]
    assert len(notes) == 1 and "115200" in notes[0], err  # once per change, naming both
    with rboard.open() as port:  # the right baud fixes it
        port.write(b"H\nA\n")
        wait_line(port, ev("arming"))
    assert rboard.state()["serial"]["baud_mismatch"] is False


# ====================================================================== several transports
def test_a_tcp_client_coming_and_going_never_silences_the_pty_client(tmp_path: Path) -> None:
    import socket

    d = Daemon(tmp_path, "--tcp", "127.0.0.1:0")
    try:
        assert d.proc.stdout is not None
        url = d.proc.stdout.readline().strip()
        host, port_no = url.removeprefix("socket://").rsplit(":", 1)
        d.wait_state(lambda s: s["cal"] == 1)
        with serial.Serial(d.link, 115200, timeout=0.1) as pty_client:

            def rate() -> int:
                pty_client.reset_input_buffer()
                end = time.monotonic() + 1.0
                n = 0
                while time.monotonic() < end:
                    n += len(pty_client.read(4096))
                return n

            before = rate()
            socket.create_connection((host, int(port_no)), timeout=5).close()
            time.sleep(0.2)
            after = rate()
            assert before > 2000 and after > before / 2, (before, after)
            # both at once: each gets the board's lines, each one's commands count
            with serial.serial_for_url(url, timeout=0.2) as tcp_client:
                tcp_client.write(b"H\n")
                wait_line(tcp_client, tel(jet=1), keepalive=b"H\n")
                pty_client.write(b"E\n")
                wait_line(tcp_client, ev("estop"), keepalive=b"")
                wait_line(pty_client, tel(es=1), keepalive=b"")
            assert rate() > 2000
    finally:
        d.stop()


# ====================================================================== partial line, echo
def test_partial_line_outlives_a_client_unless_the_profile_clears_it(tmp_path: Path) -> None:
    profile = tmp_path / "clear.toml"
    profile.write_text('name = "c"\nversion = 1\nextends = "esp32s3-balance"\n[serial]\nclear_partial_on_open = true\n')
    for name, args, arms in (("keep", (), True), ("clear", ("--profile", str(profile)), False)):
        (tmp_path / name).mkdir()
        d = Daemon(tmp_path / name, *args)
        try:
            d.wait_state(lambda s: s["cal"] == 1)
            fd = os.open(d.port, os.O_RDWR | os.O_NOCTTY)
            os.write(fd, b"H\nA")  # half a command, then the session ends
            time.sleep(0.2)
            os.close(fd)
            time.sleep(0.2)
            fd = os.open(d.port, os.O_RDWR | os.O_NOCTTY)
            os.write(fd, b"\n")
            time.sleep(0.3)
            os.close(fd)
            assert (d.state()["st"] in ("ARMING", "ARMED")) is arms
        finally:
            d.stop()


def test_echo_left_on_is_answered_but_err_events_are_rate_limited(rboard: Daemon) -> None:
    """``stty sane; cat`` on the port: the tty echoes every board line back as a command."""
    from esp32emu.control.client import ControlClient

    with ControlClient(rboard.control) as sub:
        sub.request("subscribe", streams=["event"])
        tty = open(rboard.port, "rb")  # noqa: SIM115 - the shell's stdin for as long as it runs
        cat = subprocess.Popen(["sh", "-c", "stty sane; exec cat >/dev/null"], stdin=tty)
        tty.close()
        try:
            t_end = time.monotonic() + 3.0
            errs: list[dict[str, object]] = []
            sock = sub.sock
            buf = b""
            while time.monotonic() < t_end:
                if select.select([sock], [], [], 0.1)[0]:
                    buf += sock.recv(65536)
                *done, buf = buf.split(b"\n")
                for raw in done:
                    if b'"err"' in raw:
                        msg = json.loads(raw)
                        if msg.get("type") == "event" and msg["data"].get("ev") == "err":
                            errs.append(msg["data"])
        finally:
            cat.terminate()
            cat.wait(timeout=10)
    plain = [e for e in errs if "suppressed" not in e]
    summaries = [e for e in errs if "suppressed" in e]
    assert len(plain) <= 20 * 4, len(plain)  # serial.err_max_per_s = 20 by default
    assert summaries and all(isinstance(e["suppressed"], int) and e["suppressed"] > 0 for e in summaries)
    assert rboard.state()["serial"]["err_suppressed"] >= sum(int(str(e["suppressed"])) for e in summaries)
    assert rboard.proc.poll() is None


# ====================================================================== asyncio, URLs
def test_pyserial_asyncio_session(rboard: Daemon) -> None:
    import asyncio
    import json as _json

    import serial_asyncio

    async def session() -> list[str]:
        reader, writer = await serial_asyncio.open_serial_connection(url=rboard.link, baudrate=115200)
        seen: list[str] = []
        try:
            writer.write(b"H\nA\n")
            deadline = time.monotonic() + 5
            while "armed" not in seen and time.monotonic() < deadline:
                line = await asyncio.wait_for(reader.readline(), 2)
                obj = _json.loads(line)
                if "ev" in obj:
                    seen.append(obj["ev"])
                else:
                    writer.write(b"H\n")
            writer.write(b"E\n")
            while "estop" not in seen and time.monotonic() < deadline:
                obj = _json.loads(await asyncio.wait_for(reader.readline(), 2))
                seen.append(obj.get("ev", ""))
        finally:
            writer.close()
        return seen

    seen = asyncio.run(session())
    assert seen.index("arming") < seen.index("armed") < seen.index("estop")


@pytest.mark.parametrize("scheme", ["socket", "rfc2217"])
def test_pyserial_url_clients_beside_the_pty(tmp_path: Path, scheme: str) -> None:
    flag = "--tcp" if scheme == "socket" else "--rfc2217"
    d = Daemon(tmp_path, flag, "127.0.0.1:0")
    try:
        assert d.proc.stdout is not None
        url = d.proc.stdout.readline().strip()
        assert url.startswith(f"{scheme}://")
        d.wait_state(lambda s: s["cal"] == 1)
        with serial.serial_for_url(url, baudrate=115200, timeout=0.2) as net, d.open() as local:
            net.write(b"H\rA\r")
            wait_line(net, ev("armed"), keepalive=b"H\n")
            wait_line(local, tel(st="ARMED"), keepalive=b"")  # the pty client sees it too
            local.write(b"E\n")
            wait_line(net, ev("estop"), keepalive=b"")
    finally:
        d.stop()
