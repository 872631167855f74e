"""The pty without inotify (macOS; a Linux host out of inotify instances), forced on Linux with
``ESP32EMU_NO_INOTIFY=1``: the daemon says so, every pty client of test_clients.py still gets
its session and no stale line after a reopen, and a non-root user's exclusive claim still ends
with its client (test_pty_tty.py's check, the daemon without CAP_SYS_ADMIN, clients as
``nobody``), with opens and closes noticed by polling."""

from __future__ import annotations

from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from esp32emu.transports.tty_watch import NO_INOTIFY_ENV
from tests.e2e.clients import need
from tests.e2e.conftest import BoardFactory
from tests.e2e.test_clients import OWN_DAEMON, REOPENS, SESSIONS
from tests.e2e.test_clients import cclient as cclient  # the C client's fixture, built once
from tests.e2e.test_pty_tty import give_to_nogroup, without_sys_admin
from tests.e2e.test_pty_tty import nobody_client as nobody_client  # the C client where nobody may run it
from tests.e2e.test_pty_tty import (
    test_an_exclusive_claim_ends_with_its_client_for_a_non_root_user as exclusive_claim_ends_with_its_client,
)
from tests.e2e.wire import wait_state

pytestmark = pytest.mark.e2e

PTY_CLIENTS = [client for client in SESSIONS if client not in OWN_DAEMON]


@pytest.fixture
def rboard(start_board: BoardFactory, monkeypatch: pytest.MonkeyPatch) -> BoardHandle:
    """A calibrated daemon whose pty watch polls (the daemon inherits the environment)."""
    monkeypatch.setenv(NO_INOTIFY_ENV, "1")
    d = start_board()
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    return d


def test_the_daemon_says_it_polls_for_clients(rboard: BoardHandle) -> None:
    assert "esp32emu: pty: ESP32EMU_NO_INOTIFY is set; clients are noticed by looking every 50 ms instead" in (
        rboard.stderr_text()
    )


def test_a_daemon_with_inotify_says_nothing_of_polling(
    start_board: BoardFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(NO_INOTIFY_ENV, raising=False)
    d = start_board()
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    assert "looking every" not in d.stderr_text()


@pytest.mark.parametrize("client", PTY_CLIENTS)
def test_session_without_inotify(client: str, rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    SESSIONS[client](rboard, request)


@pytest.mark.parametrize("client", PTY_CLIENTS)
def test_reopen_no_stale_line_without_inotify(client: str, rboard: BoardHandle, request: pytest.FixtureRequest) -> None:
    REOPENS[client](rboard, request)


def test_a_client_closing_is_noticed_without_inotify(rboard: BoardHandle) -> None:
    with rboard.serial(timeout=0.05) as port:
        port.write(b"H\n")
        wait_state(rboard, lambda s: s["serial"]["connected"] and s["serial"]["rx_bytes"] >= 2, timeout=30)
    wait_state(rboard, lambda s: not s["serial"]["connected"], timeout=30)


@pytest.fixture
def user_board(start_board: BoardFactory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> BoardHandle:
    """test_pty_tty.py's board of a user (no CAP_SYS_ADMIN, the port in nogroup), polling."""
    need("setpriv")
    monkeypatch.setenv(NO_INOTIFY_ENV, "1")
    d = start_board(python=without_sys_admin(tmp_path))
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    give_to_nogroup(d.port)
    return d


def test_an_exclusive_claim_ends_with_its_client_for_a_non_root_user_without_inotify(
    user_board: BoardHandle, nobody_client: str
) -> None:
    assert "looking every 50 ms" in user_board.stderr_text()
    exclusive_claim_ends_with_its_client(user_board, nobody_client)
