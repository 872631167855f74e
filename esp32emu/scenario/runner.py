"""Run a validated scenario: the board, the optional client command, and the timed steps.

One loop owns scenario time. Between steps it keeps the runner's own repeated sends going
(heartbeats, ``send ... every``), watches the client process and the overall timeout, and
re-checks the condition of an ``expect`` step every poll period. The first failure ends the
run: a failed expectation (exit 1), the client exiting with the wrong status (3), or the
scenario's ``timeout_s`` passing (4). The client is stopped (SIGTERM to its process group,
then SIGKILL) and the board closed whatever happens.

That includes SIGTERM, SIGHUP and SIGINT to the runner (a CI job cancelled, a terminal closed):
inside :func:`stop_on_signals` a signal only sets a flag, which the loop checks every poll
period, so the run ends through the same cleanup as a failure (board stopped, its temp dir
removed), with exit status 128 + the signal number. No exception is thrown into the middle of
a cleanup.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TextIO

from esp32emu.control.actions import ACTIONS, Request
from esp32emu.errors import EmuError
from esp32emu.scenario.drivers import Driver
from esp32emu.scenario.model import Scenario, Step
from esp32emu.streams import Stream

__all__ = [
    "EXIT_BAD_FILE",
    "EXIT_CLIENT",
    "EXIT_FAILED",
    "EXIT_PASS",
    "EXIT_TIMEOUT",
    "RunResult",
    "StepResult",
    "run_scenario",
    "stop_on_signals",
    "stop_requested",
]

EXIT_PASS, EXIT_FAILED, EXIT_BAD_FILE, EXIT_CLIENT, EXIT_TIMEOUT = 0, 1, 2, 3, 4
_CLIENT_TAIL = 40
_STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
_stop_signum: list[int] = []  # the signal that asked the runner to stop, once one did


def stop_requested() -> int | None:
    """The signal number that asked the runner to stop, or None."""
    return _stop_signum[0] if _stop_signum else None


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """While inside, SIGTERM/SIGHUP/SIGINT make the running scenario (and suite) stop cleanly."""

    def handler(signum: int, frame: object) -> None:
        if not _stop_signum:
            _stop_signum.append(signum)

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, handler) for sig in _STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev)


def _check_stop() -> None:
    signum = stop_requested()
    if signum is not None:
        raise _Abort(128 + signum, f"stopped by {signal.Signals(signum).name}")


@dataclass
class StepResult:
    """What happened to one step: ``ok`` (action done), ``pass``/``fail`` (expectations), ``skipped``."""

    step: Step
    status: str
    t_ms: float
    elapsed_ms: float = 0.0
    message: str = ""
    detail: str = ""


@dataclass
class RunResult:
    """The outcome of a run."""

    scenario: Scenario
    mode: str
    exit_code: int = EXIT_PASS
    reason: str = ""
    steps: list[StepResult] = field(default_factory=list)
    client_cmd: list[str] | None = None
    client_rc: int | None = None
    client_output: str = ""
    duration_s: float = 0.0
    port: str | None = None
    invariant: str = ""  # the safety invariant that ended the run, if one did
    end_ms: float = 0.0  # scenario time when the run ended

    @property
    def failed_step(self) -> StepResult | None:
        """The step that failed (an expectation, or the step running when an invariant broke)."""
        return next((r for r in self.steps if r.status == "fail"), None)

    @property
    def passed(self) -> bool:
        return self.exit_code == EXIT_PASS

    @property
    def stopped_by_signal(self) -> bool:
        return self.exit_code > 128


class _Abort(Exception):
    def __init__(self, code: int, reason: str, detail: str = "", *, invariant: str = "") -> None:
        super().__init__(reason)
        self.code, self.reason, self.detail, self.invariant = code, reason, detail, invariant


@dataclass
class _Repeat:
    """A repeated send (``every``/``for``, or the scenario's heartbeat): its requests and schedule."""

    lines: list[str]
    every: float
    next_ms: float
    end_ms: float
    requests: tuple[Request, ...] = field(init=False)

    def __post_init__(self) -> None:
        self.requests = tuple(("send", f) for f in ACTIONS["send"].step_requests(self.lines, {}))


class _Run:
    def __init__(self, sc: Scenario, driver: Driver, client_cmd: list[str] | None, out: TextIO) -> None:
        self.sc, self.d, self.out = sc, driver, out
        self.client_cmd = client_cmd
        self.client: subprocess.Popen[bytes] | None = None
        self.client_rc: int | None = None
        self._client_log: Any = None
        self.repeats: list[_Repeat] = []
        self.heartbeat: _Repeat | None = None
        self.event_mark = 0  # events before this index are spent
        # the fault schedule laid over the steps (``--inject``): (scenario ms, request), in order
        self.timed = sorted((r for f in sc.schedule for r in f.requests()), key=lambda tr: tr[0])
        self.t0 = driver.now_ms()
        self.deadline = self.t0 + sc.timeout_s * 1000

    # ------------------------------------------------------------------ client
    def start_client(self, cwd: str | None, extra_env: dict[str, str]) -> None:
        if not self.client_cmd:
            return
        env = dict(os.environ)
        env.update(extra_env)
        env["ESP32EMU_PORT"] = self.d.port or ""
        if self.d.control_path:
            env["ESP32EMU_CONTROL"] = self.d.control_path
        self._client_log = tempfile.TemporaryFile()  # noqa: SIM115 - closed in stop_client()
        try:
            self.client = subprocess.Popen(
                self.client_cmd,
                cwd=cwd,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=self._client_log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        except OSError as exc:
            why = exc.strerror or exc
            raise _Abort(EXIT_CLIENT, f"client command could not start: {why}: {self.client_cmd[0]}") from None

    def check_client(self) -> None:
        if self.client is None or self.client_rc is not None:
            return
        rc = self.client.poll()
        if rc is None:
            return
        self.client_rc = rc
        want = self.sc.client.expect_exit if self.sc.client else 0
        if rc != want:
            raise _Abort(EXIT_CLIENT, f"client exited with status {rc} (expected {want})")

    def stop_client(self) -> str:
        if self.client is not None and self.client.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.client.pid, signal.SIGTERM)
            try:
                self.client.wait(timeout=5)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.client.pid, signal.SIGKILL)
                self.client.wait(timeout=5)
        if self._client_log is None:
            return ""
        self._client_log.seek(0)
        text: str = self._client_log.read()[-1_000_000:].decode(errors="replace")
        self._client_log.close()
        self._client_log = None
        return text

    # ------------------------------------------------------------------ time
    def rel(self, ms: float | None = None) -> float:
        """Board uptime in ms, the clock ``at`` is written in (what the report shows)."""
        return self.d.now_ms() if ms is None else ms

    def _repeat_due(self, now: float) -> float:
        nxt = math.inf
        for rep in [*self.repeats, *([self.heartbeat] if self.heartbeat else [])]:
            while rep.next_ms <= now and rep.next_ms <= rep.end_ms:
                self.d.act(rep.requests)
                rep.next_ms += rep.every
                if rep.next_ms < now - rep.every:  # fell behind (loaded machine): don't burst
                    rep.next_ms = now + rep.every
            if rep.next_ms <= rep.end_ms:
                nxt = min(nxt, rep.next_ms)
        self.repeats = [r for r in self.repeats if r.next_ms <= r.end_ms]
        return nxt

    def _schedule_due(self, now: float) -> float:
        """Apply the scheduled faults due by ``now``; when the next one is due (inf: none left)."""
        timed = self.timed
        while timed and timed[0][0] <= now:
            self.d.act([timed.pop(0)[1]])
        return timed[0][0] if timed else math.inf

    def check_invariants(self) -> None:
        broken = self.d.violation()
        if broken is not None:
            raise _Abort(EXIT_FAILED, str(broken), invariant=broken.invariant)

    def wait(self, until_ms: float, cond: Callable[[], bool] | None = None) -> bool:
        """Advance to ``until_ms``; True as soon as ``cond`` holds (False if time ran out)."""
        d = self.d
        while True:
            _check_stop()
            now = d.now_ms()
            nxt = min(self._repeat_due(now), self._schedule_due(now) if self.timed else math.inf)
            self.check_invariants()
            self.check_client()
            if cond is not None and cond():
                return True
            if now >= self.deadline:
                raise _Abort(EXIT_TIMEOUT, f"scenario timeout: {self.sc.timeout_s:g} s passed")
            if now >= until_ms:
                return False
            d.advance_to(min(until_ms, now + d.poll_ms, nxt, self.deadline))

    # ------------------------------------------------------------------ steps
    def run_step(self, step: Step, start: float) -> StepResult:
        self.wait(start)
        t = self.d.now_ms()
        a, v = step.action, step.value
        if a in ("expect", "expect_not"):
            # Events: anything after the event the previous event expectation matched (or
            # after its window, for expect_not), so an action step's immediate reply counts.
            # Telemetry and motor frames mean "from now on": only items arriving from here.
            first = self.event_mark if v.kind == Stream.EVENT else len(self.d.stream(v.kind))
            return self._expect(step, t, first)
        if a == "wait":
            self.wait(t + v)
            return StepResult(step, "ok", self.rel(t), self.d.now_ms() - t)
        if a == "heartbeat":
            self.heartbeat = _Repeat(["H"], v, t, math.inf) if v else None
            return StepResult(step, "ok", self.rel(t))
        if a == "send" and step.every:
            self.repeats.append(_Repeat(v, step.every, t, t + (step.duration or 0)))
            self._repeat_due(t)
            return StepResult(step, "ok", self.rel(t))
        try:
            self.d.act(step.requests)
        except EmuError as exc:
            return StepResult(step, "fail", self.rel(t), 0, f"refused by the board: {exc}")
        return StepResult(step, "ok", self.rel(t))

    def _expect(self, step: Step, t: float, first: int) -> StepResult:
        """Scan the stream from index ``first`` until the condition holds or the window closes."""
        cond = step.value
        stream = self.d.stream(cond.kind)
        pos = [first]
        found: list[tuple[int, dict[str, Any]]] = []

        def seen() -> bool:
            n = len(stream)
            for i in range(pos[0], n):
                if cond.match(stream[i]):
                    found.append((i, stream[i]))
                    return True
            pos[0] = n
            return False

        board0 = self.d.board_time_ms()
        met = self.wait(t + step.within, seen) or self._wait_board_time(step.within, board0, seen)
        elapsed = self.d.now_ms() - t
        if cond.kind == Stream.EVENT:
            self.event_mark = found[0][0] + 1 if met else pos[0]  # an event satisfies one expectation
        if step.action == "expect":
            if met:
                return StepResult(step, "pass", self.rel(t), elapsed, f"after {elapsed:.0f} ms")
            gone = "" if self.d.alive() else " (the board stopped: its stream ended)"
            return StepResult(
                step,
                "fail",
                self.rel(t),
                elapsed,
                f"not seen in {step.within:g} ms{gone}",
                self._context(cond.kind),
            )
        if met:
            return StepResult(
                step,
                "fail",
                self.rel(t),
                elapsed,
                f"seen after {elapsed:.0f} ms: {found[0][1]}",
                self._context(cond.kind),
            )
        if not self.d.alive():  # nothing was seen because the board stopped: no verdict to pass
            return StepResult(step, "fail", self.rel(t), elapsed, "the board stopped in the window: its stream ended")
        return StepResult(step, "pass", self.rel(t), elapsed, "not seen")

    def _wait_board_time(self, within: float, board0: float, cond: Callable[[], bool]) -> bool:
        """Keep a window open until the board's own output has shown ``within`` ms go by.

        The window is written in board time. A daemon starved of CPU (a loaded CI machine) runs
        late and then catches up, so a window that closed on the wall clock may not yet have
        happened on the board: an expectation must neither fail (``expect``) nor pass
        (``expect_not``) for the machine's sake. On a board keeping time this returns at once.
        A hard cap of twice the window plus 30 s of wall time still ends the wait, and a board
        that is gone (its daemon exited) ends it at once: no more of its time will be shown.
        """
        cap = time.monotonic() + 2 * within / 1000 + 30.0
        d = self.d
        while d.board_time_ms() - board0 < within and time.monotonic() < cap and d.alive():
            if self.wait(d.now_ms() + d.poll_ms, cond):
                return True
        return False

    def _context(self, kind: str) -> str:
        lines = ["last events (board ms since boot):", self.d.last_events(10)]
        if kind in (Stream.TELEMETRY, Stream.MOTOR):
            items = self.d.stream(kind)
            if len(items):
                lines.append(f"last {kind}: {items[len(items) - 1]}")
        return "\n".join(lines)


def _print_step(out: TextIO, res: StepResult) -> None:
    tag = {"ok": "ok  ", "pass": "PASS", "fail": "FAIL", "skipped": "skip"}[res.status]
    msg = f"  ({res.message})" if res.message else ""
    out.write(f"  [{res.t_ms / 1000:7.2f} s] {tag}  #{res.step.index} {res.step.describe()}{msg}\n")
    if res.detail:
        out.write("".join(f"      {line}\n" for line in res.detail.splitlines()))
    out.flush()


def run_scenario(
    sc: Scenario,
    driver: Driver,
    *,
    client_cmd: list[str] | None = None,
    client_cwd: str | None = None,
    out: TextIO | None = None,
) -> RunResult:
    """Run ``sc`` on an already started ``driver``; prints progress to ``out``; closes the driver."""
    out = out or sys.stdout
    if client_cmd is None and sc.client is not None:
        client_cmd = _expand(sc.client.command, sc)
        client_cwd = sc.client.cwd
    res = RunResult(sc, driver.mode, client_cmd=client_cmd, port=driver.port)
    run = _Run(sc, driver, client_cmd, out)
    wall0 = time.monotonic()
    out.write(
        f"scenario {sc.name} ({sc.path}): profile {sc.profile}, seed {sc.seed}, {driver.mode}"
        + (f", port {driver.port}" if driver.port else "")
        + "\n"
    )
    if client_cmd:
        out.write(f"  client: {' '.join(client_cmd)}\n")
    out.flush()
    done = 0
    try:
        if sc.heartbeat_ms:
            run.heartbeat = _Repeat(["H"], sc.heartbeat_ms, run.t0, math.inf)
        run.start_client(client_cwd, sc.client.env if sc.client else {})
        prev_end = run.t0
        _check_stop()
        for step in sc.steps:
            start = step.at if step.at is not None else prev_end + step.after
            r = run.run_step(step, start)
            res.steps.append(r)
            done += 1
            _print_step(out, r)
            prev_end = driver.now_ms()
            if r.status == "fail":
                raise _Abort(EXIT_FAILED, f"step #{step.index} failed: {step.describe()}: {r.message}")
        run.check_invariants()  # a last step's action can break one with no wait after it
        if run.client is not None:
            run.wait(math.inf, lambda: run.client is not None and run.client.poll() is not None)
            run.check_client()
    except _Abort as stop:
        res.exit_code, res.reason, res.invariant = stop.code, stop.reason, stop.invariant
        if stop.invariant and done < len(sc.steps):  # the step during which the board broke it
            r = StepResult(sc.steps[done], "fail", run.rel(), 0.0, stop.reason)
            res.steps.append(r)
            done += 1
            _print_step(out, r)
        if stop.code == EXIT_TIMEOUT and run.client is not None and run.client.poll() is None:
            res.reason += " (client still running: stopped)"
    finally:
        for step in sc.steps[done:]:
            res.steps.append(StepResult(step, "skipped", 0.0))
        res.client_output = run.stop_client()
        res.client_rc = run.client_rc if run.client_rc is not None else (run.client.poll() if run.client else None)
        res.end_ms = driver.now_ms()
        driver.close()
        res.duration_s = time.monotonic() - wall0
    _print_summary(out, res)
    return res


def _expand(cmd: list[str], sc: Scenario) -> list[str]:
    here = os.path.dirname(os.path.abspath(sc.path))
    return [c.replace("{python}", sys.executable).replace("{here}", here) for c in cmd]


def _print_summary(out: TextIO, res: RunResult) -> None:
    if res.client_cmd:
        lines = res.client_output.splitlines()
        status = "still running (stopped)" if res.client_rc is None else f"exit {res.client_rc}"
        out.write(
            f"  client: {status}; output ({len(lines)} lines"
            + (", last 40" if len(lines) > _CLIENT_TAIL else "")
            + "):\n"
        )
        for line in lines[-_CLIENT_TAIL:]:
            out.write(f"    client| {line}\n")
    n_exp = sum(1 for r in res.steps if r.step.action in ("expect", "expect_not"))
    n_pass = sum(1 for r in res.steps if r.status == "pass")
    verdict = "PASS" if res.passed else "FAIL"
    why = f": {res.reason}" if res.reason else ""
    out.write(
        f"{verdict} {res.scenario.name}: {n_pass}/{n_exp} expectations passed in {res.duration_s:.1f} s{why}"
        f" (exit {res.exit_code})\n"
    )
    out.flush()
