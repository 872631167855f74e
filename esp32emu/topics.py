"""The Foxglove topics of esp32emu: each stream's topic, JSON schema and message body, defined once.

An MCAP recording (:mod:`esp32emu.record`) and a live Foxglove view publish the same topics
with the same schemas and the same message bodies, so a layout made on one opens the other:
both take them from here. :func:`channels` lists every topic with its schema;
:func:`topic_of` names the topic of a record; :func:`message` builds its body (emulator time
``ts``, board time ``t`` and the payload's fields, flat, so Foxglove plots e.g.
``/esp32emu/telemetry.p``); :func:`log_message` is the ``foxglove.Log`` copy of an event or a
control action; :func:`truth` is the payload of the physical robot's record, which
:mod:`esp32emu.foxglove_topics` also draws as a 3D scene (``/esp32emu/scene``, ``/esp32emu/tf``). The telemetry and
motor frame schemas are built from :mod:`esp32emu.fields`.

Pure data and functions: no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from esp32emu.fields import MOTOR_FRAME, TELEMETRY, Field
from esp32emu.foxglove_scene import FRAME_TRANSFORM_SCHEMA, SCENE_UPDATE_SCHEMA
from esp32emu.streams import Stream

__all__ = [
    "FOXGLOVE_LOG_SCHEMA",
    "LOG_TOPIC",
    "SCENE_TOPIC",
    "TF_TOPIC",
    "MCAP_CHANNELS",
    "Channel",
    "channels",
    "log_message",
    "message",
    "stream_of",
    "topic_of",
    "truth",
]

_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_INT, _NUM, _STR, _BOOL = {"type": "integer"}, {"type": "number"}, {"type": "string"}, {"type": "boolean"}
#: Every message body but the meta record's starts with the emulator time, then the board time.
_TIMES = {
    "ts": {"type": "number", "description": "emulator time since the emulator started (ms), monotonic across resets"},
    "t": {"type": "integer", "description": "board time since the last boot (ms)"},
}


class RobotTruth(Protocol):
    """What a ``truth`` record reads of the plant (:class:`esp32emu.plant.robot.Robot`)."""

    @property
    def pitch_deg(self) -> float: ...
    @property
    def v_mps(self) -> float: ...
    @property
    def held(self) -> bool: ...
    @property
    def position_xy(self) -> tuple[float, float]: ...
    @property
    def heading_deg(self) -> float: ...


@dataclass(frozen=True)
class Channel:
    """One topic: its name, the name of its schema and the JSON schema of its messages."""

    topic: str
    schema_name: str
    schema: dict[str, Any]


def _obj(props: dict[str, Any], title: str) -> dict[str, Any]:
    return {"$schema": _DRAFT, "title": title, "type": "object", "properties": props}


def _timed(props: dict[str, Any], title: str) -> dict[str, Any]:
    return _obj({**_TIMES, **props}, title)


def _fields(fields: Sequence[Field]) -> dict[str, Any]:
    return {f.key: {"type": f.json_type, "description": f"{f.meaning} ({f.unit})"} for f in fields if f.key != "t"}


#: Foxglove's well-known log message, so its Log panel lists events and control actions.
FOXGLOVE_LOG_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
        },
        "level": {"title": "foxglove.LogLevel", "type": "integer", "description": "1 DEBUG ... 5 FATAL"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}
LOG_TOPIC = "/esp32emu/log"
#: The robot drawn from the truth (:mod:`esp32emu.foxglove_scene`), and the frame it is drawn in.
SCENE_TOPIC = "/esp32emu/scene"
TF_TOPIC = "/esp32emu/tf"
_SERIAL = "/esp32emu/serial/"
_SERIAL_SCHEMA = ("esp32emu.Serial", _timed({"dir": _STR, "data": _STR}, "serial"))

#: topic -> (schema name, JSON schema), in the order the channels are registered.
MCAP_CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    "/esp32emu/meta": ("esp32emu.Meta", _obj({"profile": _STR, "seed": _INT, "state": {"type": "object"}}, "meta")),
    "/esp32emu/telemetry": ("esp32emu.Telemetry", _timed(_fields(TELEMETRY), "telemetry")),
    "/esp32emu/events": ("esp32emu.Event", _timed({"ev": _STR, "src": _STR, "why": _STR}, "event")),
    "/esp32emu/text": ("esp32emu.Text", _timed({"line": _STR}, "text")),
    "/esp32emu/motor": ("esp32emu.MotorFrame", _timed(_fields(MOTOR_FRAME), "motor frame")),
    "/esp32emu/control": ("esp32emu.Control", _timed({"action": _STR, "fault": _STR}, "control")),
    _SERIAL + "in": _SERIAL_SCHEMA,
    _SERIAL + "out": _SERIAL_SCHEMA,
    "/esp32emu/truth": (
        "esp32emu.Truth",
        _timed({"pitch": _NUM, "v": _NUM, "held": _BOOL, "x": _NUM, "y": _NUM, "heading": _NUM}, "physical robot"),
    ),
    LOG_TOPIC: ("foxglove.Log", FOXGLOVE_LOG_SCHEMA),
    SCENE_TOPIC: ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
    TF_TOPIC: ("foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA),
}
_TOPIC: dict[str, str] = {
    Stream.META: "/esp32emu/meta",
    Stream.TELEMETRY: "/esp32emu/telemetry",
    Stream.EVENT: "/esp32emu/events",
    Stream.TEXT: "/esp32emu/text",
    Stream.MOTOR: "/esp32emu/motor",
    Stream.CONTROL: "/esp32emu/control",
    Stream.TRUTH: "/esp32emu/truth",
}
_STREAM_OF = {topic: Stream(stream) for stream, topic in _TOPIC.items()}


def channels() -> tuple[Channel, ...]:
    """Every topic esp32emu publishes, with its schema (schemas shared by topics compare equal)."""
    return tuple(Channel(topic, name, schema) for topic, (name, schema) in MCAP_CHANNELS.items())


def topic_of(stream: str, direction: str = "") -> str:
    """The topic of a record of ``stream`` (serial bytes: by ``direction``, ``in`` or ``out``)."""
    return _SERIAL + direction if stream == Stream.SERIAL else _TOPIC[stream]


def stream_of(topic: str) -> Stream | None:
    """The stream a topic carries, or None (the ``foxglove.Log`` copy, or not ours)."""
    return Stream.SERIAL if topic.startswith(_SERIAL) else _STREAM_OF.get(topic)


def truth(robot: RobotTruth) -> dict[str, Any]:
    """The payload of a ``truth`` record: the physical robot beside what the firmware believes
    (sent with every motor frame, 50 Hz)."""
    x, y = robot.position_xy
    return {"pitch": round(robot.pitch_deg, 3), "v": round(robot.v_mps, 4), "held": robot.held,
            "x": round(x, 4), "y": round(y, 4), "heading": round(robot.heading_deg, 2)}  # fmt: skip


def message(stream: str, ts: float, t: int, data: Any, direction: str = "") -> Any:
    """The message body of one record: the meta record as it is, else ``ts``, ``t`` and the payload's fields."""
    if stream == Stream.META:
        return data
    if stream == Stream.SERIAL:
        return {"ts": ts, "t": t, "dir": direction, "data": data}
    if stream == Stream.TEXT:
        return {"ts": ts, "t": t, "line": data}
    if isinstance(data, dict):
        return {"ts": ts, "t": t, **data}
    return {"ts": ts, "t": t, "data": data}


_LOG_INFO, _LOG_WARNING, _LOG_ERROR = 2, 3, 4
#: Events that stop the robot are errors in the log; refusals and aborts warnings.
_EVENT_LEVEL = {"disarmed": _LOG_ERROR, "estop": _LOG_ERROR, "arm_refused": _LOG_WARNING,
                "arm_aborted": _LOG_WARNING, "err": _LOG_WARNING}  # fmt: skip


def log_message(stream: str, t: int, data: Any, ns: int) -> dict[str, Any] | None:
    """The ``foxglove.Log`` body (for :data:`LOG_TOPIC`) of an event or control record at ``ns``
    (the message's log time), or None for any other stream."""
    data = data if isinstance(data, dict) else {}
    stamp = f"[board t={t / 1000:.3f} s]"
    if stream == Stream.EVENT:
        name = str(data.get("ev"))
        rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "ev")
        level, text = _EVENT_LEVEL.get(name, _LOG_INFO), f"{stamp} {name} {rest}".rstrip()
    elif stream == Stream.CONTROL:
        rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "action")
        level = _LOG_WARNING if data.get("action") == "fault" and data.get("set") else _LOG_INFO
        text = f"{stamp} control {data.get('action')} {rest}".rstrip()
    else:
        return None
    return {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}, "level": level, "message": text,
            "name": "esp32emu", "file": "", "line": 0}  # fmt: skip
