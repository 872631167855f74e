"""Noticing that the process which started this one is gone, however it went (``--exit-with-parent``).

A program that runs a board (or a tap) as its child — the pytest plugin, ``esp32emu
scenario``, a user's own harness — may be killed outright (``kill -9``, the OOM killer, a CI
job cancelled): none of its cleanup runs, so the child must notice by itself and stop.

The parent is watched through a pidfd (``pidfd_open``, Linux 5.3): a descriptor that becomes
readable the moment that *process* exits, so the loop waits on it like on any socket and an
idle daemon never wakes for it. Where the kernel refuses pidfds (an old one, or a seccomp
filter), :meth:`ParentWatch.gone` compares ``getppid()`` with the pid seen at start, and the
caller polls it. ``PR_SET_PDEATHSIG`` was not taken: it fires when the parent *thread* that
forked the child ends, so a harness starting boards from a worker thread would lose them when
that thread finished, and a fork clears it.

A parent that died before the watch was set up is not seen here (``getppid()`` already names
whoever inherited the child); a harness that holds the child's stdout pipe covers that window,
because the pipe's reader is gone too (see :mod:`esp32emu.daemon`).
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["POLL_S", "ParentWatch"]

#: How often :meth:`ParentWatch.gone` is polled where no pidfd is to be had.
POLL_S = 0.5


class ParentWatch:
    """The process that started this one, watched until it exits."""

    def __init__(self) -> None:
        self.pid = os.getppid()
        self.fd: int | None = None
        pidfd_open = getattr(os, "pidfd_open", None)
        if pidfd_open is not None and self.pid > 1:
            with contextlib.suppress(OSError):
                self.fd = pidfd_open(self.pid)
        if self.fd is not None and os.getppid() != self.pid:  # it exited, and its pid was reused
            self.close()
            self.pid = -1

    def gone(self) -> bool:
        """Whether the parent has exited (this process was handed to another one since)."""
        return os.getppid() != self.pid

    def close(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            self.fd = None
