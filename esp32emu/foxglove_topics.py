"""The Foxglove messages of a board, for the MCAP recording and the live server alike.

The topics, schemas and message bodies are :mod:`esp32emu.topics`; this adds what a record
becomes on them with wall-clock log times, including the 3D scene drawn from each ``truth``
record (``/esp32emu/scene`` in the frame of ``/esp32emu/tf``, :mod:`esp32emu.foxglove_scene`)
beside the firmware's latest pitch estimate. The MCAP writer and the live server (``--foxglove``)
both call :class:`TopicMessages`, so neither can grow a topic or a field the other lacks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from esp32emu.foxglove_scene import RobotShape, frame_transform, scene_update
from esp32emu.streams import Stream
from esp32emu.topics import LOG_TOPIC, MCAP_CHANNELS, SCENE_TOPIC, TF_TOPIC, log_message, message, topic_of

if TYPE_CHECKING:
    from esp32emu.record import Record

__all__ = ["CHANNELS", "COMMAND_TOPIC", "Message", "TopicMessages"]

#: topic -> (schema name, JSON schema): every topic of a recording and of the live server.
CHANNELS = MCAP_CHANNELS
#: Where a live viewer publishes commands (the control socket's requests, as JSON objects).
COMMAND_TOPIC = "/esp32emu/command"
#: (topic, log time in ns, message body)
Message = tuple[str, int, Any]


class TopicMessages:
    """Turns records into the messages of :data:`CHANNELS`, with wall-clock log times.

    ``wall_start_ns`` is the wall-clock instant of emulator time 0 (the recorder sets it);
    ``shape`` the robot's sizes, for the scene (without it no scene is drawn: a recording of a
    real board has no truth to pose). ``wanted(topic)`` may skip the work of a topic nobody
    reads (the live server asks whether any viewer subscribed).
    """

    def __init__(self, shape: RobotShape | None = None) -> None:
        self.wall_start_ns = 0
        self.shape = shape
        self._estimate: float | None = None  # the firmware's last pitch estimate, for the ghost

    def messages(self, rec: Record, wanted: Callable[[str], bool] | None = None) -> Iterator[Message]:
        stream = rec.stream
        ns = self.wall_start_ns + int(rec.ts * 1_000_000)
        if stream == Stream.TELEMETRY and isinstance(rec.data, dict):
            p = rec.data.get("p")
            self._estimate = float(p) if isinstance(p, (int, float)) else self._estimate
        topic = topic_of(stream, rec.dir)
        if wanted is None or wanted(topic):
            yield topic, ns, message(stream, rec.ts, rec.t, rec.data, rec.dir)
        if stream in (Stream.EVENT, Stream.CONTROL) and (wanted is None or wanted(LOG_TOPIC)):
            log = log_message(stream, rec.t, rec.data, ns)
            if log is not None:
                yield LOG_TOPIC, ns, log
        if stream == Stream.TRUTH and self.shape is not None and isinstance(rec.data, dict):
            yield from self._scene(ns, rec.data, self.shape, wanted)

    def _scene(
        self, ns: int, truth: dict[str, Any], shape: RobotShape, wanted: Callable[[str], bool] | None
    ) -> Iterator[Message]:
        if wanted is None or wanted(TF_TOPIC):
            x, y, heading = truth.get("x", 0.0), truth.get("y", 0.0), truth.get("heading", 0.0)
            yield TF_TOPIC, ns, frame_transform(ns, x, y, heading, shape)
        if wanted is None or wanted(SCENE_TOPIC):
            yield SCENE_TOPIC, ns, scene_update(ns, truth.get("pitch", 0.0), self._estimate, shape)
