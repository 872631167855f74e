"""BoardHandle's options for tests that need more than the default board: raw daemon flags,
no subscriber of its own, a chosen signal at stop, the daemon's stderr."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import time

import pytest

from esp32emu.testing import BoardHandle
from esp32emu.testing.handle import _endpoint_count
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import wait_state

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize(
    ("argv", "count"),
    [
        ([], 1),
        (["--tcp", "0"], 2),
        (["--tcp=0"], 2),
        (["--rfc2217", "0", "--tcp", "127.0.0.1:0"], 3),
        (["--tcp", "0", "--tcp", "0"], 2),  # given twice: argparse keeps the last, one endpoint
        (["--telemetry-hz", "2", "--seed", "3"], 1),
        (["--tcpx", "0"], 1),  # not the flag
    ],
)
def test_endpoint_lines_are_counted_from_the_whole_command_line(argv: list[str], count: int) -> None:
    assert _endpoint_count(["python", "-m", "esp32emu", "--pty", *argv]) == count


def _daemon_sockets(board: BoardHandle) -> int:
    assert board.proc is not None
    fd_dir = f"/proc/{board.proc.pid}/fd"
    return sum(os.readlink(f"{fd_dir}/{n}").startswith("socket:") for n in os.listdir(fd_dir))


def test_raw_args_and_options_both_give_their_urls(start_board: BoardFactory) -> None:
    both = start_board(tcp="127.0.0.1:0", args=("--rfc2217", "0", "--telemetry-hz", "2"))
    assert [e.split("://")[0] for e in both.endpoints] == [both.endpoints[0], "socket", "rfc2217"]
    assert both.endpoints[0].startswith("/dev/pts/")
    assert both.url is not None and both.url.startswith("socket://127.0.0.1:")
    assert both.request("profile")["profile"]["telemetry"]["hz"] == 2  # the raw flag reached the daemon
    before = time.monotonic()
    raw_only = start_board(args=("--tcp", "0"))
    took = time.monotonic() - before
    assert raw_only.url is not None and raw_only.url.startswith("socket://127.0.0.1:")
    assert raw_only.startup_s is not None and 0 < raw_only.startup_s <= took  # measured inside the start


def test_watch_false_holds_no_subscription(start_board: BoardFactory) -> None:
    watched, quiet = start_board(), start_board(watch=False)
    watched.wait_for("ready", timeout=15)
    wait_state(quiet, lambda s: s["cal"] == 1, timeout=60)
    # the same daemon, one control connection fewer: the request socket only, no stream
    deadline = time.monotonic() + 10
    while _daemon_sockets(watched) - _daemon_sockets(quiet) != 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _daemon_sockets(watched) - _daemon_sockets(quiet) == 1
    assert watched.reader_alive and not quiet.reader_alive
    assert quiet.events == [] and quiet.telemetry == [] and watched.telemetry
    with pytest.raises(TypeError, match="watch=False"):
        quiet.wait_for("ready")
    # a predicate still works, on the wall clock
    assert quiet.wait_for(lambda b: b.state()["cal"] == 1, timeout=5)


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGINT, signal.SIGTERM])
def test_stop_sends_the_signal_and_returns_the_exit_status(start_board: BoardFactory, sig: int) -> None:
    board = start_board()
    board.wait_for("ready", timeout=15)
    assert board.stop(sig) == 0
    assert board.returncode == 0
    assert not os.path.lexists(board.link) and not os.path.exists(board.control_path)
    assert board.stop() == 0  # already gone: the same status, at once


def test_stop_reports_a_killed_daemon_and_stderr_outlives_close() -> None:
    with BoardHandle(seed=1, watch=False) as board:
        assert board.request("ping")["pong"] is True
        assert board.stop(signal.SIGKILL) == -signal.SIGKILL
        assert f"control socket {board.control_path}" in board.stderr_text()  # said as it started
    assert board.closed and not os.path.exists(board.workdir)
    assert "control socket" in board.stderr_text()


def test_a_chatty_daemon_never_blocks_on_its_stderr(start_board: BoardFactory) -> None:
    """Over 64 KiB of stderr (more than a pipe holds) while it runs: the handle keeps it in a
    file, so the daemon keeps serving; a pipe nobody reads would stall it at its next message."""
    board = start_board(watch=False, args=("--rfc2217", "0"))
    assert board.url is not None and board.proc is not None and board.proc.stderr is None
    host, port = board.url.removeprefix("rfc2217://").rsplit(":", 1)
    bad = 1000  # each bad Telnet sequence costs one ~100-byte stderr line and that connection
    for _ in range(bad):
        with socket.create_connection((host, int(port)), timeout=30) as sock:
            sock.sendall(bytes.fromhex("fffa2c0309fff0"))  # SET-PARITY with an unknown code
            with contextlib.suppress(OSError):
                while sock.recv(4096):
                    pass
    assert board.request("ping")["pong"] is True
    assert board.stop() == 0
    text = board.stderr_text()
    assert len(text.encode()) > 65536
    assert text.count("rfc2217: closing the client connection") == bad
