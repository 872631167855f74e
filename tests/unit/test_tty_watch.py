"""The pty's client watch on real pty pairs: the kernel's answer, whatever the events say."""

from __future__ import annotations

import array
import fcntl
import os
import select
import termios
from collections.abc import Iterator

import pytest

from esp32emu.transports import tty_watch
from esp32emu.transports.tty_watch import OpenWatch

_TIOCGEXCL = 0x80045440


@pytest.fixture
def pair() -> Iterator[tuple[OpenWatch, str]]:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    watch = OpenWatch(master, slave, path)
    try:
        yield watch, path
    finally:
        watch.close()
        os.close(master)


def opened(path: str, flags: int = os.O_RDWR) -> int:
    return os.open(path, flags | os.O_NOCTTY | os.O_NONBLOCK)


def claimed(fd: int) -> bool:
    buf = array.array("i", [0])
    fcntl.ioctl(fd, _TIOCGEXCL, buf)
    return bool(buf[0])


def test_an_open_and_close_beside_a_client_still_reads_in_use(pair: tuple[OpenWatch, str]) -> None:
    """inotify merges the two unread opens: counting them said nobody was left."""
    watch, path = pair
    a = opened(path)
    os.close(opened(path, os.O_RDONLY))  # stty -F beside it
    try:
        assert watch.changed()
        assert watch.check() is True and watch.in_use is True
    finally:
        os.close(a)
    assert watch.check() is False


def test_a_client_opening_around_a_short_one_reads_in_use(pair: tuple[OpenWatch, str]) -> None:
    watch, path = pair
    stty = opened(path, os.O_RDONLY)
    a = opened(path)
    os.close(stty)
    try:
        assert watch.check() is True
    finally:
        os.close(a)


def test_nobody_and_a_client_that_came_and_went_read_unused(pair: tuple[OpenWatch, str]) -> None:
    watch, path = pair
    assert watch.check() is False
    os.close(opened(path))
    assert watch.changed() and watch.check() is False


def test_the_watch_wakes_nobody_with_its_own_look(pair: tuple[OpenWatch, str]) -> None:
    """The look closes and reopens our file: its events are consumed, so the loop is not woken
    again for them (a look per wake-up would never end), and the master never hangs up."""
    watch, path = pair
    a = opened(path)
    try:
        for _ in range(3):
            watch.check()
            assert not watch.changed()
            assert select.select([watch.fd], [], [], 0)[0] == []
    finally:
        os.close(a)
    watch.check()
    poller = select.poll()
    poller.register(watch.master, select.POLLIN)
    assert poller.poll(0) == [], "our held file keeps the master from hanging up while nobody is there"
    assert watch.looks == 4


def test_a_close_right_after_the_look_asked_is_seen(
    pair: tuple[OpenWatch, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The client closes between the master's answer and our reopen: its close follows the mark,
    so the watch looks again instead of keeping a client that is gone."""
    watch, path = pair
    a = opened(path)
    real = tty_watch._hung_up
    closes = [a]

    def answer_then_close(master: int) -> bool:
        hung = real(master)
        while closes:
            os.close(closes.pop())
        return hung

    monkeypatch.setattr(tty_watch, "_hung_up", answer_then_close)
    assert watch.check() is False
    assert watch.looks == 2


def test_an_exclusive_claim_is_dropped_when_its_client_is_gone(pair: tuple[OpenWatch, str]) -> None:
    watch, path = pair
    a = opened(path)
    fcntl.ioctl(a, termios.TIOCEXCL)
    try:
        assert watch.check() is True
        assert watch.held is not None and claimed(watch.held), "kept while its client is there"
    finally:
        os.close(a)
    assert watch.check() is False
    assert watch.held is not None and not claimed(watch.held)
