"""``--foxglove [HOST:]PORT``: the board live in Foxglove, over the ``foxglove.websocket.v1`` protocol.

The server is the ``foxglove-sdk`` package's (the ``foxglove`` extra); the Foxglove app connects
to ``ws://HOST:PORT``. Its channels are the MCAP recording's, from the same table
(:mod:`esp32emu.foxglove_topics`): the recorder that writes a ``.mcap`` file feeds the live
server here through :class:`LiveSink`, so a live session and a recording hold the same topics,
schemas and message bodies, with wall-clock log times.

Why a viewer never slows the board or its serial client: the board's loop only hands each
message to the SDK (``Channel.log`` queues it and returns); the SDK's own threads send it, each
viewer with a bounded backlog of :data:`BACKLOG` messages whose oldest are dropped when the
viewer stops reading (a stalled or vanished viewer costs its own messages, nobody else's). A
topic no viewer subscribed to is not even encoded.

Commands: a viewer may publish on ``/esp32emu/command`` (client publish, JSON) the control
socket's requests, e.g. ``{"cmd": "fault", "name": "imu_stuck"}``. They are queued by the SDK's
thread and applied on the board's loop, validated by the control plane's catalogue exactly as on
the socket; each outcome is sent back as a status message (``info`` accepted, ``error`` refused
with the reason). A bad command changes nothing, and nothing a viewer sends can stop the board.
"""

from __future__ import annotations

import collections
import contextlib
import ipaddress
import json
import os
import sys
import threading
from typing import TYPE_CHECKING, Any

from esp32emu.errors import ControlError, ControlRefused, EmuError
from esp32emu.foxglove_topics import CHANNELS, COMMAND_TOPIC, TopicMessages
from esp32emu.record import Record, Recorder

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator
    from esp32emu.foxglove_scene import RobotShape
    from esp32emu.runtime import Loop

__all__ = [
    "BACKLOG",
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "INSTALL_HINT",
    "MAX_COMMAND_BYTES",
    "MAX_WAITING_COMMANDS",
    "FoxgloveError",
    "FoxgloveLive",
    "LiveSink",
    "available",
    "check_address",
    "is_loopback",
    "parse_address",
]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
INSTALL_HINT = "--foxglove needs the foxglove extra: pip install 'esp32emu[foxglove]'"
#: Messages kept per viewer that has not read them yet (about 2 s of every topic); beyond it the
#: oldest are dropped for that viewer only.
BACKLOG = 1024
#: Commands received and not yet applied; one more is refused at once (the board's loop applies
#: :data:`COMMANDS_PER_WAKE` per wake-up, so only a flood comes near it).
MAX_WAITING_COMMANDS = 256
COMMANDS_PER_WAKE = 32
#: Longest command message, as the control socket's longest request line.
MAX_COMMAND_BYTES = 1 << 20


class FoxgloveError(EmuError):
    """The Foxglove server cannot start (a bad address, the port in use, the extra missing)."""


def available() -> bool:
    """Whether the ``foxglove-sdk`` package is installed and imports (its compiled core loads)."""
    try:
        import foxglove.websocket  # noqa: F401
    except ImportError:
        return False
    return True


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` as (host, port); the host defaults to loopback. ValueError says what is wrong."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]")  # [::1]:8765
    if not host:
        raise ValueError(f"{text!r}: no host before ':' (give HOST:PORT or PORT)")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"{text!r}: the port must be a number from 0 to 65535")
    return host, int(port_text)


def is_loopback(host: str) -> bool:
    """Whether ``host`` reaches this machine only (``localhost`` or a loopback address)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(host: str, port: int) -> None:
    """FoxgloveError now if ``host``:``port`` cannot be served (in use, not this machine's address)."""
    import socket

    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        with socket.socket(infos[0][0], socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(infos[0][4])
    except OSError as exc:
        raise FoxgloveError(f"--foxglove {host}:{port}: cannot serve: {exc.strerror or exc}") from None


class LiveSink:
    """The recorder's sink for the live server: each record becomes the messages of the Foxglove
    topics (:class:`~esp32emu.foxglove_topics.TopicMessages`), logged on the channels that have a
    subscriber."""

    def __init__(self, channels: dict[str, Any]) -> None:
        self.channels = channels
        self.topics = TopicMessages()
        self.sent = 0
        self.errors = 0

    def begin(self, wall_start_ns: int, shape: RobotShape | None) -> None:
        self.topics.wall_start_ns = wall_start_ns
        self.topics.shape = shape

    def _wanted(self, topic: str) -> bool:
        return bool(self.channels[topic].has_sinks())

    def write(self, rec: Record) -> None:
        for topic, ns, body in self.topics.messages(rec, self._wanted):
            try:
                self.channels[topic].base.log(json.dumps(body, separators=(",", ":"), default=str).encode(), ns)
            except Exception:  # the SDK's refusal costs this message, never the board
                self.errors += 1
            else:
                self.sent += 1

    def close(self) -> None:
        """Nothing to finish: the channels close with the server."""

    def abandon(self) -> None:
        """Nothing to let go of."""


class _Listener:
    """The SDK's callbacks, on its threads: they only note subscriptions and queue commands."""

    def __init__(self, live: FoxgloveLive) -> None:
        self._live = live
        self._lock = threading.Lock()
        self.adverts: dict[tuple[int, int], str] = {}  # (client id, client channel id) -> topic
        self.subscriptions: set[tuple[int, int]] = set()  # (client id, channel id)

    def viewers(self) -> int:
        with self._lock:
            return len({client for client, _ in self.subscriptions})

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.subscriptions.add((client.id, channel.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.subscriptions.discard((client.id, channel.id))

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.adverts[(client.id, channel.id)] = channel.topic

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        with self._lock:
            self.adverts.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            topic = self.adverts.get((client.id, client_channel_id))
        self._live.received(client.id, topic, bytes(data))


class FoxgloveLive:
    """The live Foxglove server of one board, on ``host``:``port`` (port 0: any free port)."""

    def __init__(self, emu: Emulator, loop: Loop, host: str, port: int) -> None:
        self.emu = emu
        self.loop = loop
        self.host = host
        self.port = port
        self.url = ""
        self._server: Any = None
        self._sink: LiveSink | None = None
        self._recorder: Recorder | None = None
        self._listener = _Listener(self)
        self._commands: collections.deque[tuple[int, bytes]] = collections.deque()
        self._wake_r = self._wake_w = -1
        self._context: Any = None
        self._status_level: Any = None  # foxglove.websocket.StatusLevel, once the SDK is imported
        self.stats = {"commands_accepted": 0, "commands_refused": 0}

    def start(self) -> str:
        """Serve; returns the ``ws://`` URL. FoxgloveError when the extra is missing or the port is taken."""
        try:
            import foxglove
            from foxglove.websocket import Capability, StatusLevel
        except ImportError:
            raise FoxgloveError(INSTALL_HINT) from None
        self._status_level = StatusLevel
        # kept for the server's life: once the Python context is collected, the server it was
        # given advertises no channel to a viewer that connects
        self._context = context = foxglove.Context()
        channels = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode()),
                message_encoding="json",
                context=context,
            )
            for topic, (name, schema) in CHANNELS.items()
        }
        listener: Any = self._listener  # the SDK's ServerListener protocol, whose methods it has
        try:
            self._server = foxglove.start_server(
                name="esp32emu",
                host=self.host,
                port=self.port,
                capabilities=[Capability.ClientPublish],
                supported_encodings=["json"],
                server_listener=listener,
                context=context,
                message_backlog_size=BACKLOG,
            )
        except Exception as exc:  # the SDK raises its own error types (address in use, bad host)
            raise FoxgloveError(f"--foxglove {self.host}:{self.port}: cannot serve: {exc}") from None
        self.port = int(self._server.port)
        shown = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"ws://{shown}:{self.port}"
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self.loop.add_reader(self._wake_r, self._apply_waiting, after_input=True)
        self._sink = LiveSink(channels)
        self._recorder = Recorder(self.emu, self._sink, self.url)
        self._recorder.start()
        self.emu.state_sections["foxglove"] = self.figures
        return self.url

    def has_viewers(self) -> bool:
        """Whether a viewer is subscribed to any channel now."""
        return self._listener.viewers() > 0

    def figures(self) -> dict[str, Any]:
        """``state``'s ``foxglove`` section: where it serves, who watches, what it sent and applied."""
        sink = self._sink
        return {
            "url": self.url,
            "viewers": self._listener.viewers(),
            "messages_sent": 0 if sink is None else sink.sent,
            **self.stats,
        }

    # ------------------------------------------------------------------ commands
    def received(self, client_id: int, topic: str | None, data: bytes) -> None:
        """A viewer's publish (on an SDK thread): queued for the board's loop, or refused at once."""
        if topic != COMMAND_TOPIC:
            self._refuse(client_id, f"{topic!r} is not read: publish commands on {COMMAND_TOPIC}")
        elif len(data) > MAX_COMMAND_BYTES:
            self._refuse(client_id, f"command too long ({len(data)} bytes, limit {MAX_COMMAND_BYTES})")
        elif len(self._commands) >= MAX_WAITING_COMMANDS:
            self._refuse(client_id, f"{MAX_WAITING_COMMANDS} commands are waiting to be applied; this one is dropped")
        else:
            self._commands.append((client_id, data))  # deque.append is atomic: no lock with the loop
            with contextlib.suppress(OSError):  # a full pipe already wakes the loop
                os.write(self._wake_w, b"x")

    def _apply_waiting(self) -> None:
        with contextlib.suppress(OSError):
            os.read(self._wake_r, 4096)
        for _ in range(COMMANDS_PER_WAKE):
            if not self._commands:
                return
            client_id, data = self._commands.popleft()
            self._apply(client_id, data)
        with contextlib.suppress(OSError):  # more are waiting: the next wake-up, after the board ran
            os.write(self._wake_w, b"x")

    def _apply(self, client_id: int, data: bytes) -> None:
        from esp32emu.control.actions import ACTIONS
        from esp32emu.control.protocol import handle_request, parse_request

        self.emu.sync()
        cmd = "?"
        try:
            req = parse_request(data)
            cmd = req["cmd"]
            if cmd == "subscribe":
                raise ControlRefused("subscribe: a Foxglove viewer subscribes to the channels it shows")
            if cmd == "shutdown":
                ACTIONS["shutdown"].validate(req)
                self.loop.stop()
                reply: dict[str, Any] = {"ok": True, "shutdown": True}
            else:
                reply = handle_request(self.emu, req)
        except ControlError as exc:
            reply = {"ok": False, "error": str(exc)}
        except Exception as exc:  # a bug must cost one command, never the board
            print(f"esp32emu: Foxglove command {data[:200]!r} failed: {exc!r}", file=sys.stderr)
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        if reply.get("ok"):
            self.stats["commands_accepted"] += 1
            self._status(f"command {cmd} from viewer {client_id}: accepted", ok=True)
        else:
            self._refuse(client_id, f"command {cmd}: {reply.get('error')}")

    def _refuse(self, client_id: int, why: str) -> None:
        self.stats["commands_refused"] += 1
        self._status(f"refused from viewer {client_id}: {why}", ok=False)

    def _status(self, message: str, *, ok: bool) -> None:
        server = self._server
        if server is not None:
            level = self._status_level.Info if ok else self._status_level.Error
            with contextlib.suppress(Exception):
                server.publish_status(message, level)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        self.emu.state_sections.pop("foxglove", None)
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
        if self._server is not None:
            with contextlib.suppress(Exception):
                self._server.stop()
            self._server = None
        if self._wake_r >= 0:
            self.loop.remove_reader(self._wake_r)
            for fd in (self._wake_r, self._wake_w):
                with contextlib.suppress(OSError):
                    os.close(fd)
            self._wake_r = self._wake_w = -1
