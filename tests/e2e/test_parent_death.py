"""A board started by esp32emu's own harnesses dies with the process that started it.

``esp32emu scenario`` and the pytest plugin (through :class:`~esp32emu.testing.BoardHandle`)
run the board daemon as a child process. When that parent is killed outright (``kill -9``: a CI
job cancelled, an OOM kill) nothing of it runs to stop the child, and the daemon, whose stdout
reader had just gone away, took that for ``PORT=$(esp32emu --pty | head -1)`` and detached:
it served on for good, with its temp directory, socket and link. Here the parent is killed with
SIGKILL and the board process must be gone, and its temp directory, socket and link removed,
within a generous timeout. A user's own ``esp32emu --pty | head -1`` still detaches.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from esp32emu.record import read_recording
from tests.e2e.test_tap import Echo, echo  # noqa: F401 - the fixture

pytestmark = pytest.mark.e2e

#: How long a board may take to notice its parent is gone and clean up (a loaded machine is slow).
GONE_TIMEOUT_S = 60.0

SLOW_SCENARIO = """\
[scenario]
name = "slow"
timeout_s = 3600

[[step]]
expect = { event = "ready" }
within = 60000

[[step]]
wait = 3000000
"""


def _proc(pid: int, name: str) -> bytes | None:
    """``/proc/PID/NAME``, or None once the process is gone."""
    try:
        with open(f"/proc/{pid}/{name}", "rb") as f:
            return f.read()
    except OSError:
        return None


def _stat_fields(pid: int) -> list[bytes]:
    """``state ppid ...`` of ``/proc/PID/stat`` (after the command name, which may hold spaces)."""
    stat = _proc(pid, "stat")
    return stat.rsplit(b")", 1)[1].split() if stat else []


def _gone(pid: int) -> bool:
    """The process exited (a zombie nobody reaped yet counts: it has done all it will do)."""
    fields = _stat_fields(pid)
    return not fields or fields[0] == b"Z"


def _pids() -> list[int]:
    return [int(entry) for entry in os.listdir("/proc") if entry.isdigit()]


def _argv(pid: int) -> list[str]:
    return (_proc(pid, "cmdline") or b"").decode(errors="replace").split("\0")


def _serving(control: str) -> list[int]:
    """Live processes with ``control`` on their command line: the board, detached or not."""
    return [pid for pid in _pids() if control in _argv(pid) and not _gone(pid)]


def _board_of(parent: int, timeout: float = 60.0) -> tuple[int, str]:
    """The board daemon ``parent`` started, and the ``--control`` path on its command line."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in _pids():
            fields, argv = _stat_fields(pid), _argv(pid)
            if len(fields) > 1 and int(fields[1]) == parent and "--pty" in argv and "--control" in argv:
                return pid, argv[argv.index("--control") + 1]
        time.sleep(0.05)
    raise AssertionError(f"process {parent} started no board daemon within {timeout:g} s")


def _wait_until(what: str, check: object, timeout: float = GONE_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not check():  # type: ignore[operator]
        assert time.monotonic() < deadline, f"after {timeout:g} s: {what}"
        time.sleep(0.05)


@contextlib.contextmanager
def _reaped(control: str) -> Iterator[None]:
    """Whatever the outcome, no board this test started outlives it (each killed by its pid)."""
    try:
        yield
    finally:
        for pid in _serving(control):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(os.path.dirname(control), ignore_errors=True)


def _wait_line(proc: subprocess.Popen[str], needle: str, timeout: float = 60.0) -> str:
    assert proc.stdout is not None
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if needle in line:
            return line
    raise AssertionError(f"no {needle!r} in the output:\n{''.join(seen)}")


def _assert_board_cleaned_up(control: str, *paths: str) -> None:
    workdir = os.path.dirname(control)
    _wait_until(f"a board daemon still runs: {_serving(control)}", lambda: not _serving(control))
    _wait_until(f"temp directory {workdir} still there: {os.listdir(workdir) if os.path.isdir(workdir) else ''}",
                lambda: not os.path.lexists(workdir), timeout=10.0)  # fmt: skip
    left = [p for p in (control, *paths) if os.path.lexists(p)]
    assert not left, f"left behind: {left}"


def test_kill_9_of_esp32emu_scenario_takes_its_board_and_temp_dir_along(tmp_path: Path) -> None:
    sc = tmp_path / "slow.toml"
    sc.write_text(SLOW_SCENARIO)
    link = tmp_path / "esp32"
    runner = subprocess.Popen(
        [sys.executable, "-m", "esp32emu", "scenario", "--link", str(link), str(sc)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        _, control = _board_of(runner.pid)
        with _reaped(control):
            _wait_line(runner, "PASS  #1")  # the board is up and serving
            assert os.path.exists(control) and os.path.islink(link)
            runner.kill()
            runner.wait(timeout=30)
            _assert_board_cleaned_up(control, str(link))
    finally:
        if runner.poll() is None:
            runner.kill()
        runner.wait(timeout=30)
        if runner.stdout is not None:
            runner.stdout.close()


PLUGIN_TEST = """\
import os


def test_holds_the_board(esp32emu):
    esp32emu.wait_for("ready", timeout=60)
    with open(os.environ["BOARD_INFO"] + ".tmp", "w") as f:
        f.write(f"{esp32emu.proc.pid} {esp32emu.control_path} {esp32emu.link}")
    os.rename(os.environ["BOARD_INFO"] + ".tmp", os.environ["BOARD_INFO"])
    import time
    time.sleep(3600)
"""


def test_kill_9_of_a_pytest_run_takes_the_fixture_board_and_temp_dir_along(tmp_path: Path) -> None:
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_board.py").write_text(textwrap.dedent(PLUGIN_TEST))
    info = tmp_path / "board.info"
    env = dict(os.environ, BOARD_INFO=str(info))
    env.pop("PYTEST_ADDOPTS", None)
    run = subprocess.Popen(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", str(project)],
        cwd=project,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_until("the test never reported its board", info.exists, timeout=120.0)
        pid_text, control, link = info.read_text().split()
        pid = int(pid_text)
        with _reaped(control):
            assert not _gone(pid) and os.path.exists(control)
            run.kill()
            run.wait(timeout=30)
            _assert_board_cleaned_up(control, link)
    finally:
        if run.poll() is None:
            run.kill()
        run.wait(timeout=30)


def test_a_users_own_daemon_piped_to_head_still_detaches(tmp_path: Path) -> None:
    """No parent watching: ``PORT=$(esp32emu --pty | head -1)`` keeps serving after ``head`` left."""
    control = tmp_path / "c.sock"
    out = subprocess.run(
        ["bash", "-c", f"{sys.executable} -m esp32emu --pty --control {control} | head -1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.stdout.startswith("/dev/pts/"), out
    try:
        _wait_until("the detached daemon's control socket", control.exists, timeout=30.0)
        state = subprocess.run(
            [sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), "state"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert state.returncode == 0 and '"st"' in state.stdout, state
    finally:
        subprocess.run(
            [sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), "shutdown"],
            capture_output=True,
            timeout=60,
        )
    _wait_until("the detached daemon removed its socket at shutdown", lambda: not control.exists(), timeout=30.0)


TAP_PARENT = """\
import subprocess, sys, time
tap = subprocess.Popen(
    [sys.executable, "-m", "esp32emu", "tap", "--exit-with-parent", "--port", sys.argv[1], "--pty",
     "--link", sys.argv[2], "--record", sys.argv[3]],
    stdout=subprocess.PIPE,
)
print(tap.pid, tap.stdout.readline().decode().strip(), flush=True)
time.sleep(3600)
"""


def test_kill_9_of_the_parent_of_a_tap_with_exit_with_parent_stops_the_tap(tmp_path: Path, echo: Echo) -> None:  # noqa: F811
    link, record = tmp_path / "jetson", tmp_path / "rec.jsonl"
    parent = subprocess.Popen(
        [sys.executable, "-c", TAP_PARENT, echo.path, str(link), str(record)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    try:
        pid_text, pty = parent.stdout.readline().split()
        pid = int(pid_text)
        try:
            assert pty.startswith("/dev/pts/") and os.path.islink(link)
            parent.kill()
            parent.wait(timeout=30)
            _wait_until(f"tap {pid} still runs", lambda: _gone(pid))
            assert not os.path.lexists(link)
            controls = [r.data for r in read_recording(str(record)) if r.stream == "control"]
            assert controls[-1]["state"] == "stopped", controls
        finally:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.wait(timeout=30)
        parent.stdout.close()


DAEMON_PARENT = """\
import subprocess, sys, time
board = subprocess.Popen(
    [sys.executable, "-m", "esp32emu", "--pty", "--exit-with-parent", "--workdir", sys.argv[1],
     "--control", sys.argv[1] + "/c.sock", "--link", sys.argv[1] + "/esp32"],
    stdout=subprocess.PIPE,
)
print(board.pid, board.stdout.readline().decode().strip(), flush=True)
time.sleep(3600)
"""


def test_a_workdir_holding_anything_else_is_left_where_it_was(tmp_path: Path) -> None:
    workdir = tmp_path / "board"
    workdir.mkdir()
    (workdir / "notes.txt").write_text("mine\n")
    control = str(workdir / "c.sock")
    parent = subprocess.Popen([sys.executable, "-c", DAEMON_PARENT, str(workdir)], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    with _reaped(control):
        try:
            assert parent.stdout.readline().split()[1].startswith("/dev/pts/")
            parent.kill()
            parent.wait(timeout=30)
            _wait_until(f"a board daemon still runs: {_serving(control)}", lambda: not _serving(control))
            assert sorted(os.listdir(workdir)) == ["notes.txt"]  # its socket and link gone, the rest kept
        finally:
            if parent.poll() is None:
                parent.kill()
            parent.wait(timeout=30)
            parent.stdout.close()


def test_workdir_without_exit_with_parent_is_a_usage_error(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "esp32emu", "--pty", "--workdir", str(tmp_path), "--control", str(tmp_path / "c")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "usage:" in out.stderr and "--exit-with-parent" in out.stderr
    assert os.listdir(tmp_path) == []
