"""``esp32emu tap --port /dev/esp32 --pty --record FILE``: sit between the Jetson and a real board.

The Jetson side gets a pty exactly as from ``esp32emu --pty`` (first stdout line is its path,
``--link`` keeps a symlink to it), with the same client semantics: the tap holds the slave open
itself (the master never hangs up), asks the kernel whether the Jetson has it open whenever
inotify reports an ``open``/``close`` (:class:`~esp32emu.transports.tty_watch.OpenWatch`,
which also drops an exclusive claim the last client left behind), flushes what the Jetson left
unread the moment it closes and again when it reopens (a client that does not flush on open,
such as a plain termios program or socat, gets no stale lines), and hands board output to the
Jetson by whole lines (:class:`~esp32emu.line_gate.LineGate`): a Jetson that stops reading
loses whole lines, counted, never half of one. The board side is any serial port pyserial
opens (a real ``/dev/ttyUSB0``/``/dev/ttyACM0``, or another program's pty). Every chunk read
from one side is written to the other at once — one thread, one ``poll``, no buffering in
between — and only then recorded, so the recording never sits on the forwarding path.

The recording has the schema of the emulator's own (:mod:`esp32emu.record`): ``serial``
records with ``dir`` ``in`` (Jetson -> board) and ``out``, the board's output decoded into
``telemetry``, ``event`` and ``text`` records, and ``control`` records for what happened on the
line: the Jetson opening/closing the port, baud changes, modem lines, the board port vanishing
and coming back. ``ts`` is host ms since the tap started; ``t`` is the board's own clock, taken
from the last telemetry ``t`` plus the host time since it arrived.

What passes through, and how:
- **Baud**: the Jetson's termios baud on the pty (read from the master before every chunk and
  when a client opens) is set on the board port with pyserial.
- **Modem lines**: a pty has none (Linux rejects TIOCMSET on it), so the tap does what the
  kernel does to a real tty: raise DTR and RTS together when the Jetson opens the port and drop
  them when it closes (HUPCL). Whether the board port took them is recorded. ``--rfc2217``
  serves the Jetson side as an ``rfc2217://`` URL too, which carries the Jetson's own baud,
  DTR and RTS to the board port (:mod:`esp32emu.tap_rfc2217`).
- **Unplug**: a board port that fails (EIO, POLLHUP/POLLERR, gone from ``/dev``) is closed,
  recorded as ``port lost``, and reopened by path every ``reconnect_s`` until it is back
  (``port back``; a symlink such as ``/dev/serial/by-id/...`` or an emulator's ``--link`` is
  followed afresh). The Jetson's pty stays up meanwhile and simply hears nothing.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import select
import signal
import stat
import struct
import sys
import termios
import time
from dataclasses import dataclass
from typing import Any, TextIO

from esp32emu.errors import TransportError
from esp32emu.line_gate import LineGate
from esp32emu.owned_paths import OwnedSymlink
from esp32emu.port_claims import baud_from_termios, open_pty_pair
from esp32emu.record import FORMAT_VERSION, Record, RecordWriteError, open_sink
from esp32emu.streams import Stream
from esp32emu.transports.pty import flush_unread
from esp32emu.transports.tty_watch import POLL_S, OpenWatch

__all__ = ["Tap", "TapOptions", "main"]

#: Largest single read from either side.
_CHUNK = 65536
#: How often a piped stdout is checked for a reader that went away.
_STDOUT_CHECK_S = 0.25


@dataclass
class TapOptions:
    """What the command line asked for."""

    port: str
    baud: int = 115200
    link: str | None = None
    record: str | None = None
    reconnect_s: float = 0.2
    modem: bool = True
    foreground: bool = False
    #: Stop when the process that started the tap exits, however it exits (never detach).
    exit_with_parent: bool = False
    #: ``HOST:PORT`` to serve the Jetson side over RFC 2217 too (baud, DTR and RTS pass).
    rfc2217: str | None = None


class _Clock:
    """Host ms since the tap started (monotonic)."""

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    def ms(self) -> float:
        return (time.perf_counter() - self._t0) * 1000.0


class _LineDecoder:
    """The board's output split into lines and decoded like a Jetson would (JSON dialect)."""

    def __init__(self) -> None:
        self._buf = b""

    def feed(self, data: bytes) -> list[tuple[str, Any]]:
        """``(stream, payload)`` for each completed line: telemetry, event or text."""
        self._buf += data
        out: list[tuple[str, Any]] = []
        while True:
            cut = min((i for i in (self._buf.find(b"\n"), self._buf.find(b"\r")) if i >= 0), default=-1)
            if cut < 0:
                if len(self._buf) > 4096:  # no newline for 4 KB: not a line protocol; keep it bounded
                    out.append(("text", self._buf.decode("latin-1")))
                    self._buf = b""
                return out
            raw, self._buf = self._buf[:cut], self._buf[cut + 1 :]
            text = raw.decode("latin-1").strip()
            if text:
                out.append(_classify(text))


def _classify(text: str) -> tuple[str, Any]:
    if text.startswith("{"):
        try:
            obj = json.loads(text)
        except ValueError:
            return "text", text
        if isinstance(obj, dict):
            if "ev" in obj:
                return "event", obj
            if "st" in obj and "t" in obj:
                return "telemetry", obj
    return "text", text


def _modem_lines(fd: int, up: bool) -> bool:
    """Raise or drop DTR and RTS together (one ioctl, as the kernel's open/HUPCL does)."""
    bits = struct.pack("I", termios.TIOCM_DTR | termios.TIOCM_RTS)
    try:
        fcntl.ioctl(fd, termios.TIOCMBIS if up else termios.TIOCMBIC, bits)
    except OSError:
        return False  # a pty or a port without modem lines
    return True


class Tap:
    """The proxy: a Jetson pty, a board port, and a recorder. Single-threaded."""

    def __init__(self, opts: TapOptions, *, out: TextIO | None = None) -> None:
        self.opts = opts
        self.out = out or sys.stdout
        self.clock = _Clock()
        self.master: int | None = None
        self.path = ""
        self._watch: OpenWatch | None = None  # holds our own slave fd: the master never hangs up between clients
        self.client = False
        #: Board output to the Jetson's pty, by whole lines.
        self.gate = LineGate(self._write_master)
        self.board: Any = None  # pyserial Serial while the port is present
        self.board_fd: int | None = None
        self.baud = opts.baud
        self._pty_baud = opts.baud  # the termios baud last seen on the pty (the Jetson's, there)
        self.net: Any = None  # the RFC 2217 server (esp32emu.tap_rfc2217), with --rfc2217
        self.sink: Any = None
        self._decoder = _LineDecoder()
        self._board_t: tuple[float, int] | None = None  # (host ms, board t) of the last telemetry
        self._link: OwnedSymlink | None = None  # the --link symlink, only ever one we made
        self._stop_r, self._stop_w = os.pipe()
        self._next_reconnect = 0.0
        #: Set (from the stdout watcher) when a piped stdout's reader went away: serve on detached.
        self.detach_requested = False
        #: Chunks forwarded but not yet recorded: encoding waits until the line is quiet.
        self._backlog: list[tuple[str, bytes, float]] = []
        self.counters = {"in_bytes": 0, "out_bytes": 0, "out_dropped_no_client": 0, "in_dropped_no_board": 0}
        #: Bytes the Jetson left unread in the pty, discarded when it closed or reopened.
        self.stale_flushed = 0

    # ------------------------------------------------------------------ setup
    def start(self) -> str:
        """Open the board port (must be present now), the Jetson pty and the recording."""
        self._open_board(first=True)  # before the recording: a missing port leaves no empty file
        if self.opts.record:
            self.sink = open_sink(self.opts.record)
        pair = open_pty_pair(self.opts.baud)
        self.path = pair.path
        self.master = pair.master
        self._watch = OpenWatch(pair.master, pair.slave, self.path)
        if self._watch.polling:
            print(f"esp32emu tap: {self._watch.polling_notice()}", file=sys.stderr, flush=True)
        if self.opts.link:
            self._link = OwnedSymlink(self.opts.link)
            self._link.point_at(self.path)
        if self.opts.rfc2217 is not None:
            from esp32emu.tap_rfc2217 import TapRfc2217Server

            self.net = TapRfc2217Server(self, self.opts.rfc2217)
        meta = {
            "format": "esp32emu-recording",
            "version": FORMAT_VERSION,
            "source": "tap",
            "port": self.opts.port,
            "baud": self.opts.baud,
            **({"rfc2217": self.net.url} if self.net is not None else {}),
            "profile": "",
            "seed": 0,
            "wall_start": time.time(),
            "state": {},
        }
        self._record(Record(0, "meta", 0, meta))
        return self.path

    def _open_board(self, *, first: bool = False) -> bool:
        import serial

        try:
            ser = serial.Serial(os.path.realpath(self.opts.port), self.baud, timeout=0, exclusive=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            if first:
                raise TransportError(f"--port {self.opts.port}: cannot open: {exc}") from None
            return False
        self.board = ser
        self.board_fd = ser.fileno()
        os.set_blocking(self.board_fd, False)
        if not first:
            self._control({"action": "port", "state": "back", "port": self.opts.port})
            if self.client and self.opts.modem:
                self._control(
                    {"action": "modem", "dtr": True, "rts": True, "applied": _modem_lines(self.board_fd, True)}
                )
        return True

    def _board_lost(self, why: str) -> None:
        if self.board is not None:
            with contextlib.suppress(Exception):
                self.board.close()
        self.board = None
        self.board_fd = None
        self._control({"action": "port", "state": "lost", "why": why, "port": self.opts.port})
        self._next_reconnect = self.clock.ms() + self.opts.reconnect_s * 1000

    # ------------------------------------------------------------------ recording
    def _board_time(self, now: float) -> int:
        if self._board_t is None:
            return 0
        host, t = self._board_t
        return int(t + (now - host))

    def _record(self, rec: Record) -> None:
        if self.sink is not None:
            try:
                self.sink.write(rec)
            except RecordWriteError as exc:
                self._recording_stopped(exc)

    def _recording_stopped(self, exc: RecordWriteError) -> None:
        """A write error (a full disk...) ends the recording, never the forwarding."""
        self.sink = None
        self._backlog.clear()
        print(
            f"esp32emu tap: --record {self.opts.record} stopped: {exc}; the tap forwards on, "
            "and the file reads back up to the error",
            file=sys.stderr,
            flush=True,
        )

    def _control(self, data: dict[str, Any]) -> None:
        self._flush_backlog()  # keep the file in time order
        now = self.clock.ms()
        self._record(Record(round(now, 3), "control", self._board_time(now), data))

    def _record_serial(self, direction: str, data: bytes, now: float) -> None:
        """Queue a chunk for the recording; written when nothing waits to be forwarded."""
        if self.sink is not None:
            self._backlog.append((direction, data, now))

    def _flush_backlog(self) -> None:
        backlog, self._backlog = self._backlog, []
        for direction, data, now in backlog:
            self._write_serial(direction, data, now)

    def _write_serial(self, direction: str, data: bytes, now: float) -> None:
        ts = round(now, 3)
        self._record(Record(ts, "serial", self._board_time(now), data.decode("latin-1"), direction))
        if direction != "out":
            return
        for stream, payload in self._decoder.feed(data):
            if stream == Stream.TELEMETRY and isinstance(payload.get("t"), int):
                self._board_t = (now, payload["t"])
            self._record(Record(ts, stream, self._board_time(now), payload))

    # ------------------------------------------------------------------ the Jetson side
    def _opens_changed(self, *, ask: bool = False) -> None:
        """inotify: the Jetson opened or closed the pty; the first open arrives, the last close leaves.

        ``ask``: look even without an event (a quiet second: a client that opened during the
        watch's own look is found within it).
        """
        if self._watch is None or not (self._watch.changed() or ask):
            return
        in_use = self._watch.check()
        if not in_use and self.client:
            self._client_left()
        elif in_use and not self.client:
            self._client_arrived()

    def _client_arrived(self) -> None:
        self.client = True
        self._flush_stale()
        self.gate.attach()
        self._control({"action": "client", "state": "open"})
        self._follow_baud()
        if self.opts.modem and self.board_fd is not None:
            self._control({"action": "modem", "dtr": True, "rts": True, "applied": _modem_lines(self.board_fd, True)})

    def _flush_stale(self) -> None:
        """Board output the Jetson left unread is not for the next opener (a serial driver drops it)."""
        self.stale_flushed += flush_unread(None if self._watch is None else self._watch.held)

    def _client_left(self) -> None:
        self._from_jetson()  # what it wrote before closing still reaches the board
        self.client = False
        self.gate.detach()
        self._flush_stale()
        self._control({"action": "client", "state": "closed"})
        if self.opts.modem and self.board_fd is not None:
            self._control(
                {"action": "modem", "dtr": False, "rts": False, "applied": _modem_lines(self.board_fd, False)}
            )

    def _write_master(self, data: bytes) -> int:
        """What the pty takes of ``data`` without blocking (0 when the Jetson's queue is full)."""
        if self.master is None:
            return 0
        try:
            return os.write(self.master, data)
        except OSError:
            return 0

    def _follow_baud(self) -> None:
        """The pty's termios baud moved (the Jetson set it): the board port follows."""
        assert self.master is not None
        baud = baud_from_termios(self.master)
        if baud is None or baud == self._pty_baud:
            return
        self._pty_baud = baud
        self.jetson_baud(baud, "pty")

    def jetson_baud(self, baud: int, source: str) -> bool:
        """Set the board port to the baud a Jetson client asked for; recorded. False if the port refused."""
        if baud == self.baud:
            return True
        applied = True
        if self.board is not None:
            try:
                self.board.baudrate = baud
            except (ValueError, OSError, Exception):
                applied = False
        if applied:
            self.baud = baud
        record: dict[str, Any] = {"action": "baud", "baud": baud, "applied": applied}
        if source != "pty":
            record["source"] = source
        self._control(record)
        return applied

    def jetson_modem(self, dtr: bool | None, rts: bool | None, source: str) -> None:
        """DTR and/or RTS as a Jetson client set them, applied to the board port (pyserial); recorded."""
        applied = self.board is not None
        for name, value in (("dtr", dtr), ("rts", rts)):
            if value is None or self.board is None:
                continue
            try:
                setattr(self.board, name, value)
            except (OSError, ValueError, Exception):
                applied = False
        record: dict[str, Any] = {"action": "modem"}
        if dtr is not None:
            record["dtr"] = dtr
        if rts is not None:
            record["rts"] = rts
        self._control({**record, "applied": applied, "source": source})

    def net_client(self, state: str, **info: Any) -> None:
        """The RFC 2217 client connected or went: recorded like the pty's opens and closes."""
        self._control({"action": "client", "state": state, "via": "rfc2217", **info})

    def _from_jetson(self) -> None:
        assert self.master is not None
        try:
            data = os.read(self.master, _CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            data = b""
        if not data:
            return
        self._follow_baud()
        self.to_board(data)

    def to_board(self, data: bytes) -> None:
        """Jetson bytes (from the pty or the network client), forwarded at once, then recorded."""
        now = self.clock.ms()
        self.counters["in_bytes"] += len(data)
        if self.board_fd is not None and self._write_all(self.board_fd, data):
            self._record_serial("in", data, now)
            return
        # The board never got these (its port is away): not "in" bytes, or replay would feed them.
        self.counters["in_dropped_no_board"] += len(data)
        self._control({"action": "dropped", "dir": "in", "data": data.decode("latin-1")})

    def _write_all(self, fd: int, data: bytes) -> bool:
        """Write every byte to the board port (a real UART drains; wait for it rather than drop)."""
        view = memoryview(data)
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                select.select([], [fd], [], 0.05)
                continue
            except OSError as exc:
                self._board_lost(f"write: {exc.strerror or exc}")
                return False
            view = view[n:]
        return True

    # ------------------------------------------------------------------ the board side
    def _from_board(self, mask: int) -> None:
        assert self.board_fd is not None
        try:
            data = os.read(self.board_fd, _CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:
            self._board_lost(f"read: {exc.strerror or exc}")
            return
        if not data:
            if mask & (select.POLLHUP | select.POLLERR):
                self._board_lost("hangup")
            return
        now = self.clock.ms()
        self._opens_changed()  # a close not seen yet: nothing more may wait in the pty for the next opener
        if not self.client:
            self.counters["out_dropped_no_client"] += len(data)
        self.gate.feed(data)
        if self.net is not None:
            self.net.feed(data)
        self.counters["out_bytes"] += len(data)
        self._record_serial("out", data, now)

    # ------------------------------------------------------------------ the loop
    def stop(self) -> None:
        """Ask :meth:`serve` to return (signal-safe)."""
        with contextlib.suppress(OSError):
            os.write(self._stop_w, b"x")

    def serve(self) -> None:
        """Forward until :meth:`stop`."""
        assert self.master is not None and self._watch is not None
        while True:
            now = self.clock.ms()
            poller = select.poll()
            poller.register(self._stop_r, select.POLLIN)
            timeout = 1000.0
            if self._watch.fd is not None:
                poller.register(self._watch.fd, select.POLLIN)
            else:  # no inotify: the watch is asked every POLL_S instead
                timeout = POLL_S * 1000
                self._opens_changed()
            if self.client:
                poller.register(self.master, select.POLLIN | (select.POLLOUT if self.gate.pending else 0))
            if self.net is not None:
                self.net.register(poller)
            if self.board_fd is not None:
                poller.register(self.board_fd, select.POLLIN)
            else:
                if now >= self._next_reconnect and not self._open_board():
                    self._next_reconnect = now + self.opts.reconnect_s * 1000
                if self.board_fd is not None:
                    poller.register(self.board_fd, select.POLLIN)
                else:
                    timeout = min(timeout, self.opts.reconnect_s * 1000)
            try:
                ready = poller.poll(0 if self._backlog else timeout)
            except InterruptedError:
                continue
            if not ready:
                self._flush_backlog()
                self._opens_changed(ask=True)
                continue
            # opens and closes first: input and output that follow them belong to the new state
            watch_fd = self._watch.fd
            ready.sort(key=lambda item: item[0] != watch_fd)
            for fd, mask in ready:
                if fd == self._stop_r:
                    with contextlib.suppress(OSError):
                        os.read(self._stop_r, 64)
                    if self._watch.polling:  # a close in the last 50 ms is recorded before the tap ends
                        self._opens_changed(ask=True)
                    return
                if fd == watch_fd:
                    self._opens_changed()
                elif fd == self.master and self.client:
                    if mask & select.POLLOUT:
                        self.gate.finish()
                    if mask & select.POLLIN:
                        self._from_jetson()
                elif fd == self.board_fd:
                    self._from_board(mask)
                elif self.net is not None:
                    self.net.handle(fd, mask)

    def summary(self) -> str:
        """One line for stderr at exit: what crossed and what was dropped."""
        c = self.counters
        return (
            f"esp32emu tap: stopped; {c['in_bytes']} B Jetson->board, {c['out_bytes']} B board->Jetson; "
            f"dropped {self.gate.dropped_lines} whole lines ({self.gate.dropped_bytes} B) the Jetson was not "
            f"reading, {c['out_dropped_no_client']} B while no client had the port open, "
            f"{self.stale_flushed} B left unread at a close; {c['in_dropped_no_board']} B Jetson->board "
            "while the board port was away"
        )

    def close(self) -> None:
        """Release the pty, the link, the board port and finish the recording. Idempotent."""
        if self.net is not None:
            self.net.close()
        if self.board is not None:
            with contextlib.suppress(Exception):
                self.board.close()
            self.board = None
            self.board_fd = None
        if self._watch is not None:
            self._watch.close()
            self._watch = None
        if self.master is not None:
            os.close(self.master)
            self.master = None
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.remove()
            self._link = None
        if self.sink is not None:
            counts = {
                **self.counters,
                "out_stall_lines": self.gate.dropped_lines,
                "out_stall_bytes": self.gate.dropped_bytes,
                "stale_flushed_bytes": self.stale_flushed,
            }
            if self.net is not None:
                counts["net_stall_lines"] = self.net.gate.dropped_lines
                counts["net_bad_sequences"] = self.net.bad_sequences
            self._control({"action": "tap", "state": "stopped", **counts})  # flushes the backlog
        if self.sink is not None:  # unless that last record met a write error
            try:
                self.sink.close()
            except RecordWriteError as exc:
                self._recording_stopped(exc)
            self.sink = None
        for fd in (self._stop_r, self._stop_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._stop_r = self._stop_w = -1


def _detach(out: TextIO) -> None:
    """Leave a ``PORT=$(esp32emu tap ... | head -1)`` pipeline: the parent exits, the child serves."""
    if os.fork() > 0:
        os._exit(0)
    os.setsid()
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, out.fileno())
        os.close(devnull)


def _piped_stdout(tap: Tap) -> int | None:
    """The stdout descriptor when it is a pipe (whose reader may go away), else None."""
    try:
        fd = tap.out.fileno()
        return fd if stat.S_ISFIFO(os.fstat(fd).st_mode) else None
    except (AttributeError, OSError, ValueError):
        return None


def _watch_stdout(tap: Tap) -> None:
    """Detach once a piped stdout's reader is gone (a helper thread; the fork happens in it).

    With ``--exit-with-parent`` the tap stops instead, and also when the process that started it
    exits (:mod:`esp32emu.parent_watch`): its pidfd is polled beside the pipe, or ``getppid()``
    at each check where there is no pidfd.
    """
    fd = _piped_stdout(tap)
    parent = None
    if tap.opts.exit_with_parent:
        from esp32emu.parent_watch import ParentWatch

        parent = ParentWatch()
    elif fd is None:
        return
    import threading

    def watch() -> None:
        poller = select.poll()
        if fd is not None:
            poller.register(fd, 0)
        if parent is not None and parent.fd is not None:
            poller.register(parent.fd, select.POLLIN)
        while tap.master is not None:
            ready = poller.poll(_STDOUT_CHECK_S * 1000)
            if parent is not None and (ready or parent.gone()):
                print("esp32emu tap: the process that started it has exited; stopping", file=sys.stderr, flush=True)
                tap.stop()
                parent.close()
                return
            if ready:
                tap.detach_requested = True
                tap.stop()  # the forwarding loop returns, run() forks and serves on
                return

    threading.Thread(target=watch, name="esp32emu-tap-stdout", daemon=True).start()


def _parser() -> Any:
    import argparse

    p = argparse.ArgumentParser(
        prog="esp32emu tap",
        description="Transparent serial proxy between the Jetson software and a real board, recording both ways.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""\
The first stdout line is the pty the Jetson software opens (as from 'esp32emu --pty').

examples:
  esp32emu tap --port /dev/esp32 --pty --link /tmp/esp32 --record session.jsonl
  esp32emu replay session.jsonl          # the same session against the emulator
""",
    )
    p.add_argument("--port", required=True, metavar="DEVICE", help="the board's serial port (e.g. /dev/esp32)")
    p.add_argument("--baud", type=int, default=115200, metavar="N", help="initial baud (default: %(default)s)")
    p.add_argument("--pty", action="store_true", help="serve the Jetson side on a pty (always served)")
    p.add_argument("--link", metavar="PATH", help="keep a symlink PATH pointing at the pty")
    p.add_argument(
        "--rfc2217",
        metavar="HOST:PORT",
        help="also serve the Jetson side as rfc2217://HOST:PORT (carries baud, DTR and RTS; port 0 picks one)",
    )
    p.add_argument("--record", metavar="FILE", help="record both directions (.jsonl, or .mcap)")
    p.add_argument("--reconnect-ms", type=float, default=200.0, metavar="MS", help="retry period for a vanished port")
    p.add_argument("--no-modem", action="store_true", help="leave DTR/RTS alone when the Jetson opens/closes")
    p.add_argument("--foreground", action="store_true", help="never detach from a pipeline")
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started the tap exits, however it exits; never detach",
    )
    return p


def main(argv: list[str]) -> int:
    """Entry point of ``esp32emu tap``."""
    args = _parser().parse_args(argv)
    if args.baud <= 0 or args.reconnect_ms <= 0:
        print("esp32emu tap: --baud and --reconnect-ms must be positive", file=sys.stderr)
        return 2
    opts = TapOptions(
        port=args.port,
        baud=args.baud,
        link=args.link,
        record=args.record,
        reconnect_s=args.reconnect_ms / 1000,
        modem=not args.no_modem,
        foreground=args.foreground,
        exit_with_parent=args.exit_with_parent,
        rfc2217=args.rfc2217,
    )
    from esp32emu.errors import EmuError

    tap = Tap(opts)
    try:
        return _run_detaching(tap)
    except (EmuError, OSError) as exc:
        print(f"esp32emu tap: {exc}", file=sys.stderr)
        return 2


def _run_detaching(tap: Tap) -> int:
    """Start, print the pty path (flushed), forward until SIGINT/SIGTERM, clean up.

    A stop caused by a vanished stdout reader (``| head -1``) forks and serves on instead.
    """
    previous = {sig: signal.signal(sig, lambda *_: tap.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            tap.start()
        except BaseException:
            tap.close()
            raise
        try:
            try:
                print(tap.path, file=tap.out, flush=True)
                if tap.net is not None:
                    print(tap.net.url, file=tap.out, flush=True)
            except BrokenPipeError:
                if tap.opts.exit_with_parent:
                    return 0  # the parent that held the pipe is gone: nothing to serve
                if not tap.opts.foreground:
                    _detach(tap.out)
            else:
                if tap.opts.exit_with_parent or not tap.opts.foreground:
                    _watch_stdout(tap)
            also = f" and {tap.net.url}" if tap.net is not None else ""
            print(f"esp32emu tap: {tap.opts.port} <-> {tap.path}{also}", file=sys.stderr, flush=True)
            while True:
                tap.serve()
                if not tap.detach_requested:
                    break
                tap.detach_requested = False
                _detach(tap.out)
        finally:
            tap.close()
            with contextlib.suppress(OSError, ValueError):
                print(tap.summary(), file=sys.stderr, flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
