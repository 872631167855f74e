"""The control verbs as Python methods, for anything that can send a control request.

``esp32emu ctl fault imu_noise factor=5`` is ``board.fault("imu_noise", factor=5)`` on a
:class:`~esp32emu.testing.handle.BoardHandle` (a daemon, over its control socket) and on the
board behind an ``esp32emu://`` port (:mod:`esp32emu.urlhandler`, in this process): each
supplies :meth:`ControlVerbs.request` and gets the rest from here, so the two cannot drift
apart. Every method checks its values with the action catalogue before anything is sent, so a
bad one raises :class:`~esp32emu.errors.ControlRefused` with the daemon's own message.
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Callable
from typing import Any

from esp32emu.control.actions import build_request

__all__ = ["ControlVerbs"]


class ControlVerbs(abc.ABC):
    """``state``, ``fault``, ``rc``, ``push``... on top of one raw :meth:`request`."""

    @abc.abstractmethod
    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One raw control request; returns the reply (raises ControlError with the reason)."""

    def state(self) -> dict[str, Any]:
        """The board snapshot (``esp32emu ctl state``)."""
        snap: dict[str, Any] = self.request("state")["state"]
        return snap

    def _act(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One control action, checked here by the action catalogue first (a bad value raises
        ControlError with the daemon's own message, without a round trip), then sent."""
        cmd, checked = build_request(cmd, **fields)
        return self.request(cmd, **checked)

    def __getattr__(self, name: str) -> Callable[..., dict[str, Any]]:
        """A board action without a method of its own: ``board.<verb>(**fields)`` returns the reply.

        The methods below are the catalogue's commands with Python signatures (checked against
        it by the test suite); a command added to :data:`esp32emu.commands.COMMANDS` is a
        method here at once, taking its fields as keywords.
        """
        from esp32emu.commands import COMMANDS

        spec = COMMANDS.get(name)
        if spec is None or not spec.scenario:  # the queries (ping, state, ...) are not actions
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return functools.partial(self._act, name)

    def fault(self, name: str, **params: Any) -> dict[str, Any]:
        """Inject a fault by catalogue name; returns its full parameters."""
        full: dict[str, Any] = self._act("fault", name=name, params=params)["params"]
        return full

    def clear(self, name: str) -> bool:
        """Clear a fault; returns whether it was active."""
        return bool(self._act("clear", name=name)["was_active"])

    def rc(self, up: bool | None = None, **channels: int) -> dict[str, Any]:
        """RC link up/down and channels in µs: ``rc(up=True, ch5=2000, ch6=1000)``."""
        fields: dict[str, Any] = {}
        if up is not None:
            fields["up"] = up
        if channels:
            fields["channels"] = dict(channels)
        return self._act("rc", **fields)

    def push(self, ns: float) -> None:
        """Shove the robot: horizontal impulse in N·s (+ forward)."""
        self._act("push", ns=ns)

    def hold(self, deg: float = 0.0) -> None:
        """Pick the robot up and hold it at ``deg`` pitch."""
        self._act("hold", deg=deg)

    def stand(self) -> None:
        """Set the robot upright on its stand (held at 0 deg, wheels stopped), e.g. after it fell."""
        self._act("stand")

    def release(self) -> None:
        """Let go of the robot."""
        self._act("release")

    def reset(self, kind: str = "software") -> None:
        """Reset the board (``software``, ``poweron`` or ``usb``)."""
        self._act("reset", kind=kind)

    def send(self, line: str) -> None:
        """Inject a line on the serial input as if the Jetson sent it (no port needed)."""
        self._act("send", line=line)
