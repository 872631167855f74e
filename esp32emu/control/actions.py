"""The verbs of the control socket: the board's commands, and the two the server carries out.

The board's commands (:data:`esp32emu.commands.COMMANDS`: hold, push, fault, rc, reset, send,
...) are the core's; this module adds what only the daemon's control server does
(``subscribe``, ``shutdown``) and derives the control plane's forms from the whole set:
``esp32emu ctl`` words (:func:`ctl_request`) and help (:func:`ctl_help`), the checked requests
the TUI and the pytest handle send (:func:`build_request`), and the verbs a scenario step can
use (:func:`scenario_verbs`). Nothing here is written beside the catalogue: a verb added to it
reaches every one of them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from esp32emu.argspec import ArgSpec
from esp32emu.commands import COMMANDS, Command, Fields
from esp32emu.errors import ControlRefused, did_you_mean
from esp32emu.streams import SUBSCRIBABLE

__all__ = [
    "ACTIONS", "CONTROL_VERBS", "Request", "build_request", "ctl_help", "ctl_request", "ctl_verbs", "scenario_verbs",
    "spec_for",
]  # fmt: skip

#: A control request: ``(cmd, fields)`` as sent by :class:`~esp32emu.control.client.ControlClient`.
Request = tuple[str, Fields]


def _streams(verb: str, value: Any) -> list[str]:
    if not isinstance(value, list):
        raise ControlRefused(f"{verb}: 'streams' must be a list drawn from {', '.join(SUBSCRIBABLE)}")
    for s in value:  # the bad one is named: "must be drawn from" alone leaves the reader to spot it
        if s not in SUBSCRIBABLE:
            hint = did_you_mean(s, [str(x) for x in SUBSCRIBABLE]) if isinstance(s, str) else ""
            raise ControlRefused(f"{verb}: unknown stream {s!r}{hint}; streams: {', '.join(SUBSCRIBABLE)}")
    return list(value)


#: The verbs the control server carries out itself: no ``apply``, not scenario steps.
CONTROL_VERBS: dict[str, Command] = {
    c.name: c
    for c in (
        Command(
            "subscribe",
            "turn the connection into a stream (`ctl watch`)",
            (
                ArgSpec(
                    "streams",
                    "custom",
                    "the streams to receive (default: all)",
                    default=list(SUBSCRIBABLE),
                    parse=_streams,
                    detail="list of " + ", ".join(SUBSCRIBABLE),
                ),
                ArgSpec(
                    "history",
                    "flag",
                    "first replay every event and control message since start (the newest 256 KiB of them)",
                    default=False,
                ),
            ),
            reply="`streams`, `state` (and `history` when asked)",
            scenario=False,
            ctl=False,
        ),
        Command(
            "shutdown",
            "stop the daemon (as SIGTERM: link and socket removed)",
            reply='`"shutdown": true`',
            scenario=False,
        ),
    )
}


class _Verbs(Mapping[str, Command]):
    """The board's commands, then the server's verbs: read live, so a new command is here at once."""

    def __getitem__(self, name: str) -> Command:
        return COMMANDS[name] if name in COMMANDS else CONTROL_VERBS[name]

    def __iter__(self) -> Iterator[str]:
        yield from COMMANDS
        yield from CONTROL_VERBS

    def __len__(self) -> int:
        return len(COMMANDS) + len(CONTROL_VERBS)


#: Every verb of the control socket, in the order the docs list them.
ACTIONS: Mapping[str, Command] = _Verbs()

#: ``ctl`` words that are not socket verbs: usage and help, for ``ctl --help``.
CTL_EXTRA = (("watch [STREAM ...]", f"print the live stream ({' '.join(SUBSCRIBABLE)})"),)


def spec_for(cmd: str) -> Command:
    """The catalogue entry of ``cmd`` (ControlRefused listing the known verbs when there is none)."""
    spec = ACTIONS.get(cmd)
    if spec is None:
        raise ControlRefused(f"unknown cmd {cmd!r} (known: {', '.join(ACTIONS)})")
    return spec


def build_request(cmd: str, **fields: Any) -> Request:
    """A request checked as the daemon will check it, so a bad value fails here with the same message."""
    spec_for(cmd).validate(fields)
    return cmd, fields


def ctl_verbs() -> tuple[str, ...]:
    """The words ``esp32emu ctl`` understands."""
    return (*(a.name for a in ACTIONS.values() if a.ctl), *(u.split()[0] for u, _ in CTL_EXTRA))


def scenario_verbs() -> tuple[str, ...]:
    """The verbs a scenario step can use."""
    return tuple(a.name for a in ACTIONS.values() if a.scenario)


def ctl_request(action: str, words: list[str]) -> Request:
    """``esp32emu ctl ACTION WORDS...`` as a control request (checked locally where the words allow)."""
    spec = ACTIONS.get(action)
    if spec is None or not spec.ctl:
        verbs = ctl_verbs()
        raise ControlRefused(f"unknown action {action!r}{did_you_mean(action, verbs)} (actions: {' '.join(verbs)})")
    return action, spec.from_words(words)


def ctl_help() -> str:
    """The ``actions:`` section of ``esp32emu ctl --help``."""
    rows: list[tuple[str, str]] = []
    for spec in ACTIONS.values():
        if spec.ctl:
            rows.append((spec.cli_usage(), spec.help))
            rows += spec.more_help
    rows += CTL_EXTRA
    return "actions:\n" + "".join(f"  {usage:<29} {text}\n" for usage, text in rows)
