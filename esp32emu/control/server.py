"""The control socket server: many clients, request/reply, and subscription streams.

It runs on the daemon's loop, so every callback here takes time from the board. The rules that
keep a misbehaving client from costing the board its period:

- **Bounded output.** Each client has a queue of at most :data:`QUEUE_LIMIT` stream messages; a
  subscriber that stops reading loses its oldest messages, telemetry/motor/serial samples
  before events (counted, and the count rides on every later message as ``dropped``). Once
  the kernel buffer is full a client is only appended to until the selector says it is
  writable again: no syscall per message for a stalled reader.
- **Encode once.** A broadcast is serialised once for every client that has dropped nothing.
- **Backpressure on requests.** Replies are never dropped, so a client that sends requests but
  does not read the replies is no longer read from once its queue is full.
- **Bounded work per wake-up.** At most :data:`REQUESTS_PER_WAKE` requests are handled per
  client per loop iteration; the rest wait for the next iteration, after the board has run.
  Received bytes are split into lines once, as they arrive, so a deep pipeline costs the same
  per request as a single one; a client with :data:`PENDING_LIMIT` bytes of requests waiting
  is not read from until most are answered.
- **History from boot.** Events (and the control log) are few, so every one since the daemon
  started is kept, as the JSON line it was sent as, and a ``subscribe`` with ``"history":
  true`` gets them replayed, in order, right after its reply and before any live message: a
  client that connects late (a loaded CI machine) still sees ``boot`` and ``ready``. The lines
  kept add up to at most :data:`HISTORY_BYTES`, hours of ordinary use; a fault storm (a
  control message per fault set or cleared, the events it causes) reaches that in a minute
  or two, and from then on the oldest go (``lost`` in the reply) and the memory stays put.
  Kept as dicts and by count (20,000), the history grew the daemon by 0.4-0.8 MB a minute
  for the first 10-20 minutes of a storm, to 8 MB.
- **Bounded connections and input.** At most :data:`MAX_CLIENTS` connections are served at
  once; the next one gets one JSON error line and is closed. Request bytes received and not
  yet answered (unfinished lines and the pipeline behind them) are held up to
  :data:`MAX_BUFFERED` across all connections; past it, the connection holding the most is
  sent one error line and closed (its buffers freed at once), so a crowd of clients each
  sending most of a 1 MiB request cannot take the daemon's memory. ``state``'s ``control``
  section shows the figures. Neither cap is near what a real user does: a test run holds two
  or three connections, and a request is a few hundred bytes.
- **One reply per request.** A line longer than :data:`MAX_REQUEST` bytes gets exactly one
  ``request too long`` reply; the rest of it is discarded up to its newline, never parsed.
- **Nothing escapes.** A request that trips an unexpected exception gets an error reply; a
  client that vanishes (mid-request, mid-reply) is dropped and forgotten; running out of file
  descriptors pauses accepting instead of spinning on a readable listening socket.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import itertools
import json
import socket
import sys
from typing import Any

from esp32emu.emulator import Emission, Emulator
from esp32emu.errors import ControlError
from esp32emu.owned_paths import OwnedSocket
from esp32emu.port_claims import BoundSocket, bind_control_socket
from esp32emu.runtime import Loop
from esp32emu.streams import Stream

__all__ = [
    "HISTORY_BYTES",
    "MAX_BUFFERED",
    "MAX_CLIENTS",
    "MAX_REQUEST",
    "PENDING_LIMIT",
    "QUEUE_LIMIT",
    "REQUESTS_PER_WAKE",
    "ControlServer",
    "preload_control_plane",
]

#: Stream messages kept per client before the oldest are dropped (~20 s of every stream).
QUEUE_LIMIT = 4096
#: Requests handled per client per loop iteration.
REQUESTS_PER_WAKE = 32
#: Bytes of event-stream and control-stream lines kept since the daemon started, for late
#: subscribers (about 3,000 messages, some 600 KB of memory in all; the oldest go first once it is full).
HISTORY_BYTES = 256 << 10
#: The streams whose messages are kept in the history (telemetry and motor frames are not).
HISTORY_STREAMS = (Stream.EVENT, Stream.CONTROL)
#: Bytes of received, not yet answered requests per client before it is no longer read from.
PENDING_LIMIT = 8 << 20
#: Longest request line; a longer one is answered once with "request too long" and skipped.
MAX_REQUEST = 1 << 20
#: Connections served at once; one more is sent an error line and closed. (This project's own
#: tests hold about 70 at once; a real setup holds a handful.)
MAX_CLIENTS = 128
#: Request bytes received and not yet answered, across all connections (room for two clients at
#: their own :data:`PENDING_LIMIT`); past it the connection holding the most is closed.
MAX_BUFFERED = 16 << 20
_ACCEPT_PAUSE_S = 0.1


class _Client:
    """One connection: its buffers, subscriptions and drop count."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.fd = sock.fileno()
        self.inbuf = bytearray()  # the start of a request whose newline has not arrived yet
        self.lines: collections.deque[bytes] = collections.deque()  # complete requests, in order
        self.skipping = False  # inside a too-long request: discard up to its newline
        self.pending_bytes = 0  # total length of ``lines``
        self.out: collections.deque[bytes] = collections.deque()
        self.partial = b""
        self.streams: set[str] = set()
        self.dropped = 0
        self.writing = False  # a writer callback is registered: the kernel buffer is full
        self.reading = True
        self.closing = False  # peer half-closed: flush what is queued, then close
        self.scheduled = False  # leftover requests will be handled next iteration
        self.handling = False  # _handle_lines is on the stack (a reply's flush must not recurse into it)

    @property
    def pending(self) -> bool:
        return bool(self.out or self.partial)


class ControlServer:
    """Serve the control protocol on a Unix socket at ``path`` (mode 0600).

    ``bound``: the socket already bound and listening there (the plain start's); else
    :meth:`start` binds it.
    """

    def __init__(self, emu: Emulator, loop: Loop, path: str, *, bound: BoundSocket | None = None) -> None:
        self.emu = emu
        self.loop = loop
        self.path = path
        self._bound = bound
        self.clients: dict[int, _Client] = {}
        self.sock: socket.socket | None = None
        self._serial_tap_on = False
        self._accepting = False
        #: (stream, the JSON line sent for it) of every event and control message, oldest first.
        self.history: collections.deque[tuple[str, bytes]] = collections.deque()
        self.history_bytes = 0  # the lines' total length: at most HISTORY_BYTES
        self.history_total = 0
        for item in emu.boot_emissions:
            self._on_emission(item)
        self._owned: OwnedSocket | None = None
        self.stats = {
            "accepted": 0,
            "requests": 0,
            "dropped_clients": 0,
            "internal_errors": 0,
            "refused_connections": 0,
            "closed_over_buffer": 0,
        }

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        bound, self._bound = self._bound or bind_control_socket(self.path), None
        self._owned = bound.owned
        self.sock = socket.socket(fileno=bound.fd)
        self._resume_accept()
        self.emu.add_listener(self._on_emission)
        self.emu.state_sections["control"] = self.figures

    def figures(self) -> dict[str, int]:
        """``state``'s ``control`` section: connections and buffered request bytes, with their caps."""
        return {
            "clients": len(self.clients),
            "max_clients": MAX_CLIENTS,
            "buffered_bytes": self.buffered_bytes(),
            "max_buffered_bytes": MAX_BUFFERED,
            "refused_connections": self.stats["refused_connections"],
            "closed_over_buffer": self.stats["closed_over_buffer"],
        }

    def buffered_bytes(self) -> int:
        """Request bytes received and not yet answered, over every connection."""
        return sum(len(c.inbuf) + c.pending_bytes for c in self.clients.values())

    def close(self) -> None:
        self.emu.state_sections.pop("control", None)
        self.emu.remove_listener(self._on_emission)
        if self._serial_tap_on:
            self.emu.serial.taps.remove(self._on_serial)
            self._serial_tap_on = False
        for fd in list(self.clients):
            self._drop(fd)
        if self._bound is not None:  # adopted, never started
            with contextlib.suppress(OSError):
                self._bound.close()
            self._bound = None
        if self.sock is not None:
            self.loop.remove_reader(self.sock.fileno())
            self.sock.close()
            self.sock = None
            if self._owned is not None:
                with contextlib.suppress(OSError):
                    self._owned.remove()  # only the socket we bound, never what replaced it

    # ------------------------------------------------------------------ clients
    def _resume_accept(self) -> None:
        if self.sock is not None and not self._accepting:
            self._accepting = True
            self.loop.add_reader(self.sock.fileno(), self._accept, after_input=True)

    def _accept(self) -> None:
        assert self.sock is not None
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    # The connection stays in the backlog and the socket stays readable: stop
                    # watching it for a while rather than wake up for it in a tight loop.
                    self._accepting = False
                    self.loop.remove_reader(self.sock.fileno())
                    self.loop.call_later(_ACCEPT_PAUSE_S, self._resume_accept)
                return
            conn.setblocking(False)
            if len(self.clients) >= MAX_CLIENTS:
                self._turn_away(conn)
                continue
            client = _Client(conn)
            self.clients[client.fd] = client
            self.stats["accepted"] += 1
            self._watch(client)

    def _turn_away(self, conn: socket.socket) -> None:
        """One connection past :data:`MAX_CLIENTS`: one error line, then closed."""
        self.stats["refused_connections"] += 1
        error = (
            f"too many control connections: {MAX_CLIENTS} are open, the most this daemon serves at "
            "once; this one is closed (close another and connect again)"
        )
        with contextlib.suppress(OSError):
            conn.send(_encode({"ok": False, "error": error}))
            conn.recv(65536)  # what it sent already: closing with it unread would reset the peer
        conn.close()

    def _watch(self, client: _Client) -> None:
        self.loop.add_reader(client.fd, lambda: self._readable(client), after_input=True)

    def _drop(self, fd: int) -> None:
        client = self.clients.pop(fd, None)
        if client is None:
            return
        self.stats["dropped_clients"] += 1
        self.loop.remove_reader(fd)
        self.loop.remove_writer(fd)
        client.sock.close()
        client.out.clear()
        if client.streams:
            self._update_serial_tap()

    def _readable(self, client: _Client) -> None:
        if self.clients.get(client.fd) is not client:
            return
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(client.fd)
            return
        if not data:
            self._peer_closed(client)
            return
        self._split(client, data)
        self._handle_lines(client)
        if self.buffered_bytes() > MAX_BUFFERED:
            self._shed_buffered()

    def _shed_buffered(self) -> None:
        """Over :data:`MAX_BUFFERED`: close the connections holding the most until back under it.

        Each is sent one error line after the replies it already has coming, its unanswered
        requests are discarded at once, and it is closed when that line has gone out.
        """
        total = self.buffered_bytes()
        while total > MAX_BUFFERED:
            client = max(self.clients.values(), key=lambda c: len(c.inbuf) + c.pending_bytes)
            total -= len(client.inbuf) + client.pending_bytes
            self.stats["closed_over_buffer"] += 1
            client.inbuf.clear()
            client.lines.clear()
            client.pending_bytes = 0
            client.skipping = False
            self._set_reading(client, False)
            client.closing = True
            error = (
                f"control socket full: more than {MAX_BUFFERED} bytes of requests are waiting across all "
                "connections, this one holding the most; it is closed and its unanswered requests dropped"
            )
            self._send(client, {"ok": False, "error": error}, force=True)

    def _split(self, client: _Client, data: bytes) -> None:
        """Append received bytes: complete lines to ``client.lines``, the unfinished tail to ``inbuf``."""
        start = 0
        if client.skipping:
            nl = data.find(b"\n")
            if nl < 0:
                return
            client.skipping = False
            start = nl + 1
        while True:
            nl = data.find(b"\n", start)
            if nl < 0:
                break
            if client.inbuf:
                client.inbuf += data[start:nl]
                line = bytes(client.inbuf)
                client.inbuf.clear()
            else:
                line = data[start:nl]
            client.lines.append(line)  # a too-long one is answered as such in _handle_lines
            client.pending_bytes += len(line)
            start = nl + 1
        client.inbuf += data[start:]
        if len(client.inbuf) > MAX_REQUEST:
            client.inbuf.clear()
            client.skipping = True
            client.lines.append(_TOO_LONG)  # answered "request too long", in order
            client.pending_bytes += len(_TOO_LONG)
        if client.pending_bytes >= PENDING_LIMIT:
            self._set_reading(client, False)  # resumed once the backlog is answered

    def _peer_closed(self, client: _Client) -> None:
        """EOF: answer what was already asked, then forget the client.

        A last request without its newline counts too: ``printf '{"cmd":"ping"}' | socat -
        UNIX-CONNECT:...`` shuts its side after the bytes, and silence would look like a hang.
        """
        self._set_reading(client, False)
        client.closing = True
        if client.inbuf.strip() and not client.skipping:
            client.lines.append(bytes(client.inbuf))
            client.pending_bytes += len(client.inbuf)
        client.inbuf.clear()
        self._handle_lines(client)

    def _handle_lines(self, client: _Client) -> None:
        if client.handling:
            return
        client.handling = True
        try:
            self._handle_some_lines(client)
        finally:
            client.handling = False

    def _handle_some_lines(self, client: _Client) -> None:
        handled = 0
        lines = client.lines
        while lines and self.clients.get(client.fd) is client:
            if handled >= REQUESTS_PER_WAKE:
                if not client.scheduled:
                    client.scheduled = True
                    self.loop.call_later(0.0, lambda: self._continue(client))
                return
            line = lines.popleft()
            client.pending_bytes -= len(line)
            if line is _TOO_LONG or len(line) > MAX_REQUEST:
                self.stats["requests"] += 1
                self._send(client, {"ok": False, "error": f"request too long (limit {MAX_REQUEST} bytes)"}, force=True)
                handled += 1
            elif line.strip():
                self._request(client, line)
                handled += 1
            if not client.closing and len(client.out) >= QUEUE_LIMIT:
                self._set_reading(client, False)  # resumed by _flush once the replies drain
                return
        if self.clients.get(client.fd) is not client:
            return
        if client.closing:
            if not client.pending:
                self._drop(client.fd)
        elif not client.reading and len(client.out) < QUEUE_LIMIT // 2 and client.pending_bytes < PENDING_LIMIT // 2:
            self._set_reading(client, True)  # the request backlog that paused reading is answered

    def _continue(self, client: _Client) -> None:
        client.scheduled = False
        if self.clients.get(client.fd) is client:
            self._handle_lines(client)

    def _set_reading(self, client: _Client, on: bool) -> None:
        if on == client.reading or self.clients.get(client.fd) is not client:
            return
        client.reading = on
        if on:
            self._watch(client)
        else:
            self.loop.remove_reader(client.fd)

    def _request(self, client: _Client, line: bytes) -> None:
        # The request vocabulary is not needed to serve the port: the daemon imports it right
        # after announcing the port (see preload_control_plane), so a request never waits on it.
        from esp32emu.control.protocol import handle_request, parse_request

        self.stats["requests"] += 1
        self.emu.sync()
        try:
            req = parse_request(line)
            if req["cmd"] == "subscribe":
                reply, replay = self._subscribe(client, req)
                self._send(client, reply, force=True)
                for data in replay:  # before any live message: nothing is missed, nothing twice
                    self._enqueue(client, data, force=True)
                return
            elif req["cmd"] == "shutdown":  # the daemon stops as on SIGTERM, after this reply
                from esp32emu.control.actions import ACTIONS

                ACTIONS["shutdown"].validate(req)  # a field it does not take is refused, not a stop
                self.loop.stop()
                reply = {"ok": True, "shutdown": True}
            else:
                reply = handle_request(self.emu, req)
        except ControlError as exc:
            reply = {"ok": False, "error": str(exc)}
        except Exception as exc:  # a bug must cost one request, never the daemon
            self.stats["internal_errors"] += 1
            print(f"esp32emu: control request {line[:200]!r} failed: {exc!r}", file=sys.stderr)
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        self._send(client, reply, force=True)

    def _subscribe(self, client: _Client, req: dict[str, Any]) -> tuple[dict[str, Any], list[bytes]]:
        """Subscribe ``client``; returns the reply and the history messages to send after it."""
        from esp32emu.control.actions import ACTIONS

        fields = ACTIONS["subscribe"].validate(req)
        history = fields["history"]
        client.streams = {str(s) for s in fields["streams"]}
        self._update_serial_tap()
        reply: dict[str, Any] = {"ok": True, "streams": sorted(client.streams), "state": self.emu.state()}
        replay: list[bytes] = []
        if history:
            replay = [_as_history(line) for stream, line in self.history if stream in client.streams]
            reply["history"] = {"replayed": len(replay), "lost": self.history_total - len(self.history)}
        return reply, replay

    def _update_serial_tap(self) -> None:
        want = any("serial" in c.streams for c in self.clients.values())
        if want and not self._serial_tap_on:
            self.emu.serial.taps.append(self._on_serial)
        elif not want and self._serial_tap_on:
            self.emu.serial.taps.remove(self._on_serial)
        self._serial_tap_on = want

    # ------------------------------------------------------------------ output
    def _send(self, client: _Client, msg: dict[str, Any], *, force: bool = False) -> None:
        self._enqueue(client, _encode(msg), force=force)

    def _enqueue(self, client: _Client, data: bytes, *, force: bool = False) -> None:
        if not force and len(client.out) >= QUEUE_LIMIT:
            _drop_oldest(client.out)
            client.dropped += 1
        client.out.append(data)
        if not client.writing:  # else the writer callback sends it when the socket drains
            self._flush(client)

    def _flush(self, client: _Client) -> None:
        fd = client.fd
        if self.clients.get(fd) is not client:
            return
        while client.out or client.partial:
            if not client.partial:
                client.partial = client.out.popleft()
            try:
                n = client.sock.send(client.partial)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # EPIPE / ECONNRESET: the client went away mid-reply
                self._drop(fd)
                return
            client.partial = client.partial[n:]
        pending = client.pending
        if pending and not client.writing:
            client.writing = True
            self.loop.add_writer(fd, lambda: self._flush(client))
        elif not pending and client.writing:
            client.writing = False
            self.loop.remove_writer(fd)
        if client.closing:
            if not pending and not client.scheduled:
                self._drop(fd)
        elif not client.reading and len(client.out) < QUEUE_LIMIT // 2:
            self._handle_lines(client)  # answers the backlog, resumes reading once it is small

    def _broadcast(self, stream: str, msg: dict[str, Any], plain: bytes | None = None) -> None:
        """Send ``msg`` to the subscribers of ``stream`` (``plain``: it already encoded)."""
        for client in list(self.clients.values()):
            if stream not in client.streams:
                continue
            if client.dropped:
                self._enqueue(client, _encode({**msg, "dropped": client.dropped}))
            else:
                if plain is None:
                    plain = _encode(msg)
                self._enqueue(client, plain)

    def _remember(self, stream: str, line: bytes) -> None:
        """Keep ``line`` for late subscribers, letting the oldest go beyond :data:`HISTORY_BYTES`."""
        history = self.history
        history.append((stream, line))
        self.history_total += 1
        self.history_bytes += len(line)
        while self.history_bytes > HISTORY_BYTES:
            self.history_bytes -= len(history.popleft()[1])

    def _on_emission(self, item: Emission) -> None:
        kind = item.kind
        if kind in ("event", "text", "control"):  # kept in the history; a text line rides the event stream
            stream = Stream.CONTROL if kind == "control" else Stream.EVENT
            msg = {"type": kind, "t": item.t, "data": item.data}
            line = _encode(msg)
            self._remember(stream, line)
            if self.clients:
                self._broadcast(stream, msg, line)
            return
        if not self.clients:
            return
        if kind == "motor":
            self._broadcast(Stream.MOTOR, {"type": kind, **item.data})
        elif kind == "telemetry":
            self._broadcast(Stream.TELEMETRY, {"type": kind, "t": item.t, "data": item.data})

    def _on_serial(self, direction: str, data: bytes) -> None:
        self._broadcast(
            Stream.SERIAL,
            {"type": "serial", "t": self.emu.board_ms, "dir": direction, "data": data.decode("latin-1")},
        )


#: Stands in ``client.lines`` for a request that was too long to keep.
_TOO_LONG = b"\x00too long\x00"


#: Stream messages that are samples of a continuous signal: a slow subscriber loses these first.
_SAMPLES = (b'{"type":"telemetry"', b'{"type":"motor"', b'{"type":"serial"')
_SAMPLE_SCAN = 64


def _drop_oldest(out: collections.deque[bytes]) -> None:
    """Make room in a full queue: drop the oldest telemetry/motor/serial sample near its head.

    Events (``ready``, ``armed``...) and control messages are what a slow test waits for and
    cannot be re-read from the next sample, so they go only when the head of the queue holds
    nothing else; the queue stays bounded either way.
    """
    for i, data in enumerate(itertools.islice(out, _SAMPLE_SCAN)):
        if data.startswith(_SAMPLES):
            del out[i]
            return
    out.popleft()


def _encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":"), default=str).encode() + b"\n"


def _as_history(line: bytes) -> bytes:
    """A kept line as it is replayed: the same object with ``"history":true`` last."""
    return line[:-2] + b',"history":true}\n'


def preload_control_plane() -> None:
    """Import the control plane's request handling (its verbs, the request decoder) now.

    ``esp32emu --pty`` announces its port before these are imported (they are not needed to
    open the port) and calls this right after, before the board's clock starts: an import
    inside the first request would take time from the board.
    """
    import esp32emu.control.protocol  # noqa: F401  (imports esp32emu.control.actions)
