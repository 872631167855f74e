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
pitch, speed, whether it is held, position and heading, which MCAP also draws as a 3D scene
(``/esp32emu/scene`` in the frame of ``/esp32emu/tf``). The MCAP topics and schemas are
:mod:`esp32emu.foxglove_topics`, shared with the live server (``--foxglove``).
:func:`read_recording` reads both back into the same :class:`Record` values, which is what
``esp32emu plot`` consumes.

Both writers put records on disk within :data:`FLUSH_INTERVAL_S`, so a daemon killed with
SIGKILL leaves a file that reads back up to then (:func:`read_recording` warns that it stops
early); a damaged file is a :class:`RecordError` naming the file, the line and what is wrong.
A write error (a full disk, a file size limit, an I/O error, the file removed) is a
:class:`RecordWriteError`; after it nothing more is written, so the file likewise reads back
up to its last complete record. A :class:`Recorder` given ``on_error`` then stops recording
and lets the emulator run on (the daemon's choice); without it the error is raised.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any, Protocol

from esp32emu.emulator import Emission, Emulator
from esp32emu.errors import EmuError
from esp32emu.fields import TELEMETRY
from esp32emu.foxglove_scene import RobotShape
from esp32emu.foxglove_topics import TopicMessages
from esp32emu.streams import RECORDED, Stream
from esp32emu.topics import channels, stream_of, truth

__all__ = [
    "FORMAT_VERSION",
    "READABLE_VERSIONS",
    "Record",
    "RecordError",
    "RecordWriteError",
    "Recorder",
    "Warn",
    "open_recorder",
    "open_sink",
    "read_recording",
    "record_problem",
]

FORMAT_VERSION = 1
STREAMS = RECORDED
#: Longest a written record waits in memory before it is on disk (seconds of wall-clock time):
#: what a daemon killed with SIGKILL loses at most, in either format.
FLUSH_INTERVAL_S = 0.5


class RecordError(EmuError):
    """A recording cannot be written or read (unknown suffix, missing extra, bad file)."""


class RecordWriteError(RecordError):
    """Writing the recording failed part way (its message is the cause, e.g. ``No space left on
    device (ENOSPC)``); the file keeps what was written before."""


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
    def abandon(self) -> None: ...


class _RecordFile:
    """The recording's descriptor with a write buffer of its own (for both formats; the MCAP
    writer needs ``write``, ``tell`` and ``flush``).

    Not a Python file object, because of what must happen at a write error: one
    :class:`RecordWriteError` naming the cause, and then nothing more written, ever. A file
    object keeps the bytes that failed and tries them again at the next flush or at close,
    which would put them after a lost piece (a JSON line spliced from two records, an MCAP
    summary after a cut chunk): the file would no longer read back. Each flush also checks
    that the file is still reachable (:func:`esp32emu.served_files.removed`).
    """

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._buf = bytearray()
        self._written = 0
        self.closed = False

    def write(self, data: bytes) -> int:
        if not self.closed:
            self._buf += data
        return len(data)

    def tell(self) -> int:
        return self._written + len(self._buf)

    def flush(self) -> None:
        """Put the buffer on disk. Raises :class:`RecordWriteError` (the file is closed then)."""
        from esp32emu.served_files import REMOVED, removed, write_error_text

        if self.closed:
            return
        data = memoryview(bytes(self._buf))
        self._buf.clear()
        try:
            while data:
                n = os.write(self._fd, data)
                self._written += n
                data = data[n:]
            problem = REMOVED if removed(self._fd) else None
        except OSError as exc:
            problem = write_error_text(exc)
        if problem is not None:
            self.abandon()
            raise RecordWriteError(problem)

    def close(self) -> None:
        if not self.closed:
            self.flush()
            self.abandon()

    def abandon(self) -> None:
        """Close the descriptor, writing nothing more (what is buffered is dropped)."""
        if not self.closed:
            self.closed = True
            self._buf.clear()
            with contextlib.suppress(OSError):
                os.close(self._fd)


class _JsonlSink:
    _flushed = 0.0  # time.monotonic() of the last flush

    def __init__(self, path: str) -> None:
        self._f = _RecordFile(_create(path, _is_our_jsonl))

    def write(self, rec: Record) -> None:
        self._f.write(json.dumps(rec.to_json(), separators=(",", ":"), default=str).encode() + b"\n")
        now = time.monotonic()
        # events, control and meta are rare and precious: on disk at once even if the daemon is
        # killed; the rest within FLUSH_INTERVAL_S
        if rec.stream in (Stream.EVENT, Stream.CONTROL, Stream.META) or now - self._flushed >= FLUSH_INTERVAL_S:
            self._flushed = now
            self._f.flush()

    def close(self) -> None:
        self._f.close()

    def abandon(self) -> None:
        self._f.abandon()


# ---------------------------------------------------------------------- MCAP
class _McapSink:
    """MCAP with wall-clock log times (Foxglove shows the date and time of the run); every message
    body keeps ``ts`` (emulator ms) and ``t`` (board ms), so the file reads back like JSONL."""

    _flushed = 0.0  # time.monotonic() of the last flush

    def __init__(self, path: str) -> None:
        try:
            from mcap.writer import Writer
        except ImportError:
            raise RecordError("recording to .mcap needs the mcap extra: pip install 'esp32emu[mcap]'") from None
        self._f = _RecordFile(_create(path, _is_our_mcap))
        self._w = Writer(self._f)  # type: ignore[arg-type]
        self._w.start(profile="", library="esp32emu")
        self._ids: dict[str, int] = {}
        self._seq = 0
        self.topics = TopicMessages()
        schema_ids: dict[str, int] = {}
        for ch in channels():
            if ch.schema_name not in schema_ids:
                schema_ids[ch.schema_name] = self._w.register_schema(
                    name=ch.schema_name, encoding="jsonschema", data=json.dumps(ch.schema).encode()
                )
            self._ids[ch.topic] = self._w.register_channel(
                topic=ch.topic, message_encoding="json", schema_id=schema_ids[ch.schema_name]
            )

    def begin(self, wall_start_ns: int, shape: RobotShape | None) -> None:
        """Emulator time 0 is the wall-clock instant ``wall_start_ns``; ``shape`` poses the scene."""
        self.topics.wall_start_ns = wall_start_ns
        self.topics.shape = shape

    def write(self, rec: Record) -> None:
        for topic, ns, body in self.topics.messages(rec):
            self._add(topic, ns, body)
        now = time.monotonic()
        if rec.stream == Stream.META or now - self._flushed >= FLUSH_INTERVAL_S:
            self._flushed = now
            self._flush()

    def _flush(self) -> None:
        """End the chunk in progress and put it on disk, so a killed daemon's file reads back.

        The writer otherwise holds messages until a 1 MiB chunk fills (most of a minute of
        recording) and the summary until :meth:`close`, so a SIGKILL would leave a file of 0
        bytes. Flushed chunks are whole, compressed and indexed like any other, so a file that is
        closed normally stays a complete, indexed MCAP; one that is not ends after its last
        flushed chunk, which :func:`read_recording` reads.
        """
        flush = getattr(self._w, "flush", None)  # not in the oldest mcap releases
        if flush is not None:
            flush()
        else:
            self._f.flush()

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
        if not self._f.closed:
            self._w.finish()  # type: ignore[no-untyped-call]
        self._f.close()

    def abandon(self) -> None:
        self._f.abandon()


# ---------------------------------------------------------------------- the recorder
@dataclass
class Recorder:
    """Subscribes to an emulator and writes every emission and serial chunk to a sink.

    Use :func:`open_recorder`; call :meth:`close` (or use it as a context manager) to finish
    the file. It runs on the thread that steps the emulator, so it needs no locks.

    A write error raises :class:`RecordWriteError` out of whatever emitted the record, unless
    ``on_error`` is given: then recording stops (:attr:`error` says why), ``on_error`` is told
    once, and the emulator runs on unrecorded.
    """

    emu: Emulator
    sink: _Sink
    path: str
    count: int = 0
    on_error: Callable[[str], None] | None = None
    #: Why recording stopped before :meth:`close` (a write error), or None.
    error: str | None = None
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
        begin = getattr(self.sink, "begin", None)  # a Foxglove sink: its log times and scene
        if begin is not None:
            robot = emu.profile.robot
            begin(int((wall_start - emu.now_ms / 1000) * 1e9),
                  RobotShape(robot.wheel_radius_m, robot.com_height_m, robot.track_m))  # fmt: skip
        self._put(Record(0, Stream.META, 0, meta), counted=False)
        if emu.keep_outputs and emu.boots == 1:
            for item in emu.outputs:  # a virtual-clock emulator kept what it emitted before us
                self._write(item, ts=item.t)
        elif emu.boots == 1:
            for item in emu.boot_emissions:  # the ROM banner and ``boot``, emitted at construction
                self._write(item, ts=item.t)
        emu.add_listener(self._on_emission)
        emu.serial.taps.append(self._on_serial)

    def _write(self, item: Emission, *, ts: float) -> None:
        if item.kind == "motor":  # the frame's own "t" is the record's
            data: Any = {k: v for k, v in item.data.items() if k != "t"}
        else:
            data = item.data
        if item.kind not in STREAMS:
            return
        self._put(Record(ts, item.kind, item.t, data))

    def _put(self, rec: Record, *, counted: bool = True) -> None:
        if self.error is not None:
            return  # stopped: still subscribed (a tap list must not change while it is walked)
        try:
            self.sink.write(rec)
        except RecordWriteError as exc:
            self._stop(str(exc))
            return
        self.count += counted

    def _stop(self, error: str) -> None:
        self.error = error
        self.sink.abandon()
        if self.on_error is None:
            raise RecordWriteError(f"--record {self.path}: {error}")
        self.on_error(error)

    def _on_emission(self, item: Emission) -> None:
        self._write(item, ts=self.emu.now_ms)
        if item.kind == "motor":  # the physical robot beside what the firmware believes, at 50 Hz
            self._put(Record(self.emu.now_ms, Stream.TRUTH, item.t, truth(self.emu.robot)))

    def _on_serial(self, direction: str, data: bytes) -> None:
        self._put(Record(self.emu.now_ms, Stream.SERIAL, self.emu.board_ms, data.decode("latin-1"), direction))

    def close(self) -> None:
        """Unsubscribe and finish the file (MCAP writes its summary here). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.emu.remove_listener(self._on_emission)
        if self._on_serial in self.emu.serial.taps:
            self.emu.serial.taps.remove(self._on_serial)
        if self.error is None:
            try:
                self.sink.close()
            except RecordWriteError as exc:  # the last buffer or the MCAP summary did not fit
                self._stop(str(exc))

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _create(path: str, ours: Callable[[bytes], bool]) -> int:
    """The recording's file, opened for writing: new, empty, or an earlier esp32emu recording
    (a rerun replaces its own output); a user's file or any symlink is refused, untouched."""
    from esp32emu.owned_paths import PathInUseError, open_output_file

    try:
        return open_output_file(path, what="--record", ours=ours)
    except PathInUseError as exc:
        raise RecordError(str(exc)) from None


def _is_our_jsonl(head: bytes) -> bool:
    """Whether a file starting with ``head`` is a JSONL recording (its meta line comes first)."""
    first = head.split(b"\n", 1)[0]
    return first.startswith(b'{"ts":') and b'"stream":"meta"' in first and b'"format":"esp32emu-recording"' in first


#: The 8 bytes an MCAP file starts and, once its writer finished it, ends with; the header
#: record after the first ones names the library that wrote it.
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _is_our_mcap(head: bytes) -> bool:
    """Whether a file starting with ``head`` is an MCAP recording esp32emu wrote."""
    return head.startswith(_MCAP_MAGIC) and b"esp32emu" in head[:64]


def _is_mcap_path(path: str) -> bool:
    """Which format ``path`` names: MCAP, or JSONL (RecordError for any other suffix)."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".jsonl", ".json", ".ndjson", ".mcap"):
        raise RecordError(f"--record {path}: unknown suffix {suffix!r} (use .jsonl or .mcap)")
    return suffix == ".mcap"


def check_record_path(path: str | os.PathLike[str]) -> None:
    """Raise :class:`RecordError` now if :func:`open_sink` would refuse ``path`` (a bad suffix,
    a user's file, a missing directory): checked before a run that records later."""
    from esp32emu.owned_paths import output_file_refusal

    path = os.fspath(path)
    ours = _is_our_mcap if _is_mcap_path(path) else _is_our_jsonl
    problem = output_file_refusal(path, what="--record", ours=ours)
    if problem is not None:
        raise RecordError(problem)


def open_sink(path: str | os.PathLike[str]) -> _Sink:
    """A writer of :class:`Record` values to ``path``; the suffix picks the format.

    What :func:`open_recorder` writes through, and what ``esp32emu tap`` uses to record a real
    board in the same schema (so ``plot``, ``replay`` and Foxglove read both).
    """
    path = os.fspath(path)
    return _McapSink(path) if _is_mcap_path(path) else _JsonlSink(path)


def open_recorder(
    path: str | os.PathLike[str], emu: Emulator, *, on_error: Callable[[str], None] | None = None
) -> Recorder:
    """Start recording ``emu`` to ``path``; the suffix picks the format (``.jsonl``, ``.mcap``).

    ``on_error``: what a write error does (see :class:`Recorder`); by default it is raised.
    """
    path = os.fspath(path)
    sink = open_sink(path)
    rec = Recorder(emu, sink, path, on_error=on_error)
    rec.start()
    return rec


# ---------------------------------------------------------------------- reading
#: Format versions :func:`read_recording` understands. A meta record without a ``version`` is
#: read as version 1: the field was there from the first recorder on, so only a hand-made file
#: lacks it, and refusing those would refuse test fixtures and scripts for no safety gained.
READABLE_VERSIONS: frozenset[int] = frozenset({FORMAT_VERSION})
#: The largest magnitude a number in a record may have: beyond 2**53 ms (285,000 years) a float
#: no longer holds every integer, and no recorder writes such a time; a flipped byte can.
_MAX_MAGNITUDE = 2**53
_KNOWN_STREAMS = frozenset(str(s) for s in STREAMS)

#: A callback told, in one line, about a recording that was read only in part.
Warn = Callable[[str], None]


def _warn_on_stderr(message: str) -> None:
    print(f"esp32emu: warning: {message}", file=sys.stderr)


def _number(x: Any) -> bool:
    """A finite JSON number of a sane size (``true`` is not one, though Python's bool is an int)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    return abs(x) <= _MAX_MAGNITUDE if isinstance(x, int) else math.isfinite(x) and abs(x) <= _MAX_MAGNITUDE


def _integer(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and abs(x) <= _MAX_MAGNITUDE


def _telemetry_problem(data: dict[str, Any]) -> str | None:
    if "t" not in data:
        return "telemetry without its board time 't'"
    for f in TELEMETRY:
        key = f.key
        if key not in data:
            continue
        value = data[key]
        if key == "t":  # replay aligns on it and tells board resets apart by it going back
            ok, want = _integer(value), "an integer"
        elif f.type is str:
            ok, want = isinstance(value, str), "a string"
        else:
            ok, want = _number(value), "a finite number"
        if not ok:
            return f"telemetry {_short(key)} is {_short(value)}, not {want}"
    return None


def _meta_problem(data: dict[str, Any]) -> str | None:
    if "format" in data and data["format"] != "esp32emu-recording":
        return f"meta format is {_short(data['format'])}, not 'esp32emu-recording'"
    version = data.get("version", 1)
    if not _integer(version) or version not in READABLE_VERSIONS:
        readable = ", ".join(str(v) for v in sorted(READABLE_VERSIONS))
        return f"format version {_short(version)}, not {readable}: written by another esp32emu version?"
    if "seed" in data and not _integer(data["seed"]):
        return f"meta seed is {_short(data['seed'])}, not an integer"
    if "profile" in data and not isinstance(data["profile"], str):
        return f"meta profile is {_short(data['profile'])}, not a string"
    return None


def _control_problem(data: dict[str, Any]) -> str | None:
    if not isinstance(data.get("action"), str):
        return f"control action is {_short(data.get('action'))}, not a string"
    if data.get("params") is not None and not isinstance(data["params"], dict):
        return f"control params is {_short(data['params'])}, not an object"
    if data["action"] == "baud" and data.get("baud") is not None and not _integer(data["baud"]):
        return f"control baud is {_short(data['baud'])}, not an integer"
    return None


def record_problem(rec: Record) -> str | None:
    """What is wrong with ``rec`` as a record of a recording, or ``None`` when nothing is.

    The one place that says what a reader of recordings may rely on, so that ``plot``,
    ``replay`` and any other consumer need no type checks of their own (and cannot each crash
    differently on a damaged file): ``ts`` and ``t`` finite numbers, ``stream`` a known name,
    ``data`` of the shape its stream has (telemetry an object with an integer ``t`` and every
    known field of its documented type, motor frames numeric ``l``/``r``, text and serial data a
    string, serial data latin-1 bytes with ``dir`` ``in``/``out``, events named, control
    actions named) and the meta record of a format version this code reads.
    """
    if not isinstance(rec.stream, str) or rec.stream not in _KNOWN_STREAMS:
        return f"unknown stream {_short(rec.stream)} (known: {', '.join(sorted(_KNOWN_STREAMS))})"
    if not _number(rec.ts):
        return f"ts is {_short(rec.ts)}, not a finite number"
    if not _number(rec.t):
        return f"t is {_short(rec.t)}, not a finite number"
    if not isinstance(rec.dir, str):
        return f"dir is {_short(rec.dir)}, not a string"
    data, stream = rec.data, rec.stream
    if stream == Stream.SERIAL:
        if rec.dir not in ("in", "out"):
            return f"serial dir is {_short(rec.dir)}, not 'in' or 'out'"
        if not isinstance(data, str) or any(ord(c) > 0xFF for c in data):
            return f"serial data is {_short(data)}, not bytes as a latin-1 string"
        return None
    if stream == Stream.TEXT:
        return None if isinstance(data, str) else f"text data is {_short(data)}, not a string"
    if not isinstance(data, dict):
        return f"{stream} data is {_short(data)}, not an object"
    if stream == Stream.TELEMETRY:
        return _telemetry_problem(data)
    if stream == Stream.META:
        return _meta_problem(data)
    if stream == Stream.EVENT:
        return None if isinstance(data.get("ev"), str) else f"event name 'ev' is {_short(data.get('ev'))}, not a string"
    if stream == Stream.CONTROL:
        return _control_problem(data)
    if stream == Stream.MOTOR:
        bad = next((k for k in ("l", "r") if not _number(data.get(k))), None)
        return None if bad is None else f"motor {_short(bad)} is {_short(data.get(bad))}, not a finite number"
    if stream == Stream.TRUTH:
        bad = next((k for k in ("pitch", "v") if k in data and not _number(data[k])), None)
        return None if bad is None else f"truth {_short(bad)} is {_short(data[bad])}, not a finite number"
    return None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def read_recording(path: str | os.PathLike[str], *, warn: Warn | None = None) -> Iterator[Record]:
    """Every record of a ``.jsonl`` or ``.mcap`` recording, in file order, each checked by
    :func:`record_problem`.

    Anything else than a recording raises :class:`RecordError` with one line naming the file
    (and, for JSONL, the line): never a parser's traceback. A file that merely stops early —
    what a recorder leaves when its daemon is killed mid-write: a cut last JSONL line, an MCAP
    without its summary, or ending inside a chunk — is read up to its last complete record and
    ``warn`` (default: a line on stderr) is told what was dropped, since the rest of a killed
    session is exactly what the user wants to look at.
    """
    path = os.fspath(path)
    say = _warn_on_stderr if warn is None else warn
    if path.lower().endswith(".mcap"):
        yield from _read_mcap(path, say)
    else:
        yield from _read_jsonl(path, say)


def _read_jsonl(path: str, warn: Warn) -> Iterator[Record]:
    # Binary, split on "\n" only: a byte that is not UTF-8 is this line's error, not a
    # UnicodeDecodeError out of the file iterator, and "\r" inside a line stays a JSON error.
    count = 0
    with open(path, "rb") as f:
        for n, raw in enumerate(f, 1):
            complete = raw.endswith(b"\n")  # only the very last line of a file can lack it
            try:
                line = raw.decode("utf-8")
                if not line.strip():
                    continue
                obj = json.loads(line)
            except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
                if not complete:  # cut off mid-line (or mid-character): the recorder was stopped
                    if count == 0:
                        raise RecordError(
                            f"{path}:{n}: not an esp32emu record (its only line is cut off: {_why(exc)})"
                        ) from None
                    warn(
                        f"{path}:{n}: the last line is incomplete (the recorder was stopped mid-write, "
                        f"e.g. a killed daemon or a full disk); read the {count} records before it"
                    )
                    return
                raise RecordError(f"{path}:{n}: not an esp32emu record ({_why(exc)})") from None
            rec, problem = _jsonl_record(obj)
            if problem is not None:
                raise RecordError(f"{path}:{n}: not an esp32emu record ({problem})")
            assert rec is not None
            count += 1
            yield rec


def _why(exc: ValueError) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"byte 0x{exc.object[exc.start]:02x} at column {exc.start + 1} is not UTF-8 text"
    if isinstance(exc, json.JSONDecodeError):  # its own "line 1" would contradict the file's line number
        return f"not JSON: {exc.msg.removesuffix(' at')} at column {exc.colno}"
    return str(exc)


def _jsonl_record(obj: Any) -> tuple[Record | None, str | None]:
    if not isinstance(obj, dict):
        return None, f"a JSON {type(obj).__name__}, not an object"
    missing = [k for k in ("ts", "stream", "t", "data") if k not in obj]
    if missing:
        return None, "no " + ", ".join(repr(k) for k in missing)
    rec = Record(obj["ts"], obj["stream"], obj["t"], obj["data"], obj.get("dir", ""))
    return rec, record_problem(rec)


class _EndWatch:
    """A binary file that remembers whether a read hit its end (got fewer bytes than asked).

    How a file that stops early is told from a damaged one: the mcap parser's error at a cut
    comes from reading past the end (``EndOfFile``, a ``struct.error`` of a short read, a chunk
    too short to decompress), while damage inside the file fails on bytes that are all there.
    """

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.hit_end = False

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n < 0 or len(data) < n:
            self.hit_end = True
        return data


def _read_mcap(path: str, warn: Warn) -> Iterator[Record]:
    try:
        from mcap.exceptions import RecordLengthLimitExceeded
        from mcap.reader import NonSeekingReader
    except ImportError:
        raise RecordError("reading .mcap needs the mcap extra: pip install 'esp32emu[mcap]'") from None
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise RecordError(f"{path}: not an esp32emu record (an empty file: the recorder wrote nothing)")
        if f.read(8) != _MCAP_MAGIC:
            raise RecordError(f"{path}: not an esp32emu record (not an MCAP file: no MCAP magic at the start)")
        f.seek(size - 8)
        finished = size > 16 and f.read(8) == _MCAP_MAGIC  # the writer's finish() got to the end
        f.seek(0)
        src = _EndWatch(f)
        # Read linearly, not through make_reader: its seeking reader starts at the footer, which a
        # killed recorder never wrote. No record can be longer than the file, so a damaged length
        # fails at once instead of asking for gigabytes.
        reader = NonSeekingReader(src, validate_crcs=True, record_size_limit=size)  # type: ignore[arg-type]
        messages = reader.iter_messages(log_time_order=False)
        n = 0
        last_ts = 0.0
        wall_start_ns = 0
        while True:
            try:
                _schema, channel, message = next(messages)
            except StopIteration:
                return
            except Exception as exc:  # the parser's errors on damaged bytes are no closed set
                cut = src.hit_end or isinstance(exc, RecordLengthLimitExceeded)
                what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                if cut and not finished and n > 0:
                    warn(
                        f"{path}: the file stops early (its recorder did not finish it, e.g. a killed "
                        f"daemon or a full disk); read {n} messages, up to emulator time {last_ts / 1000:.1f} s"
                    )
                    return
                where = "before its first message" if n == 0 else f"after message {n}"
                raise RecordError(f"{path}: not an esp32emu record (damaged MCAP {where}: {what})") from None
            n += 1
            stream = stream_of(channel.topic)
            if stream is None:
                continue  # the foxglove.Log copy of events and control actions, or a topic we do not read
            rec, problem = _mcap_record(stream, message.data, message.log_time, wall_start_ns)
            if problem is not None or rec is None:
                raise RecordError(f"{path}: message {n} on {channel.topic}: not an esp32emu record ({problem})")
            if stream == Stream.META and _number(rec.data.get("wall_start")):
                wall_start_ns = message.log_time  # older files: 0 (log time was emulator time)
            last_ts = rec.ts
            yield rec


def _mcap_record(stream: str, raw: bytes, log_time: int, wall_start_ns: int) -> tuple[Record | None, str | None]:
    """One MCAP message body as a :class:`Record`, and what is wrong with it."""
    try:
        body = json.loads(raw)
    except ValueError as exc:
        return None, _why(exc)
    if not isinstance(body, dict):
        return None, f"a JSON {type(body).__name__}, not an object"
    if stream == Stream.META:  # emulator time 0; its log time is the wall-clock start (older files: 0)
        ts: Any = 0 if _number(body.get("wall_start")) else (log_time - wall_start_ns) / 1e6
    else:
        ts = body.pop("ts") if "ts" in body else (log_time - wall_start_ns) / 1e6
    if stream == Stream.SERIAL:
        missing = [k for k in ("t", "data", "dir") if k not in body]
        if missing:
            return None, "no " + ", ".join(repr(k) for k in missing)
        rec = Record(ts, Stream.SERIAL, body["t"], body["data"], body["dir"])
    elif stream == Stream.META:
        rec = Record(ts, stream, 0, body)
    elif stream == Stream.TELEMETRY:  # telemetry carries its own "t" in the payload; the others got it added
        rec = Record(ts, stream, body.get("t", 0), body)
    else:
        t = body.pop("t", 0)
        rec = Record(ts, stream, t, body.get("line", "") if stream == Stream.TEXT else body)
    return rec, record_problem(rec)
