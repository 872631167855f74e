"""A running emulator daemon seen from a test: start it, poke it, watch what it emitted.

:class:`BoardHandle` is what the ``esp32emu`` pytest fixture yields and what the scenario
runner drives in real time. It runs the real daemon as a child process (``python -m esp32emu
--pty``), so the client under test opens a real pty exactly as it opens ``/dev/esp32``; the
handle talks to the daemon only through its control socket, like ``esp32emu ctl`` does. A
background thread holds one subscription to the event, motor, telemetry and control streams
and files every message into lists the test can read at any moment (``watch=False`` leaves it
out, for a test that measures the daemon itself). The daemon's stderr goes to a file in the
handle's workdir, never to a pipe: a pipe nobody reads fills at 64 KiB and stalls the daemon.

The daemon runs with ``--exit-with-parent``: a test process killed outright (``kill -9``, a
cancelled CI job) takes its boards along, and each removes the handle's workdir on its way out.
That works because the workdir holds nothing but the daemon's own socket and link: the stderr
file has no name there (an anonymous temporary file, read through its descriptor), so nothing
is left to remove after the parent is gone.

The subscription asks the daemon to replay its event and control history first, so
``.events`` starts at the board's first ``boot`` however late the handle connected: on a
loaded machine (``pytest -n 8`` on two cores) the board can be calibrated before the handle
subscribes, and a ``wait_for("ready")`` must still find that ``ready``.

Why a subprocess and not an in-process daemon: the client under test may block, fork or hold
the GIL; a separate process keeps the board's real-time loop honest and makes teardown
checkable (the process is gone, or it leaked).
"""

from __future__ import annotations

import contextlib
import os
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from esp32emu.control.client import ControlClient
from esp32emu.control.verbs import ControlVerbs
from esp32emu.errors import ControlError, ControlUnreachable, EmuError
from esp32emu.profile_files import DEFAULT_PROFILE
from esp32emu.streams import Stream

__all__ = ["BoardHandle", "MotorFrame", "StartError", "WaitTimeout", "board_ms_passed", "format_event", "short_tmpdir"]

#: Streams the background reader subscribes to (``serial`` is left out: it doubles the traffic).
_STREAMS = [Stream.EVENT, Stream.MOTOR, Stream.TELEMETRY, Stream.CONTROL]
_EVENT_TAIL = 12
#: Seconds a control request may take before the handle gives up on the daemon. Generous: a
#: daemon starved of CPU (``pytest -n 8`` on two busy cores) answers late, not never.
REQUEST_TIMEOUT_S = 60.0
#: Seconds a daemon gets to exit after SIGTERM before it is killed (and reported as a leak).
STOP_TIMEOUT_S = 60.0


class MotorFrame(NamedTuple):
    """One motor frame the board sent to the ESCs: board ms since boot, left, right."""

    t: int
    l: int  # noqa: E741 - the wire name
    r: int


class WaitTimeout(AssertionError):
    """``wait_for`` gave up. An AssertionError, so pytest reports it as a plain test failure."""


class StartError(EmuError):
    """The daemon did not come up (its stderr is in the message)."""


def short_tmpdir(prefix: str = "esp32emu-") -> str:
    """A fresh private directory with a short path.

    Unix socket paths are limited to 107 bytes, and pytest's ``tmp_path`` under xdist can be
    longer than that, so sockets and links live under ``$TMPDIR`` (or ``/tmp``) instead.
    """
    base = tempfile.gettempdir()
    if len(base) > 60:
        base = "/tmp"
    return tempfile.mkdtemp(prefix=prefix, dir=base)


def board_ms_passed(last_t: int | None, t: int) -> int:
    """Board ms between two successive stamps ``last_t`` and ``t`` of a board's output.

    ``t`` restarts at 0 when the board resets, so a stamp below the last one counts from 0.
    """
    if last_t is None:
        return 0
    return t - last_t if t >= last_t else t


def format_event(t: int | None, ev: dict[str, Any]) -> str:
    """``1203 ms  armed src=jetson``: one line of a failure message."""
    rest = " ".join(f"{k}={v}" for k, v in ev.items() if k != "ev")
    when = f"{t:>7} ms" if t is not None else "       ?  "
    return f"{when}  {ev.get('ev', ev)} {rest}".rstrip()


def _caller() -> str:
    """``test_x.py:12`` of the code that called into the handle (for leak messages)."""
    frame = sys._getframe(2)
    here = os.path.dirname(os.path.abspath(__file__))
    while frame.f_back is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == here:
        frame = frame.f_back
    return f"{os.path.basename(frame.f_code.co_filename)}:{frame.f_lineno}"


#: Daemon flags that each add one endpoint line to its stdout, after the pty's, in this order.
_ENDPOINT_FLAGS = ("--tcp", "--rfc2217")


def _endpoint_count(argv: Sequence[str]) -> int:
    """How many endpoint lines a daemon started with ``argv`` prints: the pty, then one each for
    ``--tcp`` and ``--rfc2217`` (``--tcp 0`` or ``--tcp=0``; given twice, the last one wins)."""
    given = {a.split("=", 1)[0] for a in argv if a.split("=", 1)[0] in _ENDPOINT_FLAGS}
    return 1 + len(given)


def _option_args(options: dict[str, Any]) -> list[str]:
    """``tcp="127.0.0.1:0"`` -> ``--tcp 127.0.0.1:0``; ``True`` -> a bare flag."""
    args: list[str] = []
    for key, value in options.items():
        if value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        args += [flag] if value is True else [flag, str(value)]
    return args


class _Deadline:
    """The end of a ``wait_for``: ``timeout`` of wall time and of board time, or a hard wall cap."""

    def __init__(self, handle: BoardHandle, timeout: float) -> None:
        self.handle, self.timeout = handle, timeout
        self.wall0 = time.monotonic()
        self.board0 = handle._board_elapsed_ms
        self.cap = self.wall0 + max(3 * timeout, timeout + 30.0)

    def left(self) -> float:
        """Seconds to sleep before looking again; ≤ 0 once the wait is over."""
        now = time.monotonic()
        if now >= self.cap:
            return 0.0
        wall_left = self.wall0 + self.timeout - now
        if wall_left > 0:
            return wall_left
        if not self.handle.watch:
            return 0.0  # no stream shows board time passing: the wall clock alone ends the wait
        if self.handle._board_elapsed_ms - self.board0 >= self.timeout * 1000:
            return 0.0
        return min(0.05, self.cap - now)  # the board is behind the wall clock: give it its time

    def __str__(self) -> str:
        wall = time.monotonic() - self.wall0
        board = (self.handle._board_elapsed_ms - self.board0) / 1000
        return f"waited {wall:.2f} s of wall time, {board:.2f} s of board time"


class BoardHandle(ControlVerbs):
    """One emulated board daemon, started as a subprocess on its own pty and control socket.

    Args:
        profile: profile name or path (``esp32s3-balance``, ``legacy-rc-only``, a ``.toml``).
        seed: seeds every random source of the board, so a failing test replays.
        workdir: where the control socket and port symlink go (default: a fresh short tmpdir,
            removed at :meth:`close`). Unique per handle, so ``pytest -n 4`` workers never meet.
        record: also record every stream to this ``.jsonl``/``.mcap`` file.
        link: path of the port symlink the daemon keeps (default: ``esp32`` in ``workdir``).
        control: path of the daemon's control socket (default: ``control.sock`` in ``workdir``);
            a second board on the same path after the first stopped models a daemon restart.
        startup_timeout: seconds to wait for the daemon to print its port.
        python: interpreter that runs the daemon (default: this one).
        args: raw daemon command-line arguments, appended last, e.g. ``("--telemetry-hz", "2")``
            or ``("--tcp", "0")``. The ``--tcp``/``--rfc2217`` URLs end up in :attr:`endpoints`
            and :attr:`url` whether given here or as options.
        watch: hold the background subscription that fills :attr:`events`, :attr:`telemetry`,
            :attr:`motor_frames` and :attr:`control_log` (what :meth:`wait_for` reads). ``False``
            leaves the daemon with no subscriber, for a test that measures the daemon's own CPU,
            sockets or clients and would be disturbed by one; requests still work.
        **options: further daemon flags, e.g. ``tcp="127.0.0.1:5555"`` -> ``--tcp 127.0.0.1:5555``.
    """

    def __init__(
        self,
        *,
        profile: str = DEFAULT_PROFILE,
        seed: int = 0,
        workdir: str | None = None,
        record: str | os.PathLike[str] | None = None,
        link: str | None = None,
        control: str | None = None,
        startup_timeout: float = 30.0,
        python: str | None = None,
        args: Sequence[str] = (),
        watch: bool = True,
        **options: Any,
    ) -> None:
        self.profile = profile
        self.seed = seed
        self._own_dir = workdir is None
        self.workdir = workdir or short_tmpdir()
        self.control_path = control or os.path.join(self.workdir, "control.sock")
        self.link = link or os.path.join(self.workdir, "esp32")
        self.record = os.fspath(record) if record is not None else None
        self.startup_timeout = startup_timeout
        self._python = python or sys.executable
        self._options = options
        self.args: tuple[str, ...] = tuple(args)
        self.watch = watch
        #: Seconds from spawning the daemon until it had printed its endpoints (set by :meth:`start`).
        self.startup_s: float | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self.endpoints: list[str] = []
        self.events: list[dict[str, Any]] = []
        self.event_times: list[int] = []
        self.motor_frames: list[MotorFrame] = []
        self.telemetry: list[dict[str, Any]] = []
        self.control_log: list[dict[str, Any]] = []
        self.text: list[str] = []
        self.dropped = 0
        self._cursor = 0
        self._cond = threading.Condition()
        self._req: ControlClient | None = None
        self._req_lock = threading.Lock()
        self._stream: ControlClient | None = None
        self._reader: threading.Thread | None = None
        self._serials: list[tuple[Any, str]] = []  # (Serial, where the test opened it)
        self.unclosed_serials: list[str] = []
        self._stderr_file: Any = None  # anonymous: nothing of the handle's is left in the workdir
        self._stderr_final: str | None = None
        self._baud: int | None = None
        self.start_state: dict[str, Any] = {}
        self._uptime_ref: tuple[float, int] = (time.monotonic(), 0)
        self.closed = False
        self.leftover_paths: list[str] = []
        self.history_lost = 0
        self._board_last_t: int | None = None
        self._board_elapsed_ms = 0  # board time the live stream has shown passing (resets included)

    # ================================================================== lifecycle
    def start(self) -> BoardHandle:
        """Start the daemon, connect, subscribe; returns self. Raises StartError with stderr."""
        cmd = [
            self._python, "-m", "esp32emu", "--pty",
            "--control", self.control_path, "--link", self.link,
            "--seed", str(self.seed), "--profile", self.profile,
            "--exit-with-parent",
        ]  # fmt: skip
        if self._own_dir:
            cmd += ["--workdir", self.workdir]
        if self.record:
            cmd += ["--record", self.record]
        cmd += _option_args(self._options)
        cmd += self.args
        self._stderr_file = tempfile.TemporaryFile(dir=self.workdir)  # noqa: SIM115 - closed in close()
        env = dict(os.environ)
        env.pop("ESP32EMU_CONTROL", None)
        try:
            spawned = time.monotonic()
            self.proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr_file, env=env
            )
            # the daemon prints one endpoint per line: the pty, then --tcp, then --rfc2217
            self.endpoints = self._read_endpoints(_endpoint_count(cmd))
            self.startup_s = time.monotonic() - spawned
            self._req = ControlClient(self.control_path, timeout=REQUEST_TIMEOUT_S)
            if self.watch:
                self._subscribe()
            else:
                self.start_state = self.state()
                self._uptime_ref = (time.monotonic(), int(self.start_state.get("uptime_ms", 0)))
        except BaseException:
            self.close()
            raise
        return self

    def _subscribe(self) -> None:
        """Open the background subscription (history first) and start the thread that files it."""
        self._stream = ControlClient(self.control_path, timeout=None)  # type: ignore[arg-type]
        reply = self._stream.subscribe(_STREAMS, history=True)
        self.start_state = reply.get("state", {})
        self.history_lost = int(reply.get("history", {}).get("lost", 0))
        self._uptime_ref = (time.monotonic(), int(self.start_state.get("uptime_ms", 0)))
        self._reader = threading.Thread(target=self._read_stream, name=f"esp32emu-reader-{self.seed}", daemon=True)
        self._reader.start()

    def _read_endpoints(self, count: int) -> list[str]:
        assert self.proc is not None and self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + self.startup_timeout
        buf = b""
        try:
            while buf.count(b"\n") < count:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    waited = f"{self.startup_timeout:g} s"
                    raise StartError(f"esp32emu daemon printed no port within {waited}{self._stderr_tail()}")
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    self.proc.wait(timeout=5)
                    raise StartError(f"esp32emu daemon exited with {self.proc.returncode}{self._stderr_tail()}")
                buf += chunk
        finally:
            sel.close()
        return [line.decode().strip() for line in buf.split(b"\n")[:count]]

    def _stderr_bytes(self) -> bytes:
        """What the daemon wrote to its stderr file so far (read in place: the daemon appends)."""
        if self._stderr_file is None or self._stderr_file.closed:
            return b""
        fd = self._stderr_file.fileno()
        try:
            return os.pread(fd, os.fstat(fd).st_size, 0)
        except OSError:
            return b""

    def _stderr_tail(self) -> str:
        text = self._stderr_bytes()[-2000:].decode(errors="replace").strip()
        return ":\n" + text if text else ""

    def stderr_text(self) -> str:
        """Everything the daemon wrote to stderr so far (it goes to a file, so it never blocks).

        Still available after :meth:`close`, which removes the workdir.
        """
        if self._stderr_final is not None:
            return self._stderr_final
        return self._stderr_bytes().decode(errors="replace")

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Send the daemon ``sig`` and return its exit status once it has exited.

        A daemon still running :data:`STOP_TIMEOUT_S` later is killed (status ``-9``). The
        handle's own sockets and the tmpdir stay until :meth:`close`, so :meth:`stderr_text`
        still reads what the daemon said on its way out. Returns at once if it already exited.
        """
        if self.proc is None:
            raise StartError("esp32emu board was never started")
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        return self.proc.returncode

    def close(self) -> None:
        """Stop everything this handle started: serials, reader thread, sockets, daemon, tmpdir.

        Safe to call twice. The daemon gets SIGTERM (it removes its socket and link), then
        SIGKILL if it does not exit within :data:`STOP_TIMEOUT_S` (generous: a daemon starved of
        CPU on a loaded machine finishes its current catch-up first): :meth:`stop`.
        """
        if self.closed:
            return
        self.closed = True
        for ser, where in self._serials:
            if getattr(ser, "is_open", False):
                self.unclosed_serials.append(f"serial() handle on {ser.port} opened at {where} was not closed")
            with contextlib.suppress(Exception):
                ser.close()
        self._serials.clear()
        if self._stream is not None:
            with contextlib.suppress(OSError):
                self._stream.sock.shutdown(2)
        if self._reader is not None:
            self._reader.join(timeout=10)
        if self._stream is not None:
            self._stream.close()
        if self._req is not None:
            self._req.close()
        if self.proc is not None:
            self.stop()
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        if self._stderr_file is not None:
            self._stderr_final = self.stderr_text()
            self._stderr_file.close()
        # A daemon that exited cleanly removed its socket and link; anything left is its leak.
        self.leftover_paths = [p for p in (self.control_path, self.link) if os.path.lexists(p)]
        if self._own_dir:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __repr__(self) -> str:
        return f"<BoardHandle {self.profile} seed={self.seed} port={self.port or '-'}>"

    def __enter__(self) -> BoardHandle:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def returncode(self) -> int | None:
        """The daemon's exit status once it has exited (0 after a clean SIGTERM)."""
        return None if self.proc is None else self.proc.poll()

    @property
    def reader_alive(self) -> bool:
        return self._reader is not None and self._reader.is_alive()

    # ================================================================== the stream
    def _read_stream(self) -> None:
        assert self._stream is not None
        try:
            for msg in self._stream.messages():
                self._file(msg)
        except (ControlError, OSError, ValueError):
            pass  # the daemon went away or close() shut the socket: end of stream
        finally:
            with self._cond:
                self._cond.notify_all()

    def _file(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        with self._cond:
            self.dropped = max(self.dropped, int(msg.get("dropped", 0)))
            if kind == Stream.EVENT:
                self.events.append(msg["data"])
                self.event_times.append(msg.get("t", 0))
            elif kind == Stream.MOTOR:
                self.motor_frames.append(MotorFrame(msg["t"], msg["l"], msg["r"]))
                self._board_time(msg["t"])
            elif kind == Stream.TELEMETRY:
                self.telemetry.append(msg["data"])
                self._board_time(msg.get("t", 0))
            elif kind == Stream.CONTROL:
                self.control_log.append(msg["data"])
            elif kind == Stream.TEXT:
                self.text.append(str(msg.get("data")))
            self._cond.notify_all()

    def _board_time(self, t: int) -> None:
        """Count board time passing, as the stream shows it (``_cond`` held); ``t`` restarts at a reset."""
        self._board_elapsed_ms += board_ms_passed(self._board_last_t, t)
        self._board_last_t = t

    # ================================================================== ports
    @property
    def port(self) -> str:
        """The pty slave path clients open (follows a USB CDC re-enumeration through the link)."""
        with contextlib.suppress(OSError):
            if os.path.islink(self.link):
                return os.path.realpath(self.link)
        return self.endpoints[0] if self.endpoints else ""

    @property
    def url(self) -> str | None:
        """The ``socket://`` (``--tcp``) or ``rfc2217://`` URL, when the board serves one."""
        return self.endpoints[1] if len(self.endpoints) > 1 else None

    @property
    def baud(self) -> int:
        """The profile's ``serial.baud`` (what a real client configures)."""
        if self._baud is None:
            prof = self.request("profile")["profile"]
            self._baud = int(prof.get("serial", {}).get("baud", 115200))
        return self._baud

    def serial(self, **kw: Any) -> Any:
        """An open pyserial ``Serial`` on the port at the profile baud.

        Close it when done (``with board.serial() as ser:``), as a client must close its port.
        :meth:`close` closes any still open, and lists each in :attr:`unclosed_serials` with the
        line that opened it: the pytest fixture's leak check reports them.
        Keyword arguments go to ``serial.Serial`` (``timeout`` defaults to 1 s).
        """
        import serial  # pyserial: imported here so loading the plugin stays cheap

        kw.setdefault("baudrate", self.baud)
        kw.setdefault("timeout", 1.0)
        ser = serial.Serial(self.port, **kw)
        self._serials.append((ser, _caller()))
        self._await_attached()
        return ser

    def _await_attached(self) -> None:
        """Return once the daemon has noticed the new opener of its port.

        The daemon polls for an opener; on a loaded machine that can take a while, and bytes a
        test writes before it has can go unseen. So ``serial()`` hands the port over only once
        the board reports a client connected (transports other than the pty may never say so).
        """
        deadline = time.monotonic() + REQUEST_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.state().get("serial", {}).get("connected", True):
                return
            time.sleep(0.02)

    # ================================================================== control
    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One raw control request (raises ControlError with the daemon's reason)."""
        if self._req is None:
            raise ControlUnreachable("esp32emu board is not running")
        with self._req_lock:
            return self._req.request(cmd, **fields)

    # ================================================================== time
    def uptime_ms(self) -> int:
        """Board-process uptime now, estimated from the subscription snapshot (no request)."""
        t0, up0 = self._uptime_ref
        return up0 + int((time.monotonic() - t0) * 1000)

    @property
    def board_time_ms(self) -> int:
        """Board ms the live stream has shown passing since the handle subscribed (resets included).

        Behind :meth:`uptime_ms` by the stream's latency, and by however long the board was
        starved of CPU (it runs late and catches up); a wait that counts board time uses this.
        """
        with self._cond:
            return self._board_elapsed_ms

    # ================================================================== waiting
    def last_events(self, n: int = _EVENT_TAIL) -> str:
        """The last ``n`` events, one per line, for failure messages."""
        with self._cond:
            pairs = list(zip(self.event_times, self.events, strict=True))[-n:]
        if not pairs:
            return "  (no events yet)"
        return "\n".join("  " + format_event(t, ev) for t, ev in pairs)

    def events_named(self, name: str) -> list[dict[str, Any]]:
        """Every event called ``name`` so far."""
        with self._cond:
            return [ev for ev in self.events if ev.get("ev") == name]

    def wait_for(
        self,
        what: str | Callable[[BoardHandle], Any],
        timeout: float = 5.0,
        **fields: Any,
    ) -> Any:
        """Block until an event arrives or a predicate holds; raise WaitTimeout otherwise.

        ``wait_for("armed", src="jetson")`` waits for an event with that name and fields. Like
        pexpect's ``expect`` it consumes: the search starts after the event the previous
        successful event wait matched, so arm/disarm/arm/disarm sequences read naturally.
        Returns the event dict.

        ``wait_for(lambda board: board.telemetry and board.telemetry[-1]["st"] == "ARMED")``
        polls the predicate with this handle every 20 ms and returns its first truthy value.
        Only this form works on a board started with ``watch=False`` (on the wall clock alone).

        ``timeout`` is board time: the wait is over once ``timeout`` seconds have passed on the
        wall clock *and* the board's own stream has shown ``timeout`` seconds of board time go by.
        On a quiet machine the two are the same; on a loaded one a board starved of CPU runs
        late, and a deadline on the wall clock alone would fail a test for the machine's sake.
        A hard limit of ``max(3 * timeout, timeout + 30)`` wall seconds still ends every wait.

        The failure message says what was awaited, for how long, which window it searched
        (which events, between which board times) and shows the last events.
        """
        __tracebackhide__ = True  # pytest shows the test's line, not this method
        deadline = _Deadline(self, timeout)
        if isinstance(what, str):
            if not self.watch:
                raise TypeError("waiting for an event needs the stream: this board was started with watch=False")
            return self._wait_event(what, fields, deadline)
        if fields:
            raise TypeError("field filters only apply to an event name")
        up0 = self.uptime_ms()
        while True:
            value = what(self)
            if value:
                return value
            left = deadline.left()
            if left <= 0 or (self.watch and not self.reader_alive):
                desc = getattr(what, "__name__", repr(what))
                window = f"polled the predicate from board uptime ~{up0} ms to ~{self.uptime_ms()} ms; {deadline}"
                raise WaitTimeout(self._timeout_message(f"predicate {desc}", timeout, window))
            with self._cond:
                self._cond.wait(min(0.02, left))  # woken early by a new stream message, if watching

    def _wait_event(self, name: str, fields: dict[str, Any], deadline: _Deadline) -> dict[str, Any]:
        __tracebackhide__ = True
        with self._cond:
            first = self._cursor
            while True:
                for i in range(self._cursor, len(self.events)):
                    ev = self.events[i]
                    if ev.get("ev") == name and all(ev.get(k) == v for k, v in fields.items()):
                        self._cursor = i + 1
                        return ev
                left = deadline.left()
                if left <= 0 or not self.reader_alive:
                    break
                self._cond.wait(left)
            window = f"{self._event_window(first)}; {deadline}"
        want = name + "".join(f" {k}={v!r}" for k, v in fields.items())
        raise WaitTimeout(self._timeout_message(f"event {want!r}", deadline.timeout, window))

    def _event_window(self, first: int) -> str:
        """Which events a failed event wait looked at, for its message (``_cond`` held)."""
        n = len(self.events)
        since = "since the board booted" if not self.history_lost else f"(the first {self.history_lost} were lost)"
        consumed = f"; events #1..#{first} were consumed by earlier waits" if first else ""
        if first >= n:
            return f"no new events: {n} received {since}{consumed}"
        t_a, t_b = self.event_times[first], self.event_times[n - 1]
        return f"events #{first + 1}..#{n} of {n} received {since} (board {t_a} ms .. {t_b} ms){consumed}"

    def _timeout_message(self, what: str, timeout: float, window: str = "") -> str:
        status = " (the board's stream ended: daemon gone?)" if self.watch and not self.reader_alive else ""
        tel = self.telemetry[-1] if self.telemetry else None
        last = (
            f"\nlast telemetry: st={tel.get('st')} p={tel.get('p')} ml={tel.get('ml')} mr={tel.get('mr')} "
            f"jet={tel.get('jet')} rc={tel.get('rc')} es={tel.get('es')} kill={tel.get('kill')}"
            if tel
            else ""
        )
        searched = f"\nsearched: {window}" if window else ""
        return (
            f"esp32emu: timed out after {timeout:g} s waiting for {what}{status}{searched}\n"
            f"last events (board ms since boot):\n{self.last_events()}{last}"
        )

    def motor_frames_since(self, t_ms: int) -> list[MotorFrame]:
        """Motor frames with board time ≥ ``t_ms`` (board ms since the last boot)."""
        with self._cond:
            return [f for f in self.motor_frames if f.t >= t_ms]
