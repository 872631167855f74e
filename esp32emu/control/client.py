"""A small blocking client of the control socket (used by ``esp32emu ctl``, the TUI, the
pytest plugin and scenarios)."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator, Sequence
from typing import Any

from esp32emu.errors import ControlRefused, ControlTimeout, ControlUnreachable
from esp32emu.port_claims import default_control_path

__all__ = ["ControlClient", "default_control_path"]


class ControlClient:
    """One connection to a daemon's control socket."""

    def __init__(self, path: str | None = None, *, timeout: float = 5.0) -> None:
        self.path = path or default_control_path()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        try:
            self.sock.connect(self.path)
        except OSError as exc:
            self.sock.close()
            raise ControlUnreachable(f"cannot reach esp32emu at {self.path}: {exc.strerror or exc}") from None
        self._buf = b""

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _readline(self) -> dict[str, Any]:
        while b"\n" not in self._buf:
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                raise ControlTimeout("esp32emu did not answer in time") from None
            except OSError as exc:  # ECONNRESET: the daemon went away mid-reply
                raise ControlUnreachable(f"esp32emu closed the control connection: {exc.strerror or exc}") from None
            if not chunk:
                raise ControlUnreachable("esp32emu closed the control connection")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        msg: dict[str, Any] = json.loads(line)
        return msg

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send one request and return its reply (raises ControlRefused on ``ok: false``)."""
        payload = json.dumps({"cmd": cmd, **fields}).encode() + b"\n"
        try:
            self.sock.sendall(payload)
        except TimeoutError:
            raise ControlTimeout("esp32emu did not take the request in time") from None
        except OSError as exc:  # EPIPE: the daemon is gone
            raise ControlUnreachable(f"esp32emu closed the control connection: {exc.strerror or exc}") from None
        while True:
            reply = self._readline()
            if "type" not in reply:  # skip stream messages if subscribed
                break
        if not reply.get("ok"):
            raise ControlRefused(str(reply.get("error", "request failed")))
        return reply

    def subscribe(self, streams: Sequence[str] | None = None, *, history: bool = False) -> dict[str, Any]:
        """Turn this connection into a stream; read it with :meth:`messages`.

        ``history=True`` first replays every event and control message since the daemon
        started (marked ``"history": true``), then the live stream follows without a gap.
        """
        fields: dict[str, Any] = {} if streams is None else {"streams": list(streams)}
        if history:
            fields["history"] = True
        return self.request("subscribe", **fields)

    def messages(self) -> Iterator[dict[str, Any]]:
        """Stream messages, forever (until the daemon goes away or a timeout)."""
        while True:
            yield self._readline()
