"""The plain start over the real command: the port line comes before the board is up, and
nothing a client or a signal does in that moment is lost or left behind.

Each test starts ``python -m esp32emu`` (the ``esp32emu`` command's own entry point) with the
arguments of a plain start and acts the moment the port line arrives.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from esp32emu.control.client import ControlClient
from tests.e2e.conftest import AS_NOBODY
from tests.e2e.wire import missing_lines

pytestmark = pytest.mark.e2e


def _spawn(*args: str, user: str = "root") -> subprocess.Popen[str]:
    cmd = [*(AS_NOBODY if user == "nobody" else []), sys.executable, "-m", "esp32emu", "--pty", *args]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _port_line(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("/dev/pts/"), (line, proc.stderr.read() if proc.stderr else "")
    return line.strip()


def _stop(proc: subprocess.Popen[str]) -> tuple[int, str]:
    if proc.poll() is None:
        proc.terminate()
    _, err = proc.communicate(timeout=30)
    return proc.returncode, err


@pytest.mark.smoke
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_at_the_port_line_is_a_clean_stop(tmp_path: Path, sig: signal.Signals) -> None:
    """The launch holds the stop signals back until the daemon's handlers exist: the daemon
    stops as it always does (exit 0) and removes its socket and link, three times in a row."""
    for _ in range(3):
        proc = _spawn("--control", str(tmp_path / "c.sock"), "--link", str(tmp_path / "port"))
        _port_line(proc)
        proc.send_signal(sig)
        code, err = _stop(proc)
        assert code == 0 and "Traceback" not in err, err
        assert list(tmp_path.iterdir()) == []


def _read_lines(fd: int, wanted: int) -> list[bytes]:
    buf = b""
    while buf.count(b"\n") < wanted:
        ready, _, _ = select.select([fd], [], [], 30.0)
        assert ready, f"no line in 30 s after {buf!r}"
        buf += os.read(fd, 4096)
    return buf.split(b"\n")[:wanted]


@pytest.mark.smoke
def test_a_client_at_the_port_line_is_served_from_the_boards_first_moment(tmp_path: Path) -> None:
    """A plain termios client (no flush on open) opens the port and writes a heartbeat the moment
    the port line arrives, and ``ctl state`` asks at once: the heartbeat reaches the board, the
    client is attached, and it reads whole lines, telemetry every 20 ms of board time with none
    missing. (Which tick its first line is depends on whether it opened before the daemon's pty
    transport started, which a loaded machine decides: ``test_launch`` checks that a client
    there before is attached before the first tick.)"""
    sock = str(tmp_path / "c.sock")
    proc = _spawn("--control", sock)
    try:
        port = _port_line(proc)
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"H\n")
            with ControlClient(sock, timeout=30.0) as client:
                state = client.request("state")["state"]
            assert state["serial"]["clients"] == 1 and state["serial"]["connected"] is True
            records = [json.loads(line) for line in _read_lines(fd, 5)]
        finally:
            os.close(fd)
    finally:
        code, err = _stop(proc)
    assert code == 0, err
    assert {"ev": "jetson", "link": "active"} in records  # the early heartbeat was read
    telemetry = [r["t"] for r in records if "t" in r]
    assert len(telemetry) >= 3 and missing_lines(telemetry, 20) == 0


def test_a_second_plain_start_on_a_live_socket_is_refused_as_before(tmp_path: Path) -> None:
    """Its claim fails, is given back, and the whole command line reports it: exit 2, nothing
    on stdout, and the first daemon keeps its socket and answers."""
    sock = str(tmp_path / "c.sock")
    first = _spawn("--control", sock)
    try:
        _port_line(first)
        second = subprocess.run(
            [sys.executable, "-m", "esp32emu", "--pty", "--control", sock, "--link", str(tmp_path / "port")],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert second.returncode == 2 and second.stdout == "", second
        assert "in use by a running esp32emu" in second.stderr and "Traceback" not in second.stderr
        assert not (tmp_path / "port").exists()  # the refused start made no link
        with ControlClient(sock, timeout=30.0) as client:
            assert client.request("state")["ok"] is True
    finally:
        code, err = _stop(first)
    assert code == 0, err


def test_a_plain_start_link_at_a_users_file_is_refused_and_the_file_kept(tmp_path: Path) -> None:
    users = tmp_path / "port"
    users.write_text("not esp32emu's\n")
    res = subprocess.run(
        [sys.executable, "-m", "esp32emu", "--pty", "--control", str(tmp_path / "c.sock"), "--link", str(users)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2 and res.stdout == "" and "esp32emu did not make it" in res.stderr, res
    assert users.read_text() == "not esp32emu's\n" and sorted(p.name for p in tmp_path.iterdir()) == ["port"]


def test_a_plain_start_as_an_unprivileged_user(shared_dir: Path) -> None:
    """As ``nobody``: the socket is the user's own (mode 0600), its ``ctl`` reaches the board,
    and a client of the same user opening at the port line reads telemetry."""
    sock = shared_dir / "c.sock"
    proc = _spawn("--control", str(sock), "--link", str(shared_dir / "port"), user="nobody")
    try:
        port = _port_line(proc)
        st = sock.lstat()
        assert st.st_uid != 0 and (st.st_mode & 0o777) == 0o600
        reader = subprocess.run(
            [*AS_NOBODY, sys.executable, "-c",
             "import os, select, sys; fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY); buf = b''\n"
             "while buf.count(b'\\n') < 3 and select.select([fd], [], [], 30)[0]: buf += os.read(fd, 4096)\n"
             "print(buf.split(b'\\n')[1].decode())", str(shared_dir / "port")],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert reader.returncode == 0, reader.stderr
        assert json.loads(reader.stdout)["st"] in {"BOOT", "CAL", "DISARMED"}
        assert os.readlink(shared_dir / "port") == port
        state = subprocess.run(
            [*AS_NOBODY, sys.executable, "-m", "esp32emu", "ctl", "--control", str(sock), "state"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert state.returncode == 0 and "st" in json.loads(state.stdout), state
    finally:
        code, err = _stop(proc)
    assert code == 0, err
    assert sorted(p.name for p in shared_dir.iterdir()) == []
