"""Files that are not esp32emu's: refused at start (exit 2, untouched), never removed at exit.

esp32emu only replaces or removes what it made: the ``--link`` symlink it created (checked at
exit that it still points at its pty), a ``--control`` socket with no live server behind it,
and a ``--record`` file that is an earlier recording (or empty).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.e2e.conftest import AS_NOBODY, BoardFactory

pytestmark = pytest.mark.e2e


def _start(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "esp32emu", "--pty", "--foreground", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30)


def _refused(*args: str, user: str = "root") -> str:
    """Start a daemon that should refuse its arguments; return its stderr once it exited 2.

    One that starts serving instead is stopped at once and the test fails (rather than waiting
    for a timeout); ``user="nobody"`` runs it unprivileged, as root passes every access check.
    """
    cmd = [*(AS_NOBODY if user == "nobody" else []), sys.executable, "-m", "esp32emu", "--pty", "--foreground", *args]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.terminate()
        out, err = proc.communicate(timeout=15)
        raise AssertionError(f"the daemon started instead of refusing (stdout {out!r}, stderr {err!r})") from None
    assert proc.returncode == 2 and out == "", (proc.returncode, out, err)
    assert "Traceback" not in err, err
    return err


def _snapshot(tmp: Path) -> dict[str, str]:
    out = {}
    for p in sorted(tmp.iterdir()):
        if p.is_symlink():
            out[p.name] = f"link:{os.readlink(p)}"
        elif p.is_dir():
            out[p.name] = "dir"
        else:  # a FIFO is named, never opened: reading it would block
            out[p.name] = "fifo" if p.is_fifo() else p.read_text()
    return out


@pytest.mark.parametrize("what", ["control", "link", "record"])
@pytest.mark.parametrize("kind", ["regular file", "directory", "dangling symlink", "someone's symlink"])
def test_something_already_at_the_path_is_exit_2_and_left_untouched(what: str, kind: str, tmp_path: Path) -> None:
    target = tmp_path / ("taken.jsonl" if what == "record" else "taken")
    if kind == "regular file":
        target.write_text("my notes\n")
    elif kind == "directory":
        target.mkdir()
        (target / "inside").write_text("x")
    elif kind == "dangling symlink":
        target.symlink_to(tmp_path / "nowhere")
    else:
        (tmp_path / "mine").write_text("mine\n")
        target.symlink_to(tmp_path / "mine")
    before = _snapshot(tmp_path)
    args = (
        ["--control", str(target)]
        if what == "control"
        else ["--control", str(tmp_path / "c.sock"), f"--{what}", str(target)]
    )
    res = _start(*args)
    assert res.returncode == 2, res.stderr
    assert f"--{what} {target}" in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert res.stdout == ""
    assert _snapshot(tmp_path) == before  # nothing created, replaced or left behind (no PATH.tmpPID)


def test_a_second_daemon_with_the_same_link_is_refused_and_the_first_keeps_it(
    tmp_path: Path, start_board: BoardFactory
) -> None:
    first = start_board()
    try:
        res = _start("--control", str(tmp_path / "other.sock"), "--link", first.link)
        assert res.returncode == 2 and f"--link {first.link}" in res.stderr, res.stderr
        assert "another running esp32emu" in res.stderr and "did not make it" not in res.stderr, res.stderr
        assert os.readlink(first.link) == first.endpoints[0]
        assert not (tmp_path / "other.sock").exists()
        assert first.request("ping")["pong"] is True
    finally:
        assert first.stop() == 0
    assert not os.path.lexists(first.link) and not os.path.exists(first.control_path)


def test_paths_replaced_while_serving_survive_the_exit(start_board: BoardFactory) -> None:
    d = start_board()
    try:
        assert d.request("ping")["pong"] is True
        os.unlink(d.link)
        os.symlink("/somewhere/else", d.link)  # someone re-pointed the link
        os.unlink(d.control_path)
        Path(d.control_path).write_text("not a socket any more\n")
    finally:
        assert d.stop() == 0
    assert os.readlink(d.link) == "/somewhere/else"
    assert Path(d.control_path).read_text() == "not a socket any more\n"
    os.unlink(d.link)  # the "someone" of this test tidies up: teardown checks nothing is left
    os.unlink(d.control_path)


def test_a_stale_socket_and_a_killed_daemons_link_are_taken_over(tmp_path: Path, start_board: BoardFactory) -> None:
    control = tmp_path / "c.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(control))
    dead.close()  # a socket file with nobody behind it
    link = tmp_path / "esp32"
    link.symlink_to("/dev/pts/98765")  # a killed daemon's link: its pty is gone
    d = start_board(control=str(control), link=str(link))
    try:
        assert os.readlink(d.link) == d.endpoints[0]
        assert d.request("ping")["pong"] is True
    finally:
        assert d.stop() == 0
    assert not os.path.lexists(link) and not control.exists()


def test_a_live_control_socket_is_refused(tmp_path: Path, start_board: BoardFactory) -> None:
    d = start_board()
    try:
        res = _start("--control", d.control_path, "--link", str(tmp_path / "l2"))
        assert res.returncode == 2 and "in use by a running esp32emu" in res.stderr, res.stderr
        assert d.request("ping")["pong"] is True
        assert not os.path.lexists(tmp_path / "l2")
    finally:
        assert d.stop() == 0


@pytest.mark.parametrize("kind", ["directory", "missing directory"])
def test_a_log_that_cannot_be_written_is_exit_2_at_start(kind: str, tmp_path: Path) -> None:
    """``--log`` is opened only when the daemon detaches; a bad path must be said at start,
    on the terminal the user is looking at, not after the daemon has left it."""
    if kind == "directory":
        log, problem = tmp_path, "a directory is there, not a regular file"
    else:
        log, problem = tmp_path / "no" / "d.log", f"cannot create the file: no directory {tmp_path / 'no'}"
    res = _start("--control", str(tmp_path / "c.sock"), "--log", str(log))
    assert res.returncode == 2, res.stderr
    assert f"esp32emu: --log {log}: {problem}" in res.stderr and "Traceback" not in res.stderr
    assert res.stdout == ""  # refused before the port line


@pytest.mark.parametrize("kind", ["dangling symlink", "symlink to your file", "fifo", "character device"])
def test_a_log_that_is_not_a_regular_file_is_refused_and_left_untouched(kind: str, tmp_path: Path) -> None:
    """``--log`` is held to the rule of ``--record``: a symlink is never followed (a dangling
    one would have the daemon create its target, one to your file would have it append there),
    and nothing but a regular file is opened (a FIFO would block the open for good)."""
    log = tmp_path / "d.log"
    if kind == "dangling symlink":
        log.symlink_to(tmp_path / "target.log")
        there = f"a symlink to {tmp_path / 'target.log'}"
    elif kind == "symlink to your file":
        (tmp_path / "notes.txt").write_text("mine\n")
        log.symlink_to(tmp_path / "notes.txt")
        there = f"a symlink to {tmp_path / 'notes.txt'}"
    elif kind == "fifo":
        os.mkfifo(log)
        there = "a FIFO"
    else:
        log = Path("/dev/null")
        there = "a character device"
    before = _snapshot(tmp_path)
    err = _refused("--control", str(tmp_path / "c.sock"), "--log", str(log))
    assert f"esp32emu: --log {log}: {there} is there, not a regular file" in err, err
    assert _snapshot(tmp_path) == before  # no target created, nothing appended, no socket left


@pytest.mark.parametrize("kind", ["directory not writable", "file not writable"])
def test_a_log_the_user_may_not_write_is_refused_as_that_user(kind: str, shared_dir: Path) -> None:
    locked = shared_dir / "locked"
    locked.mkdir()
    if kind == "directory not writable":
        log, problem = locked / "d.log", f"cannot create a file in {locked}"
    else:
        log, problem = locked / "d.log", "not writable"
        log.write_text("root's log\n")
    locked.chmod(0o755)  # root's, and only root may write in it
    err = _refused("--control", str(shared_dir / "c.sock"), "--log", str(log), user="nobody")
    assert f"esp32emu: --log {log}: {problem}" in err, err
    assert sorted(p.name for p in shared_dir.iterdir()) == ["locked"]
    assert [p.name for p in locked.iterdir()] == ([] if kind == "directory not writable" else ["d.log"])


def test_a_log_that_is_your_own_regular_file_is_appended_to(tmp_path: Path) -> None:
    """Appending is not replacing: an existing log (an earlier run's, or any file you name as
    the log) keeps every byte it had, and the daemon's messages follow them."""
    log = tmp_path / "d.log"
    log.write_text("an earlier run\n")
    control = tmp_path / "c.sock"
    cmd = [sys.executable, "-m", "esp32emu", "--pty", "--control", str(control), "--log", str(log)]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert proc.stdout is not None
    assert proc.stdout.readline().startswith(b"/dev/pts/")
    proc.stdout.close()  # detach
    assert proc.wait(timeout=30) == 0
    try:
        deadline = time.monotonic() + 30
        while "detached" not in log.read_text():
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        assert log.read_text().startswith("an earlier run\nesp32emu: detached (pid ")
    finally:
        subprocess.run([sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), "shutdown"],
                       capture_output=True, timeout=30)  # fmt: skip
    deadline = time.monotonic() + 30
    while control.exists():
        assert time.monotonic() < deadline, "the detached daemon did not stop"
        time.sleep(0.05)


@pytest.mark.parametrize("user", ["root", "nobody"])
@pytest.mark.parametrize("what", ["control", "link", "record"])
def test_a_missing_directory_is_refused_by_name_and_none_is_created(what: str, user: str, shared_dir: Path) -> None:
    """esp32emu makes no directories: one it made would stay behind after exit (it cannot know
    whether you wanted it), so a path in a missing directory is refused, naming the directory."""
    path = shared_dir / "no" / "such" / ("x.jsonl" if what == "record" else "x")
    args = ["--control", str(path)]
    if what != "control":
        args = ["--control", str(shared_dir / "c.sock"), f"--{what}", str(path)]
    err = _refused(*args, user=user)
    assert f"--{what} {path}: cannot create the " in err and f"no directory {shared_dir / 'no' / 'such'}" in err, err
    assert list(shared_dir.iterdir()) == []
