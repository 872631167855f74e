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
