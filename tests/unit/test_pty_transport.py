"""The pty transport in process, on a real pair: what it does when the kernel's answers change."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from esp32emu import Emulator
from esp32emu.clock import MonotonicClock
from esp32emu.runtime import Loop
from esp32emu.transports.base import make_transport
from esp32emu.transports.pty import PtyTransport


@pytest.fixture
def pty() -> Iterator[tuple[PtyTransport, Loop]]:
    emu = Emulator(clock=MonotonicClock(), seed=1)
    loop = Loop(emu)
    transport = make_transport("pty", emu.serial, loop)
    assert isinstance(transport, PtyTransport)
    transport.start()
    try:
        yield transport, loop
    finally:
        transport.close()
        loop.close()


def reads_master(transport: PtyTransport, loop: Loop) -> bool:
    assert transport.master is not None
    try:
        loop.selector.get_key(transport.master)
    except KeyError:
        return False
    return True


def test_a_port_without_our_own_file_is_not_read_until_it_is_back(
    pty: tuple[PtyTransport, Loop], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A client that claimed the port during a look refuses our reopen: with no file on the
    slave the master polls readable without end (EIO), so it is left unread, not spun on."""
    transport, loop = pty
    watch = transport._watch
    assert watch is not None and reads_master(transport, loop)
    monkeypatch.setattr(watch, "_reopen", lambda: None)
    transport._ask()
    assert watch.held is None and watch.in_use is False
    transport._readable()  # EIO: nobody has the slave open
    assert not reads_master(transport, loop)
    monkeypatch.undo()
    transport._ask()  # the next look gets our file back
    assert watch.held is not None and reads_master(transport, loop)


def test_a_client_beside_another_keeps_the_port_attached(pty: tuple[PtyTransport, Loop]) -> None:
    transport, _ = pty
    a = os.open(transport.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        os.close(os.open(transport.path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK))
        transport._opens_noticed()
        transport._apply_changes()
        assert transport.connected and transport.opens == 1
    finally:
        os.close(a)
    transport._opens_noticed()
    transport._apply_changes()
    assert not transport.connected
