"""``esp32emu --pty``: the board as a daemon on a real-time clock.

Assembles the emulator, the loop, the transport(s) and the control socket, prints the port on
stdout as the first line (flushed), and serves until SIGINT/SIGTERM, then removes the link and
the control socket and exits 0. After a plain start (:mod:`esp32emu.launch`) the socket and the
pty exist and the port line is out already: the daemon adopts them (``DaemonOptions.claims``).

``PORT=$(esp32emu --pty | head -1)``: the shell waits for every process of that pipeline, so
a daemon that stayed in it would block the script for good. When the reader of a piped stdout
goes away (``head`` exited), the daemon detaches: it forks, the original process exits 0 and
the pipeline ends, and the child serves on with the same pty, link and control socket (stop it
with ``esp32emu ctl shutdown``). A reader that keeps the pipe open (a test harness) keeps the
daemon as its own child, and ``--foreground`` never detaches.

A detached daemon must not hold anything of the caller's: in ``bash -c '...' 2>&1 | cat`` the
``cat`` waits until every holder of the pipe has closed it, so a daemon that kept its inherited
stderr would hang any CI step that captures logs. On detaching, stdin, stdout and stderr are
therefore replaced by ``/dev/null``, or stderr (and stdout) by the ``--log FILE`` when given, where
the daemon's later messages go.

Writing a message or a record never ends the board (:mod:`esp32emu.served_files`): a write
error stops the ``--record`` file or the ``--log``, and a stderr that cannot be written to
drops the daemon's messages.

``--exit-with-parent`` is for a program that runs the board as its child (the pytest plugin,
``esp32emu scenario``): the daemon never detaches, and stops — removing its socket, its link
and the parent's ``--workdir`` for it, if that is left empty — the moment the process that
started it exits, however it exits (:mod:`esp32emu.parent_watch`). Its stdout reader going away
means the same then: that parent is gone, not a ``head -1`` done.
"""

from __future__ import annotations

import contextlib
import os
import select
import stat
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

from esp32emu.clock import MonotonicClock
from esp32emu.control.server import ControlServer, preload_control_plane
from esp32emu.emulator import Emulator
from esp32emu.plant.imu import preload_noise
from esp32emu.profile import Profile
from esp32emu.runtime import Loop
from esp32emu.served_files import MessageStream, ServedFiles
from esp32emu.transports.base import Transport, make_transport

if TYPE_CHECKING:
    from esp32emu.foxglove_live import FoxgloveLive
    from esp32emu.port_claims import Claims

__all__ = ["DaemonOptions", "Daemon"]


@dataclass
class DaemonOptions:
    """What the command line asked for."""

    profile: Profile
    control: str
    seed: int = 0
    pty: bool = True
    link: str | None = None
    tcp: str | None = None
    rfc2217: str | None = None
    record: str | None = None
    #: ``--foxglove``: (host, port) of the live Foxglove server.
    foxglove: tuple[str, int] | None = None
    foreground: bool = False
    log: str | None = None
    #: Stop when the process that started the daemon exits (never detach).
    exit_with_parent: bool = False
    #: With ``exit_with_parent``: the parent's private directory for this board, removed at such
    #: a stop if nothing but the daemon's own socket and link was in it.
    workdir: str | None = None
    transport_options: dict[str, Any] = field(default_factory=dict)
    #: What the plain start (:mod:`esp32emu.launch`) bound, opened and announced for this daemon:
    #: its control socket and pty are adopted, not made, and the pty's path is not printed again.
    claims: Claims | None = None


class Daemon:
    """One emulated board served in real time."""

    def __init__(self, opts: DaemonOptions, *, out: TextIO | None = None) -> None:
        self.opts = opts
        self.out = out or sys.stdout
        self.emu = Emulator(opts.profile, clock=MonotonicClock(), seed=opts.seed)
        self.emu.keep_outputs = False
        # A wrong client baud shows up only as garbage on the wire: say it where a person looks.
        self.emu.serial.notice_handlers.append(lambda msg: print(msg, file=sys.stderr, flush=True))
        self.emu.stall_listeners.append(self._report_stall)
        self.loop = Loop(self.emu)
        self.transports: list[Transport] = []
        claims = opts.claims
        self.control = ControlServer(
            self.emu, self.loop, opts.control, bound=None if claims is None else claims.take_control()
        )
        self.loop.quiet = self._nobody_connected
        self._closers: list[Callable[[], None]] = []
        self._endpoints: list[str] = []  # what clients open, pty first; kept current by _pty_moved
        self.files = ServedFiles(self.emu)
        if opts.log:
            self.files.add("log", opts.log, state="pending")  # opened when the daemon detaches
        #: The daemon's stderr while it serves (:meth:`run`): the terminal's, later the --log.
        self.messages = MessageStream(2)
        self.foxglove: FoxgloveLive | None = None
        self._next_log_check = 0.0
        self.parent_gone = False

    def _nobody_connected(self) -> bool:
        """No serial client on any port, no control client and no Foxglove viewer: outputs reach
        nobody now (a viewer alone keeps the board's outputs on time, not in quarter-second bursts)."""
        live = self.foxglove
        return not self.emu.serial.clients and not self.control.clients and (live is None or not live.has_viewers())

    def _report_stall(self, ms: float) -> None:
        print(
            f"esp32emu: host stalled {ms:.0f} ms; the board halted (clock paused) and resumes at "
            f"t={self.emu.board_ms} ms (stall {self.emu.stalls}, {self.emu.stalled_ms:.0f} ms in all)",
            file=sys.stderr,
            flush=True,
        )

    def start(self) -> list[str]:
        """Open everything; returns what clients open (pty path first)."""
        self.control.start()
        endpoints: list[str] = []
        if self.opts.pty:
            claims = self.opts.claims
            pair = None if claims is None else claims.take_pty()
            t = make_transport(
                "pty", self.emu.serial, self.loop, link=self.opts.link, on_path=self._pty_moved, pair=pair
            )
            endpoints.append(t.start())
            self.transports.append(t)
        if self.opts.tcp:
            t = make_transport("tcp", self.emu.serial, self.loop, address=self.opts.tcp)
            endpoints.append(t.start())
            self.transports.append(t)
        if self.opts.rfc2217:
            t = make_transport("rfc2217", self.emu.serial, self.loop, address=self.opts.rfc2217)
            endpoints.append(t.start())
            self.transports.append(t)
        if self.opts.record:
            from esp32emu.record import open_recorder

            self.files.add("record", self.opts.record)
            recorder = open_recorder(
                self.opts.record, self.emu, on_error=lambda error: self.files.stopped("record", error)
            )
            self._closers.append(recorder.close)
        self._endpoints = endpoints
        self._publish_ports()
        if self.opts.foxglove and not self._may_detach():
            self._start_foxglove()
        elif self.opts.foxglove:
            from esp32emu.foxglove_live import check_address

            check_address(*self.opts.foxglove)  # a port in use is said now, not after the fork
            print("esp32emu: the Foxglove server starts once the daemon detaches (its stdout is a pipe; "
                  "--foreground starts it at once)", file=sys.stderr, flush=True)  # fmt: skip
        return list(endpoints)

    def _may_detach(self) -> bool:
        """Whether :meth:`_detach` may fork later: a piped stdout whose reader may leave."""
        if self.opts.foreground or self.opts.exit_with_parent:
            return False
        try:
            return stat.S_ISFIFO(os.fstat(self.out.fileno()).st_mode)
        except (AttributeError, OSError, ValueError):
            return False

    def _start_foxglove(self) -> None:
        """Start the live Foxglove server (``--foxglove``).

        Its threads would not survive the fork of :meth:`_detach`, so a daemon that may still
        detach starts it in the child, once detached.
        """
        from esp32emu.foxglove_live import FoxgloveLive, is_loopback

        assert self.opts.foxglove is not None
        host, port = self.opts.foxglove
        live = FoxgloveLive(self.emu, self.loop, host, port)
        url = live.start()
        self._closers.append(live.close)
        self.foxglove = live
        print(f"esp32emu: Foxglove live view on {url} (Foxglove: Open connection, Foxglove WebSocket)",
              file=sys.stderr, flush=True)  # fmt: skip
        if not is_loopback(host):
            print(f"esp32emu: the Foxglove port {host}:{live.port} is open to the network: whoever reaches it "
                  "can watch this board and send it commands", file=sys.stderr, flush=True)  # fmt: skip

    def _publish_ports(self) -> None:
        """``state``'s ``ports``: the pty through its link when there is one, then the endpoints."""
        endpoints = self._endpoints
        self.emu.ports = [self.opts.link, *endpoints] if self.opts.link and self.opts.pty else list(endpoints)

    def _pty_moved(self, path: str) -> None:
        """The pty (re)appeared at ``path``: a ``hangup`` fault or a USB reset opens a new pair.

        The link follows it by itself; ``ports`` must too, or ``state`` names a ``/dev/pts/N``
        that no longer exists (or is another program's now).
        """
        if self._endpoints:  # the first call comes from the transport's start(), before the list exists
            self._endpoints[0] = path
            self._publish_ports()

    def serve(self) -> None:
        import threading  # not before the port line: nothing until here needs it

        if threading.current_thread() is threading.main_thread():
            self.loop.install_signal_handlers()
        self.loop.run()

    # ------------------------------------------------------------------ the parent
    def _watch_parent(self) -> None:
        """``--exit-with-parent``: stop the moment the process that started the daemon exits."""
        from esp32emu.parent_watch import POLL_S, ParentWatch

        watch = ParentWatch()
        self._closers.append(watch.close)
        if watch.gone():
            self._parent_left()
            return
        if watch.fd is not None:
            self.loop.add_reader(watch.fd, self._parent_left)
            return

        def poll() -> None:
            if watch.gone():
                self._parent_left()
            else:
                self.loop.call_later(POLL_S, poll)

        self.loop.call_later(POLL_S, poll)

    def _parent_left(self) -> None:
        """The parent is gone: shut down as at SIGTERM (``run`` then removes the workdir)."""
        if self.parent_gone:
            return
        self.parent_gone = True
        print("esp32emu: the process that started this daemon has exited; stopping", file=sys.stderr, flush=True)
        self.loop.stop()

    def _remove_workdir(self) -> None:
        """The parent's directory for this board, once the daemon's socket and link left it empty.

        ``rmdir`` only: a directory that still holds anything (a recording a test asked for, a
        file of the user's) stays, so nothing esp32emu did not make is ever removed.
        """
        if self.opts.workdir and self.parent_gone:
            with contextlib.suppress(OSError):
                os.rmdir(self.opts.workdir)

    # ------------------------------------------------------------------ detaching
    def _watch_stdout_reader(self) -> None:
        """Detach the moment the reader of a piped stdout goes away (``head -1`` took its line);
        with ``--exit-with-parent``, stop instead (the parent that held the pipe is gone).

        A pipe's write end reports an error once its read end has closed. A private epoll that
        holds only that fd (asking for no events: errors are always reported) is itself readable
        exactly then, so the loop watches it like any other reader and never wakes for it
        before: an idle daemon is not woken to look at its stdout (a timer poll of the pipe
        would wake it 20 times a second).
        """
        try:
            fd = self.out.fileno()
        except (AttributeError, OSError, ValueError):
            return
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return
        watch = select.epoll()
        watch.register(fd, 0)
        self._closers.append(watch.close)

        def reader_gone() -> None:
            if not watch.poll(0):
                return
            self.loop.remove_reader(watch.fileno())
            watch.close()
            if self.opts.exit_with_parent:
                self._parent_left()  # the parent held the pipe: it is gone, even if not yet reaped
            else:
                self._detach(fd)

        self.loop.add_reader(watch.fileno(), reader_gone)

    def _detach(self, fd: int) -> None:
        """Leave the pipeline: the parent exits 0 at once, the child serves on.

        The child lets go of the stdio it inherited (``fd`` is the stdout it printed to): stdin
        reads ``/dev/null``; stdout and stderr go to the ``--log`` file, else to ``/dev/null``.
        """
        log_fd = -1
        if self.opts.log:
            from esp32emu.owned_paths import PathInUseError, open_append_file

            try:  # opened before the fork, so a bad path is still reported on the caller's stderr
                log_fd = open_append_file(self.opts.log, what="--log")
            except PathInUseError as exc:  # checked at start; something else appeared there since
                self.files.stopped("log", str(exc).removeprefix(f"--log {self.opts.log}: "))
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        if os.fork() > 0:
            os._exit(0)  # no cleanup here: the child owns the pty, link and socket now
        os.setsid()
        null_in = os.open(os.devnull, os.O_RDONLY)
        null_out = os.open(os.devnull, os.O_WRONLY)
        out = log_fd if log_fd >= 0 else null_out
        os.dup2(null_in, 0)
        for target in {fd, 1, 2}:
            os.dup2(out, target)
        for extra in {null_in, null_out, log_fd} - {-1, 0, 1, 2}:
            os.close(extra)
        if log_fd >= 0:
            self.files.writing("log")
            self.messages.watch_removal = True
            self.messages.on_error = self._log_stopped
            self.loop.on_tick.append(self._check_log)
            print(f"esp32emu: detached (pid {os.getpid()}); messages from now on go here", file=sys.stderr, flush=True)
        if self.opts.foxglove and self.foxglove is None:
            from esp32emu.foxglove_live import FoxgloveError

            try:
                self._start_foxglove()
            except FoxgloveError as exc:  # the board serves on without its live view
                print(f"esp32emu: {exc}", file=sys.stderr, flush=True)

    def _log_stopped(self, error: str) -> None:
        """The --log cannot be written on: let go of it (stdout and stderr to /dev/null, which
        frees a removed file's space) and say so in ``state`` and on the control stream."""
        null_out = os.open(os.devnull, os.O_WRONLY)
        for target in (1, 2):
            os.dup2(null_out, target)
        os.close(null_out)
        self.files.stopped("log", error)

    def _check_log(self) -> None:
        """About once a second: has the --log been removed? (A message may be hours away.)"""
        now = self.emu.clock.now()
        if now >= self._next_log_check:
            self._next_log_check = now + 1.0
            self.messages.check()

    def close(self) -> None:
        for closer in self._closers:
            with contextlib.suppress(Exception):
                closer()
        for t in self.transports:
            with contextlib.suppress(Exception):
                t.close()
        with contextlib.suppress(Exception):
            self.control.close()
        self.loop.close()

    def run(self) -> int:
        """Start, print the endpoints, serve until a signal, clean up. Returns the exit code."""
        # Before anything is announced, so a SIGTERM right after the port line is still clean.
        self.loop.install_signal_handlers()
        if self.opts.claims is not None:
            self.opts.claims.restore_signals()  # the launch held them back until now
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        callers_stderr, sys.stderr = sys.stderr, self.messages
        try:
            return self._run()
        finally:
            sys.stderr = callers_stderr

    def _announce(self, endpoints: list[str]) -> bool:
        """Print the endpoints on stdout, one a line, flushed (the pty's path no second time
        after the launch printed it); whether stdout's reader has gone."""
        claims = self.opts.claims
        unsaid = endpoints
        if claims is not None and claims.announced:
            if claims.reader_gone:
                return True
            unsaid = endpoints[1:]
        try:
            for endpoint in unsaid:
                print(endpoint, file=self.out, flush=True)
        except BrokenPipeError:
            return True
        return False

    def _run(self) -> int:
        try:
            endpoints = self.start()
        except BaseException:
            self.close()
            raise
        try:
            if self._announce(endpoints):  # `| head -1` took its line and left (or the parent died)
                if self.opts.exit_with_parent:
                    self._parent_left()
                with contextlib.suppress(OSError):
                    if not self.opts.foreground and not self.opts.exit_with_parent:
                        self._detach(self.out.fileno())
            else:
                if self.opts.exit_with_parent or not self.opts.foreground:
                    self._watch_stdout_reader()
            if self.opts.exit_with_parent:
                self._watch_parent()
            print(
                f"esp32emu: profile {self.opts.profile.name}, control socket {self.opts.control}",
                file=sys.stderr,
                flush=True,
            )
            preload_noise()  # after the port line, before the board's clock starts
            preload_control_plane()
            self.serve()
        finally:
            self.close()
            self._remove_workdir()
        return 0
