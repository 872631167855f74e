"""The pytest plugin, used as a client project would: fixtures, handle API, leak checks, xdist.

The first tests use the fixtures directly (the plugin is loaded by its ``pytest11`` entry
point in this venv too). The others write a throwaway client project into a tmp dir with no
conftest and run pytest on it in a subprocess, because "installing esp32emu is all a
client project does" is only shown by a project that does nothing else.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError
from esp32emu.testing import BoardHandle, MotorFrame, WaitTimeout

pytestmark = pytest.mark.e2e


# ---------------------------------------------------------------------- the fixtures in-process
@pytest.mark.smoke
def test_fixture_arms_over_the_pty(esp32emu: BoardHandle) -> None:
    assert esp32emu.port.startswith("/dev/pts/")
    with esp32emu.serial() as ser:
        assert ser.baudrate == 115200
        esp32emu.wait_for("ready", timeout=15)
        ser.write(b"H\nA\n")
        ev = esp32emu.wait_for("armed", timeout=5, src="jetson")
        assert ev == {"ev": "armed", "src": "jetson"}
        assert esp32emu.state()["st"] == "ARMED"
        # the Jetson reads JSON telemetry on the same port
        line = json.loads(ser.readline())
        assert "st" in line or "ev" in line
        ser.write(b"D\n")
    esp32emu.wait_for("disarmed", timeout=5, why="cmd")
    esp32emu.wait_for(lambda b: b.motor_frames and b.motor_frames[-1][1:] == (0, 0), timeout=2)
    assert isinstance(esp32emu.motor_frames[-1], MotorFrame)


def test_fixture_faults_rc_and_supports(esp32emu: BoardHandle) -> None:
    esp32emu.rc(up=True, ch5=988, ch6=2012)
    esp32emu.wait_for("rc", link="live", timeout=5)
    esp32emu.wait_for("ready", timeout=15)
    esp32emu.rc(ch5=2000)
    esp32emu.wait_for("armed", src="rc", timeout=5)
    assert esp32emu.fault("rc_loss") == {}
    esp32emu.wait_for("disarmed", why="rc_failsafe", timeout=5)
    assert esp32emu.clear("rc_loss") is True
    esp32emu.hold(0.0)
    esp32emu.push(1.0)
    esp32emu.release()
    # the control stream is read by the handle's thread: the reply can beat the stream message
    esp32emu.wait_for(lambda b: b.control_log and b.control_log[-1].get("action") == "release", timeout=5)
    actions = [c.get("action") for c in esp32emu.control_log]
    assert actions[:2] == ["rc", "rc"] and "fault" in actions and "push" in actions


def test_wait_for_failure_names_what_and_shows_last_events(esp32emu: BoardHandle) -> None:
    esp32emu.wait_for("ready", timeout=15)
    with pytest.raises(WaitTimeout) as info:
        esp32emu.wait_for("armed", timeout=0.3, src="rc")
    msg = str(info.value)
    assert "timed out after 0.3 s waiting for event \"armed src='rc'\"" in msg
    assert "last events" in msg and "ready" in msg
    assert "last telemetry: st=DISARMED" in msg
    # the window it searched: the events after the consumed 'ready', since the board booted
    n = len(esp32emu.events)
    assert f"searched: no new events: {n} received since the board booted; events #1..#{n} were consumed" in msg
    with pytest.raises(WaitTimeout, match="predicate never_true") as info:

        def never_true(board: BoardHandle) -> bool:
            return False

        esp32emu.wait_for(never_true, timeout=0.2)
    assert re.search(r"searched: polled the predicate from board uptime ~\d+ ms to ~\d+ ms", str(info.value))
    fresh = BoardHandle(seed=6).start()
    try:
        with pytest.raises(WaitTimeout) as info:
            fresh.wait_for("armed", timeout=0.2)
        searched = r"searched: events #1\.\.#\d+ of \d+ received since the board booted \(board 0 ms"
        assert re.search(searched, str(info.value))
    finally:
        fresh.close()


class _LateHandle(BoardHandle):
    """A handle that subscribes only once the board has calibrated, as on a loaded machine.

    It asks the daemon's state on a connection of its own until ``cal`` is 1 (about 1 s on a
    quiet machine, much more on a crowded one), and subscribes after that.
    """

    def _read_endpoints(self, count: int) -> list[str]:
        endpoints = super()._read_endpoints(count)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            with contextlib.suppress(ControlError), ControlClient(self.control_path) as probe:
                if probe.request("state")["state"]["cal"] == 1:
                    return endpoints
            time.sleep(0.05)
        raise AssertionError("the board never calibrated")


@pytest.mark.smoke
def test_wait_for_timeouts_count_board_time_so_a_starved_board_is_not_a_failure() -> None:
    """A board that gets no CPU for 2.5 s (SIGSTOP: the extreme of a loaded machine) and then
    catches up still meets a 1 s ``wait_for``: the event is 500 ms of *board* time away."""
    import signal
    import threading

    with BoardHandle(seed=9) as board:
        board.wait_for("ready", timeout=30)
        assert board.proc is not None
        for _ in range(3):  # a machine so slow that 500 ms pass before the SIGSTOP: try again
            board.send("H")
            board.wait_for("jetson", link="active", timeout=10)
            os.kill(board.proc.pid, signal.SIGSTOP)
            time.sleep(0.1)
            if not board.events_named("jetson") or board.events_named("jetson")[-1]["link"] == "active":
                break
            os.kill(board.proc.pid, signal.SIGCONT)
        else:
            raise AssertionError("could not stop the board within 500 ms of a heartbeat")
        resumed = threading.Event()

        def resume(pid: int) -> None:
            resumed.set()  # before the signal: the board can say nothing until after it
            os.kill(pid, signal.SIGCONT)

        timer = threading.Timer(2.5, resume, (board.proc.pid,))
        timer.start()
        try:
            assert board.wait_for("jetson", link="lost", timeout=1.0) == {"ev": "jetson", "link": "lost"}
            assert resumed.is_set()  # it really waited out the stop, past the 1 s
        finally:
            timer.join()


def test_a_handle_that_connects_late_still_sees_boot_and_ready() -> None:
    with _LateHandle(seed=8) as board:
        assert board.start_state["cal"] == 1  # really late: calibration was over at subscribe
        assert board.wait_for("ready", timeout=0.5) == {"ev": "ready"}
        assert board.events[0]["ev"] == "boot" and board.event_times[0] == 0
        assert board.history_lost == 0
        board.send("X")  # and the live stream follows the history without a gap
        assert board.wait_for("err", timeout=5)["why"] == "unknown_cmd"
        assert [e["ev"] for e in board.events].count("ready") == 1


def test_wait_for_consumes_like_expect(esp32emu: BoardHandle) -> None:
    esp32emu.wait_for("ready", timeout=15)
    for _ in range(2):
        esp32emu.send("H")
        esp32emu.send("A")
        esp32emu.wait_for("armed", timeout=5)
        esp32emu.hold(0.0)  # keep it upright between rounds
        esp32emu.send("D")
        esp32emu.wait_for("disarmed", timeout=5)
    assert len(esp32emu.events_named("armed")) == 2


def test_factory_other_profile_and_seed(esp32emu_factory) -> None:  # type: ignore[no-untyped-def]
    legacy = esp32emu_factory(profile="legacy-rc-only", seed=7)
    assert legacy.state()["profile"] == "legacy-rc-only"
    legacy.wait_for("ready", timeout=15)
    legacy.send("A")
    assert legacy.wait_for("arm_refused", timeout=5)["why"] == "rc_required"


@pytest.mark.esp32emu(profile="legacy-rc-only", seed=3)
def test_marker_configures_the_plain_fixture(esp32emu: BoardHandle) -> None:
    assert esp32emu.profile == "legacy-rc-only" and esp32emu.seed == 3
    assert esp32emu.state()["profile"] == "legacy-rc-only"


def test_close_removes_socket_link_and_process() -> None:
    board = BoardHandle(seed=2).start()
    paths = [board.control_path, board.link]
    assert all(os.path.lexists(p) for p in paths)
    pid = board.proc.pid if board.proc else -1
    board.close()
    assert board.returncode == 0
    assert not board.reader_alive
    assert board.leftover_paths == []
    assert not os.path.exists(board.workdir)
    assert not os.path.exists(f"/proc/{pid}") or "Z" in Path(f"/proc/{pid}/stat").read_text().split()[2]


# ---------------------------------------------------------------------- a throwaway client project
_CLIENT_TESTS = """
import serial

def test_arm_and_drive(esp32emu):
    with esp32emu.serial() as ser:
        esp32emu.wait_for("ready", timeout=20)
        ser.write(b"H\\nA\\n")
        assert esp32emu.wait_for("armed", timeout=5)["src"] == "jetson"
        for _ in range(10):
            ser.write(b"C300,0\\n")
            esp32emu.wait_for(lambda b: len(b.motor_frames) > 0, timeout=1)
        assert esp32emu.state()["st"] == "ARMED"
"""

_WRONG_TEST = """
def test_expects_rc_arming(esp32emu):
    esp32emu.wait_for("ready", timeout=20)
    esp32emu.send("A")
    esp32emu.wait_for("armed", src="rc", timeout=2)   # wrong: the Jetson armed it
"""

_LEAKY_TEST = """
import serial, threading, time
KEEP = []

def test_leaks_a_port_and_a_thread(esp32emu):
    KEEP.append(serial.Serial(esp32emu.port))          # never closed
    esp32emu.serial()                                  # never closed either
    t = threading.Thread(target=time.sleep, args=(30,), name="forgotten", daemon=True)
    t.start()
"""


def _pytest(project: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "ESP32EMU_"))}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "--rootdir", str(project), *args],
        cwd=project,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def project(tmp_path: Path) -> Path:
    """An empty client project: no conftest, no ini, only tests."""
    proj = tmp_path / "client_project"
    proj.mkdir()
    assert not (proj / "conftest.py").exists()
    return proj


@pytest.mark.smoke
def test_client_project_passes_with_only_the_fixture(project: Path) -> None:
    (project / "test_robot.py").write_text(textwrap.dedent(_CLIENT_TESTS))
    res = _pytest(project)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 passed" in res.stdout


def test_client_project_wrong_expectation_fails_readably(project: Path) -> None:
    (project / "test_wrong.py").write_text(textwrap.dedent(_WRONG_TEST))
    res = _pytest(project)
    out = res.stdout
    assert res.returncode == 1, out + res.stderr
    assert "1 failed" in out
    assert "WaitTimeout" in out
    assert "timed out after 2 s waiting for event \"armed src='rc'\"" in out
    assert "armed src=jetson" in out  # the last events show what really happened


def test_client_project_leak_fails_at_teardown(project: Path) -> None:
    (project / "test_leaky.py").write_text(textwrap.dedent(_LEAKY_TEST))
    res = _pytest(project)
    out = res.stdout
    assert res.returncode == 1, out + res.stderr
    assert "1 passed, 1 error" in out
    assert "esp32emu teardown found leaks" in out
    assert "/dev/pts/" in out and "left open" in out
    assert "thread 'forgotten' still running" in out
    assert re.search(r"serial\(\) handle on /dev/pts/\d+ opened at test_leaky.py:7 was not closed", out), out
    assert "--esp32emu-no-leak-check turns this check off" in out
    res = _pytest(project, "--esp32emu-no-leak-check")
    assert res.returncode == 0 and "1 passed" in res.stdout, res.stdout + res.stderr


def test_client_project_under_xdist_each_worker_has_its_boards(project: Path) -> None:
    body = textwrap.dedent(
        """
        import os, pytest

        @pytest.mark.parametrize("n", range(8))
        def test_board(esp32emu, n):
            esp32emu.wait_for("ready", timeout=60)
            esp32emu.send("H")
            esp32emu.send("A")
            esp32emu.wait_for("armed", timeout=20)
            with open(os.environ["OUT"], "a") as f:
                f.write(f"{os.environ.get('PYTEST_XDIST_WORKER')} {esp32emu.port} {esp32emu.control_path}\\n")
        """
    )
    (project / "test_many.py").write_text(body)
    out_file = project / "seen.txt"
    os.environ["OUT"] = str(out_file)
    try:
        res = _pytest(project, "-n", "4", timeout=600)
    finally:
        del os.environ["OUT"]
    assert res.returncode == 0, res.stdout + res.stderr
    assert "8 passed" in res.stdout
    rows = [line.split() for line in out_file.read_text().splitlines()]
    assert len(rows) == 8
    assert len({r[0] for r in rows}) > 1  # several workers really ran boards
    assert len({r[2] for r in rows}) == 8  # every board had its own control socket


def test_factory_passes_daemon_flags_tcp_endpoint(esp32emu_factory) -> None:  # type: ignore[no-untyped-def]
    import serial

    board = esp32emu_factory(seed=4, tcp="127.0.0.1:0")
    assert board.url is not None and board.url.startswith("socket://127.0.0.1:")
    board.wait_for("ready", timeout=15)
    link = serial.serial_for_url(board.url, timeout=2)
    try:
        link.write(b"H\nA\n")
        board.wait_for("armed", src="jetson", timeout=5)
        lines = [link.readline() for _ in range(60)]  # what a client on the socket read
        assert b'{"ev":"armed","src":"jetson"}\n' in lines
    finally:
        link.close()
