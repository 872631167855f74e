"""The pty's client watch on real pty pairs: the kernel's answer, whatever the events say."""

from __future__ import annotations

import array
import contextlib
import fcntl
import os
import select
import termios
from collections.abc import Iterator

import pytest

from esp32emu.transports import tty_watch
from esp32emu.transports.tty_watch import OpenWatch

_TIOCGEXCL = 0x80045440


@contextlib.contextmanager
def watched_pty() -> Iterator[tuple[OpenWatch, str]]:
    """A fresh pty pair and a watch on it (the environment decides whether it polls)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    watch = OpenWatch(master, slave, path)
    try:
        yield watch, path
    finally:
        watch.close()
        os.close(master)


@pytest.fixture
def pair() -> Iterator[tuple[OpenWatch, str]]:
    with watched_pty() as watched:
        yield watched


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


@pytest.mark.parametrize("watching", ["inotify", "polling"])
def test_an_exclusive_claim_is_dropped_when_its_client_is_gone(watching: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if watching == "polling":
        monkeypatch.setenv(tty_watch.NO_INOTIFY_ENV, "1")
    with watched_pty() as (watch, path):
        assert watch.polling is (watching == "polling")
        _claim_then_leave(watch, path)


def _claim_then_leave(watch: OpenWatch, path: str) -> None:
    a = opened(path)
    fcntl.ioctl(a, termios.TIOCEXCL)
    try:
        assert watch.check() is True
        assert watch.held is not None and claimed(watch.held), "kept while its client is there"
    finally:
        os.close(a)
    assert watch.check() is False
    assert watch.held is not None and not claimed(watch.held)


@pytest.fixture
def polling_pair(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[OpenWatch, str]]:
    """A watch forced to poll, as where inotify is missing."""
    monkeypatch.setenv(tty_watch.NO_INOTIFY_ENV, "1")
    with watched_pty() as watched:
        yield watched


def test_without_inotify_the_watch_polls_and_still_gets_the_kernels_answer(
    polling_pair: tuple[OpenWatch, str],
) -> None:
    watch, path = polling_pair
    assert watch.polling and watch.fd is None
    assert watch.polling_because == "ESP32EMU_NO_INOTIFY is set"
    assert watch.check() is False
    a = opened(path)
    os.close(opened(path, os.O_RDONLY))  # stty -F beside it
    try:
        assert watch.check() is True
        assert watch.looks == 2, "one look each: no events to wait for"
    finally:
        os.close(a)
    assert watch.check() is False
    poller = select.poll()
    poller.register(watch.master, select.POLLIN)
    assert poller.poll(0) == [], "the held file is back after every look"


def test_a_polling_watch_says_look_once_its_period_has_passed(
    polling_pair: tuple[OpenWatch, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    watch, _ = polling_pair
    now = [100.0]
    monkeypatch.setattr(tty_watch.time, "monotonic", lambda: now[0])
    assert watch.changed(), "never looked yet"
    watch.check()
    assert not watch.changed()
    now[0] += tty_watch.POLL_S * 0.9
    assert not watch.changed()
    now[0] += tty_watch.POLL_S * 0.2
    assert watch.changed()


def test_a_libc_without_inotify_makes_the_watch_poll(monkeypatch: pytest.MonkeyPatch) -> None:
    """What macOS's libc is: no inotify_init1 at all."""
    monkeypatch.delenv(tty_watch.NO_INOTIFY_ENV, raising=False)
    monkeypatch.setattr(tty_watch, "_lib", lambda: object())
    with watched_pty() as (watch, _):
        assert watch.polling and watch.polling_because == "this system has no inotify"
        assert watch.check() is False


@pytest.mark.parametrize("value", ["", "0"])
def test_inotify_is_used_unless_switched_off(value: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(tty_watch.NO_INOTIFY_ENV, value)
    with watched_pty() as (watch, _):
        assert not watch.polling and watch.fd is not None and watch.polling_because == ""


def test_a_host_out_of_inotify_instances_polls_instead_of_refusing(monkeypatch: pytest.MonkeyPatch) -> None:
    import errno
    from types import SimpleNamespace

    monkeypatch.delenv(tty_watch.NO_INOTIFY_ENV, raising=False)
    monkeypatch.setattr(tty_watch, "_lib", lambda: SimpleNamespace(inotify_init1=lambda flags: -1))
    monkeypatch.setattr(tty_watch.ctypes, "get_errno", lambda: errno.EMFILE)
    with watched_pty() as (watch, path):
        assert watch.polling
        assert watch.polling_because == (
            "inotify_init1: Too many open files (too many inotify instances: raise fs.inotify.max_user_instances)"
        )
        a = opened(path)
        try:
            assert watch.check() is True
        finally:
            os.close(a)
