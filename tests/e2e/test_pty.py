"""The pty transport as a Jetson sees it: open/close/reopen, no stale bursts, baud, signals."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import lines, open_port, process_cpu_seconds, tel, wait_line, wait_state

pytestmark = pytest.mark.e2e


@pytest.mark.smoke
def test_startup_prints_the_port_first_and_keeps_the_link(board: BoardHandle) -> None:
    assert os.readlink(board.link) == board.endpoints[0] == board.port
    # how soon the port line comes (the target, ≤ 300 ms) is bench_startup's to report
    assert board.startup_s is not None and board.startup_s > 0
    with open(board.link, "rb", buffering=0):
        pass


def test_reopen_fifty_times_never_wedges_and_never_delivers_stale_lines(ready_board: BoardHandle) -> None:
    b = ready_board
    for i in range(50):
        before = b.state()["t"]
        with open_port(b, timeout=0.3) as port:
            if i % 10 == 0:
                port.write(b"H\n")
            line = wait_line(port, tel(), timeout=3.0, keepalive=b"")
            # the first whole line is fresh, not one queued from before this open (board time,
            # so a loaded machine's delays do not matter; 100 ms for a line in flight at the open)
            assert line["t"] >= before - 100, (i, line["t"], before)
    assert b.proc.poll() is None


def test_no_stale_burst_after_a_long_absence(ready_board: BoardHandle) -> None:
    b = ready_board
    with open_port(b) as port:
        wait_line(port, tel())
    time.sleep(1.5)  # 75 telemetry lines are produced meanwhile and must be dropped
    with open_port(b, timeout=0.5) as port:
        t_open = b.state()["t"]
        got = [x for x in lines(port, 0.5) if isinstance(x, dict) and "st" in x]
    assert got, "telemetry resumes after reopen"
    assert all(x["t"] >= t_open - 100 for x in got), [x["t"] for x in got][:5]
    assert len(got) <= 40


def test_raw_mode_survives_reopen(ready_board: BoardHandle) -> None:
    import termios

    with open_port(ready_board):
        pass
    fd = os.open(ready_board.port, os.O_RDWR | os.O_NOCTTY)
    try:
        attrs = termios.tcgetattr(fd)
        assert attrs[3] & termios.ICANON == 0 and attrs[3] & termios.ECHO == 0
    finally:
        os.close(fd)


def test_wrong_baud_garbles_both_ways_and_right_baud_works(ready_board: BoardHandle) -> None:
    b = ready_board
    with open_port(b, baud=9600, timeout=0.3) as port:
        data = port.read(600)
        assert data, "a wrong-baud client still receives bytes (garbage)"
        assert b'{"t":' not in data
        for _ in range(5):
            port.write(b"H\nA\n")
            time.sleep(0.1)
        time.sleep(0.3)
        s = b.state()
        assert s["st"] == "DISARMED" and s["jet"] == 0
    with open_port(b, baud=115200) as port:
        port.write(b"H\nA\n")
        # At the right baud the A gets in and what comes out reads: the arming event, or a
        # telemetry line already past it (one fresh-clone run read no arming line, see issue 26).
        wait_line(port, lambda m: m.get("ev") == "arming" or m.get("st") in ("ARMING", "ARMED"))


def test_baud_change_mid_session_takes_effect(ready_board: BoardHandle) -> None:
    with open_port(ready_board) as port:
        wait_line(port, tel())
        port.baudrate = 57600
        time.sleep(0.3)
        port.reset_input_buffer()
        junk = port.read(400)
        assert b'"st"' not in junk
        port.baudrate = 115200
        time.sleep(0.3)
        port.reset_input_buffer()
        wait_line(port, tel(), timeout=2.0)


@pytest.mark.smoke
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_cleanly_and_removes_link_and_socket(start_board: BoardFactory, sig: int) -> None:
    d = start_board()
    with open_port(d) as port:
        wait_line(port, tel())
    assert os.path.exists(d.control_path) and os.path.islink(d.link)
    mode = os.stat(d.control_path).st_mode & 0o777
    assert mode == 0o600
    assert d.stop(sig) == 0
    assert not os.path.exists(d.control_path) and not os.path.lexists(d.link)


def test_client_held_open_across_shutdown_does_not_hang(board: BoardHandle) -> None:
    d = board
    port = open_port(d)
    try:
        wait_line(port, tel())
        assert d.stop() == 0
    finally:
        port.close()


def test_no_busy_loop_without_a_client(start_board: BoardFactory) -> None:
    board = start_board(watch=False)  # a stream subscriber is a client, and costs the daemon CPU
    wait_state(board, lambda s: s["cal"] == 1)
    assert board.proc is not None
    pid = board.proc.pid
    # CPU per second of board time: what the loop costs, which a crowded machine does not
    # stretch (a busy loop would take a whole core; the quiet target, ~3 %, is bench_cpu's)
    board_ms, before = board.state()["uptime_ms"], process_cpu_seconds(pid)
    time.sleep(2.0)
    used, board_s = process_cpu_seconds(pid) - before, (board.state()["uptime_ms"] - board_ms) / 1000
    assert board_s > 0 and used < 0.25 * board_s, f"{used:.2f} s of CPU in {board_s:.2f} board s, nobody connected"


def test_state_ports_follow_the_pty_a_hangup_recreates(board: BoardHandle) -> None:
    """``ports`` kept naming the first /dev/pts/N after a hangup, although the link followed the new pair."""
    d = board
    old = os.readlink(d.link)
    assert d.state()["ports"] == [d.link, old]
    d.request("fault", name="hangup", params={"ms": 1000})
    # Taken while the port is away, so the new pair cannot get the old pair's number back.
    held = [os.openpty() for _ in range(3)]
    try:
        deadline = time.monotonic() + 10
        while not os.path.lexists(d.link) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert os.path.lexists(d.link), "the port did not come back"
        # Usually a new number; under a parallel suite another test can free the old one again
        # in the meantime, and then this run cannot tell, but it still must not fail.
        new = os.readlink(d.link)
        assert d.state()["ports"] == [d.link, new]
    finally:
        for fds in held:
            for fd in fds:
                os.close(fd)


def test_second_daemon_on_the_same_control_socket_is_refused(board: BoardHandle) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "esp32emu", "--pty", "--control", board.control_path],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 2 and "in use" in out.stderr
    assert board.state()["st"] in ("CAL", "DISARMED")


def test_subscribe_streams_events_and_motor_frames(ready_board: BoardHandle) -> None:
    from esp32emu.control.client import ControlClient

    with ControlClient(ready_board.control_path) as sub, open_port(ready_board) as port:
        sub.subscribe(["event", "motor"])
        port.write(b"H\nA\n")
        kinds: dict[str, int] = {}
        armed = False
        for msg in sub.messages():
            kinds[msg["type"]] = kinds.get(msg["type"], 0) + 1
            if msg["type"] == "event" and msg["data"]["ev"] == "armed":
                armed = True
            if armed and kinds.get("motor", 0) > 30:
                break
        assert armed and kinds["motor"] > 30
        assert json.dumps(msg)


@pytest.mark.smoke
def test_port_capture_idiom_returns_and_the_board_serves_on(tmp_path: Path) -> None:
    """``PORT=$(esp32emu --pty | head -1)`` returns at once; ``ctl shutdown`` stops the board."""
    import subprocess
    import sys

    control, link = tmp_path / "c.sock", tmp_path / "esp32"
    script = (
        f"PORT=$({sys.executable} -m esp32emu --pty --control {control} --link {link} 2>/dev/null | head -1)"
        ' && echo "$PORT"'
    )
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=30)
    port = out.stdout.strip()
    try:
        assert out.returncode == 0 and port.startswith("/dev/pts/"), out
        deadline = time.monotonic() + 10
        while not os.path.exists(control):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        import serial

        with serial.Serial(port, 115200, timeout=0.3) as s:
            assert wait_line(s, tel(), timeout=3.0, keepalive=b"")
    finally:
        stop = subprocess.run(
            [sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), "shutdown"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    assert stop.returncode == 0, stop.stderr
    deadline = time.monotonic() + 10
    while os.path.exists(control) or os.path.lexists(link):
        assert time.monotonic() < deadline, "the detached daemon did not clean up on shutdown"
        time.sleep(0.05)


def _sleeps_so_far(pid: int) -> int:
    """How many times the process's main thread has gone to sleep (its loop's waits)."""
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("voluntary_ctxt_switches"))


def test_an_idle_daemon_with_a_piped_stdout_wakes_only_for_its_batches(tmp_path: Path) -> None:
    """Nobody connected, stdout a pipe whose reader stays (a harness that read the port line):
    the daemon wakes four times a second for its batches of steps. Its watch for the reader
    leaving costs no wake-up; a 50 ms poll of the pipe alone woke it 60 times in 3 s."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "esp32emu", "--pty", "--control", str(tmp_path / "c.sock")],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().startswith("/dev/pts/")
        time.sleep(1.5)  # past the start (numpy's import, the first batch)
        before = _sleeps_so_far(proc.pid)
        time.sleep(3.0)
        woke = _sleeps_so_far(proc.pid) - before
        assert woke <= 30, f"{woke} wake-ups in 3 s of idling (12 expected)"
        assert proc.poll() is None
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_sigterm_right_after_the_port_line_is_still_clean(start_board: BoardFactory) -> None:
    for _ in range(5):
        d = start_board(watch=False)  # no subscription: SIGTERM as soon after the port line as can be
        assert d.stop() == 0
        assert not os.path.exists(d.control_path) and not os.path.lexists(d.link)


@pytest.mark.smoke
def test_detached_daemon_lets_go_of_the_callers_stdio(tmp_path: Path) -> None:
    """``bash -c 'PORT=$(esp32emu --pty | head -1)' 2>&1 | cat`` returns: the daemon holds no pipe.

    ``cat`` ends only when every holder of its pipe closed it, so a detached daemon that kept
    its inherited stderr kept the whole pipeline (and any CI step capturing it) waiting until
    ``ctl shutdown``. The bound here is generous (loaded CI); the target, well under a second,
    is what the issue's pipeline is timed at by hand.
    """
    import subprocess
    import sys

    control, link, log = tmp_path / "c.sock", tmp_path / "esp32", tmp_path / "daemon.log"
    inner = (
        f"PORT=$({sys.executable} -m esp32emu --pty --control {control} --link {link} --log {log} | head -1);"
        ' echo "port=$PORT"'
    )
    try:
        out = subprocess.run(
            ["bash", "-c", f"bash -c '{inner}' 2>&1 | cat"], capture_output=True, text=True, timeout=30
        )
        assert out.returncode == 0 and "port=/dev/pts/" in out.stdout, out
        assert f"control socket {control}" in out.stdout  # stderr before detaching reached the pipe
        deadline = time.monotonic() + 10
        while not (log.exists() and "detached" in log.read_text()):
            assert time.monotonic() < deadline, "no 'detached' line in the --log file"
            time.sleep(0.05)
        pid = int(log.read_text().split("(pid ")[1].split(")")[0])
        targets = [os.readlink(f"/proc/{pid}/fd/{n}") for n in (0, 1, 2)]
        assert targets == [os.devnull, str(log), str(log)], targets
    finally:
        subprocess.run(
            [sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), "shutdown"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    deadline = time.monotonic() + 10
    while os.path.exists(control):
        assert time.monotonic() < deadline, "the detached daemon did not stop on shutdown"
        time.sleep(0.05)


def test_help_says_where_a_detached_daemons_messages_go() -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "esp32emu", "--help"], capture_output=True, text=True, timeout=30)
    text = " ".join(out.stdout.split())
    assert "--log FILE" in text and "once detached, append the daemon's messages" in text
    assert "stdin, stdout and stderr closed" in text
