"""A burst of TCP connections is queued by the kernel, not dropped: every one connects at once.

A client that reconnects in a tight loop (connect, close, connect ...) can outrun the loop's
``accept`` on a busy host. The listening sockets had a queue of 4, so the kernel dropped the
SYN of every fifth such connection and its client waited a whole second for the retry. Here the
server process is stopped (SIGSTOP) while 50 clients connect: each handshake the kernel
completes on its own is one the queue had room for, so all 50 must complete with the server
not running at all. Then it runs again and serves them in order: a newcomer replaces the
previous client (which reads EOF), and the last one is served.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.conftest import BoardFactory
from tests.e2e.tap_rig import TapProcess
from tests.e2e.test_tap import Echo, echo  # noqa: F401 - the fixture

pytestmark = pytest.mark.e2e

BURST = 50
#: Generous: a handshake the kernel completes takes microseconds; one it dropped waits for a
#: retry that cannot succeed while the server is stopped.
HANDSHAKE_TIMEOUT_S = 10.0


def _host_port(url: str) -> tuple[str, int]:
    host, port = url.split("://", 1)[1].rsplit(":", 1)
    return host, int(port)


@contextlib.contextmanager
def _stopped(pid: int) -> Iterator[None]:
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def _connect_burst(host: str, port: int) -> tuple[list[socket.socket], int]:
    """Start BURST non-blocking connects; returns them and how many completed their handshake."""
    socks = []
    for _ in range(BURST):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            s.connect((host, port))
        socks.append(s)
    pending = {s.fileno(): s for s in socks}
    done = 0
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S
    poller = select.poll()
    for fd in pending:
        poller.register(fd, select.POLLOUT)
    while pending and time.monotonic() < deadline:
        for fd, _ in poller.poll(100):
            poller.unregister(fd)
            s = pending.pop(fd)
            done += s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0
    return socks, done


def _read_until_closed_or(sock: socket.socket, want: bytes, timeout: float = 30.0) -> tuple[bool, bytes]:
    """(closed by the server, what arrived) once the server closed it or ``want`` arrived."""
    sock.setblocking(True)
    sock.settimeout(0.5)
    got = b""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and want not in got:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            continue
        except ConnectionResetError:
            return True, got
        if not chunk:
            return True, got
        got += chunk
    return False, got


def _burst_is_queued_and_served(pid: int, url: str, want: bytes, say: bytes = b"") -> None:
    """BURST connections complete while process ``pid`` is stopped; then each is replaced by the
    next, and the last one (after sending ``say``) reads ``want``."""
    host, port = _host_port(url)
    with _stopped(pid):
        socks, done = _connect_burst(host, port)
    try:
        assert done == BURST, f"{done} of {BURST} connections completed while the server was stopped"
        for i, s in enumerate(socks[:-1]):
            closed, _ = _read_until_closed_or(s, b"\0never\0")
            assert closed, f"connection #{i + 1} was never replaced by the next one"
        socks[-1].setblocking(True)
        socks[-1].sendall(say)
        closed, got = _read_until_closed_or(socks[-1], want)
        assert not closed and want in got, f"the last connection was not served: closed={closed} got={got[-200:]!r}"
    finally:
        for s in socks:
            s.close()


@pytest.mark.parametrize("kind", ["tcp", "rfc2217"])
def test_a_burst_of_connections_to_the_daemon_is_queued_and_served_in_order(
    kind: str, start_board: BoardFactory
) -> None:
    d = start_board(args=(f"--{kind}", "0"))
    assert d.proc is not None and d.url is not None
    _burst_is_queued_and_served(d.proc.pid, d.url, b'"st"')
    assert d.returncode is None
    assert d.request("ping")["pong"] is True


def test_a_burst_of_connections_to_the_taps_rfc2217_side_is_queued_and_served(tmp_path: Path, echo: Echo) -> None:  # noqa: F811
    tap = TapProcess(tmp_path, echo.path, "--rfc2217", "127.0.0.1:0")
    try:
        assert tap.proc.stdout is not None
        url = tap.proc.stdout.readline().strip()
        _burst_is_queued_and_served(tap.proc.pid, url, b"ping over telnet\n", say=b"ping over telnet\n")
        assert tap.proc.poll() is None
    finally:
        assert tap.stop() == 0
