"""``--record FILE``: every stream of a board, with board timestamps, to JSONL or MCAP.

Streams: ``telemetry``, ``event``, ``text`` (ROM banner lines), ``motor`` (every motor
frame), ``control`` (faults set/cleared, RC, hold/release/push, resets) and ``serial``
(raw bytes in and out of the port). Each record carries two times: ``ts``, emulator ms since
the emulator started (monotonic across board resets, the plot's time axis), and ``t``, board
ms since the last boot (the ``t`` of telemetry).

``.jsonl`` (always available) is one JSON object per line::

    {"ts": 1503, "stream": "event", "t": 1503, "data": {"ev": "armed", "src": "jetson"}}
    {"ts": 1510, "stream": "serial", "t": 1510, "dir": "in", "data": "C100,0\\n"}

the first line being ``{"stream": "meta", ...}`` (format version, profile, seed, the snapshot
at the start). ``.mcap`` (the ``mcap`` extra) has one JSON-schema channel per stream under
``/esp32emu/...`` so Foxglove can open it and plot e.g. ``/esp32emu/telemetry.p``; its
``log_time`` is wall-clock time (the run's date and time; emulator time 0 is the meta message),
events and control actions are also on ``/esp32emu/log`` as Foxglove's ``foxglove.Log`` with the
board time in the message, and ``truth`` (also in JSONL) is the physical robot at 50 Hz: true
pitch, speed and whether it is held. :func:`read_recording` reads both back into the
same :class:`Record` values, which is what ``esp32emu plot`` consumes.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Any, Protocol

from esp32emu.emulator import Emission, Emulator
from esp32emu.errors import EmuError
from esp32emu.streams import RECORDED

__all__ = ["FORMAT_VERSION", "Record", "RecordError", "Recorder", "open_recorder", "open_sink", "read_recording"]

FORMAT_VERSION = 1
STREAMS = RECORDED


class RecordError(EmuError):
    """A recording cannot be written or read (unknown suffix, missing extra, bad file)."""


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded message.

    Attributes:
        ts: emulator ms since start (monotonic across board resets).
        stream: one of ``STREAMS``.
        t: board ms since the last boot.
        data: the payload (telemetry/event/control dict, text line, motor ``{"l","r"}``,
            serial bytes as a latin-1 string).
        dir: ``in`` (Jetson -> board) or ``out`` for serial records, else ``""``.
    """

    ts: float
    stream: str
    t: int
    data: Any
    dir: str = ""

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"ts": self.ts, "stream": self.stream, "t": self.t}
        if self.dir:
            out["dir"] = self.dir
        out["data"] = self.data
        return out


class _Sink(Protocol):
    def write(self, rec: Record) -> None: ...
    def close(self) -> None: ...


class _JsonlSink:
    def __init__(self, path: str) -> None:
        self._f: IO[str] = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()

    def write(self, rec: Record) -> None:
        self._f.write(json.dumps(rec.to_json(), separators=(",", ":"), default=str) + "\n")
        if rec.stream in ("event", "control", "meta"):
            self._f.flush()  # rare and precious: on disk even if the daemon is killed

    def close(self) -> None:
        self._f.close()


# ---------------------------------------------------------------------- MCAP
def _obj(props: dict[str, Any], title: str) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
    }


_INT, _NUM, _STR = {"type": "integer"}, {"type": "number"}, {"type": "string"}
#: Foxglove's well-known log message, so its Log panel lists events and control actions.
FOXGLOVE_LOG_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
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
_LOG_INFO, _LOG_WARNING, _LOG_ERROR = 2, 3, 4
#: Events that stop the robot are errors in the log; refusals and aborts warnings.
_EVENT_LEVEL = {"disarmed": _LOG_ERROR, "estop": _LOG_ERROR, "arm_refused": _LOG_WARNING,
                "arm_aborted": _LOG_WARNING, "err": _LOG_WARNING}  # fmt: skip
_TELEMETRY_PROPS = {
    "t": _INT,
    "st": _STR,
    "es": _INT,
    "kill": _INT,
    "p": _NUM,
    "r": _NUM,
    "gz": _NUM,
    "v": _NUM,
    "ml": _INT,
    "mr": _INT,
    "spd": _INT,
    "str": _INT,
    "mode": _STR,
    "rc": _STR,
    "jet": _INT,
    "cal": _INT,
    "bat": _NUM,
}
#: topic -> (schema name, JSON schema); every message is a flat object with the board time ``t``.
MCAP_CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    "/esp32emu/meta": (
        "esp32emu.Meta",
        _obj({"profile": _STR, "seed": _INT, "state": {"type": "object"}}, "meta"),
    ),
    "/esp32emu/telemetry": ("esp32emu.Telemetry", _obj(_TELEMETRY_PROPS, "telemetry")),
    "/esp32emu/events": ("esp32emu.Event", _obj({"t": _INT, "ev": _STR, "src": _STR, "why": _STR}, "event")),
    "/esp32emu/text": ("esp32emu.Text", _obj({"t": _INT, "line": _STR}, "text")),
    "/esp32emu/motor": ("esp32emu.MotorFrame", _obj({"t": _INT, "l": _INT, "r": _INT}, "motor frame")),
    "/esp32emu/control": ("esp32emu.Control", _obj({"t": _INT, "action": _STR, "fault": _STR}, "control")),
    "/esp32emu/serial/in": ("esp32emu.Serial", _obj({"t": _INT, "dir": _STR, "data": _STR}, "serial")),
    "/esp32emu/serial/out": ("esp32emu.Serial", _obj({"t": _INT, "dir": _STR, "data": _STR}, "serial")),
    "/esp32emu/truth": (
        "esp32emu.Truth",
        _obj({"t": _INT, "pitch": _NUM, "v": _NUM, "held": {"type": "boolean"}}, "physical robot"),
    ),
    "/esp32emu/log": ("foxglove.Log", FOXGLOVE_LOG_SCHEMA),
}
_TOPIC = {
    "meta": "/esp32emu/meta",
    "telemetry": "/esp32emu/telemetry",
    "event": "/esp32emu/events",
    "text": "/esp32emu/text",
    "motor": "/esp32emu/motor",
    "control": "/esp32emu/control",
    "truth": "/esp32emu/truth",
}


def _flat(rec: Record) -> dict[str, Any]:
    """The Foxglove-friendly message body: the board time plus the payload's fields."""
    if rec.stream == "serial":
        return {"t": rec.t, "dir": rec.dir, "data": rec.data}
    if rec.stream == "text":
        return {"t": rec.t, "line": rec.data}
    if isinstance(rec.data, dict):
        return {"t": rec.t, **rec.data}
    return {"t": rec.t, "data": rec.data}


def _log_line(rec: Record) -> tuple[int, str] | None:
    """An event or control record as a (level, message) for the foxglove.Log channel."""
    data = rec.data if isinstance(rec.data, dict) else {}
    stamp = f"[board t={rec.t / 1000:.3f} s]"
    if rec.stream == "event":
        name = str(data.get("ev"))
        rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "ev")
        return _EVENT_LEVEL.get(name, _LOG_INFO), f"{stamp} {name} {rest}".rstrip()
    if rec.stream == "control":
        rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "action")
        level = _LOG_WARNING if data.get("action") == "fault" and data.get("set") else _LOG_INFO
        return level, f"{stamp} control {data.get('action')} {rest}".rstrip()
    return None


class _McapSink:
    """MCAP with wall-clock log times (Foxglove shows the date and time of the run); every message
    body keeps ``ts`` (emulator ms) and ``t`` (board ms), so the file reads back like JSONL."""

    wall_start_ns = 0

    def __init__(self, path: str) -> None:
        try:
            from mcap.writer import Writer
        except ImportError:
            raise RecordError("recording to .mcap needs the mcap extra: pip install 'esp32emu[mcap]'") from None
        self._f = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._f)
        self._w.start(profile="", library="esp32emu")
        self._ids: dict[str, int] = {}
        self._seq = 0
        schema_ids: dict[str, int] = {}
        for topic, (name, schema) in MCAP_CHANNELS.items():
            if name not in schema_ids:
                schema_ids[name] = self._w.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                )
            self._ids[topic] = self._w.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[name]
            )

    def write(self, rec: Record) -> None:
        topic = f"/esp32emu/serial/{rec.dir}" if rec.stream == "serial" else _TOPIC[rec.stream]
        ns = self.wall_start_ns + int(rec.ts * 1_000_000)
        body = rec.data if rec.stream == "meta" else {"ts": rec.ts, **_flat(rec)}
        self._add(topic, ns, body)
        log = _log_line(rec)
        if log is not None:
            level, message = log
            stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
            self._add("/esp32emu/log", ns, {"timestamp": stamp, "level": level, "message": message,
                                            "name": "esp32emu", "file": "", "line": 0})  # fmt: skip

    def _add(self, topic: str, ns: int, body: Any) -> None:
        self._seq += 1
        self._w.add_message(
            channel_id=self._ids[topic],
            log_time=ns,
            publish_time=ns,
            sequence=self._seq,
            data=json.dumps(body, separators=(",", ":"), default=str).encode(),
        )

    def close(self) -> None:
        self._w.finish()  # type: ignore[no-untyped-call]
        self._f.close()


# ---------------------------------------------------------------------- the recorder
@dataclass
class Recorder:
    """Subscribes to an emulator and writes every emission and serial chunk to a sink.

    Use :func:`open_recorder`; call :meth:`close` (or use it as a context manager) to finish
    the file. It runs on the thread that steps the emulator, so it needs no locks.
    """

    emu: Emulator
    sink: _Sink
    path: str
    count: int = 0
    _closed: bool = field(default=False, repr=False)

    def start(self, *, seed: int | None = None) -> None:
        emu = self.emu
        wall_start = time.time()
        meta = {
            "format": "esp32emu-recording",
            "version": FORMAT_VERSION,
            "profile": emu.profile.name,
            "seed": emu.seed if seed is None else seed,
            "wall_start": wall_start,
            "state": emu.state(),
        }
        if isinstance(self.sink, _McapSink):  # emulator time 0 is this wall-clock instant
            self.sink.wall_start_ns = int((wall_start - emu.now_ms / 1000) * 1e9)
        self.sink.write(Record(0, "meta", 0, meta))
        if emu.keep_outputs and emu.boots == 1:
            for item in emu.outputs:  # a virtual-clock emulator kept what it emitted before us
                self._write(item, ts=item.t)
        elif emu.boots == 1:
            for item in emu.boot_emissions:  # the ROM banner and ``boot``, emitted at construction
                self._write(item, ts=item.t)
        emu.add_listener(self._on_emission)
        emu.serial.taps.append(self._on_serial)

    def _write(self, item: Emission, *, ts: float) -> None:
        if item.kind == "motor":
            data: Any = {"l": item.data["l"], "r": item.data["r"]}
        else:
            data = item.data
        if item.kind not in STREAMS:
            return
        self.sink.write(Record(ts, item.kind, item.t, data))
        self.count += 1

    def _on_emission(self, item: Emission) -> None:
        self._write(item, ts=self.emu.now_ms)
        if item.kind == "motor":  # the physical robot beside what the firmware believes, at 50 Hz
            robot = self.emu.robot
            truth = {"pitch": round(robot.pitch_deg, 3), "v": round(robot.v_mps, 4), "held": robot.held}
            self.sink.write(Record(self.emu.now_ms, "truth", item.t, truth))
            self.count += 1

    def _on_serial(self, direction: str, data: bytes) -> None:
        self.sink.write(Record(self.emu.now_ms, "serial", self.emu.board_ms, data.decode("latin-1"), direction))
        self.count += 1

    def close(self) -> None:
        """Unsubscribe and finish the file (MCAP writes its summary here). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.emu.remove_listener(self._on_emission)
        if self._on_serial in self.emu.serial.taps:
            self.emu.serial.taps.remove(self._on_serial)
        self.sink.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_sink(path: str | os.PathLike[str]) -> _Sink:
    """A writer of :class:`Record` values to ``path``; the suffix picks the format.

    What :func:`open_recorder` writes through, and what ``esp32emu tap`` uses to record a real
    board in the same schema (so ``plot``, ``replay`` and Foxglove read both).
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix in (".jsonl", ".json", ".ndjson"):
        return _JsonlSink(path)
    if suffix == ".mcap":
        return _McapSink(path)
    raise RecordError(f"--record {path}: unknown suffix {suffix!r} (use .jsonl or .mcap)")


def open_recorder(path: str | os.PathLike[str], emu: Emulator) -> Recorder:
    """Start recording ``emu`` to ``path``; the suffix picks the format (``.jsonl``, ``.mcap``)."""
    path = os.fspath(path)
    sink = open_sink(path)
    rec = Recorder(emu, sink, path)
    rec.start()
    return rec


# ---------------------------------------------------------------------- reading
def read_recording(path: str | os.PathLike[str]) -> Iterator[Record]:
    """Every record of a ``.jsonl`` or ``.mcap`` recording, in file order."""
    path = os.fspath(path)
    if path.lower().endswith(".mcap"):
        yield from _read_mcap(path)
        return
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
                yield Record(obj["ts"], obj["stream"], obj["t"], obj["data"], obj.get("dir", ""))
            except (ValueError, KeyError, TypeError) as exc:
                raise RecordError(f"{path}:{n}: not an esp32emu record ({exc})") from None


_STREAM_OF = {topic: stream for stream, topic in _TOPIC.items()}


def _read_mcap(path: str) -> Iterator[Record]:
    try:
        from mcap.reader import make_reader
    except ImportError:
        raise RecordError("reading .mcap needs the mcap extra: pip install 'esp32emu[mcap]'") from None
    with open(path, "rb") as f:
        wall_start_ns = 0
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            body = json.loads(message.data)
            if channel.topic == "/esp32emu/meta" and isinstance(body.get("wall_start"), (int, float)):
                wall_start_ns = message.log_time  # older files: 0 (log time was emulator time)
            ts = body.pop("ts") if isinstance(body, dict) and "ts" in body else (message.log_time - wall_start_ns) / 1e6
            if channel.topic.startswith("/esp32emu/serial/"):
                yield Record(ts, "serial", body["t"], body["data"], body["dir"])
                continue
            stream = _STREAM_OF.get(channel.topic)
            if stream is None:
                continue
            if stream == "meta":
                yield Record(ts, stream, 0, body)
                continue
            # telemetry carries its own "t" in the payload; the other streams got it added
            t = body["t"] if stream == "telemetry" else body.pop("t", 0)
            data: Any = body.get("line", "") if stream == "text" else body
            yield Record(ts, stream, t, data)
