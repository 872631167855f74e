"""The scenario file: TOML parsed into validated steps, errors naming the line and the key.

See ``docs/scenarios.md`` for the format. Validation is complete before anything starts, so a
typo in step 12 is reported at once rather than after a minute of running; every error says
``FILE:LINE:`` and the offending key, because ``tomllib`` itself keeps no positions for
valid TOML and a bare "unknown key" in a 200-line file is no help.
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from esp32emu._toml import tomllib
from esp32emu.control import actions as catalogue
from esp32emu.control.actions import Request
from esp32emu.errors import EmuError
from esp32emu.profile_files import DEFAULT_PROFILE
from esp32emu.scenario.conditions import Condition, parse_condition
from esp32emu.tomlfile import TomlFileError, decode_text, parse_text

if TYPE_CHECKING:
    from esp32emu.scenario.schedule import ScheduledFault

__all__ = ["ACTIONS", "Client", "Scenario", "ScenarioError", "Step", "load_scenario", "parse_scenario", "step_actions"]

_RUNNER_ACTIONS = ("wait", "heartbeat", "expect", "expect_not")
_TIMING_KEYS = {"at", "after", "name", "params", "within", "every", "for"}


def step_actions() -> tuple[str, ...]:
    """What a step can do: a control verb of the action catalogue, or one of the runner's own."""
    return (*catalogue.scenario_verbs(), *_RUNNER_ACTIONS)


#: Step actions; a step has exactly one.
ACTIONS = step_actions()
_SCENARIO_KEYS = {"name", "description", "profile", "seed", "timeout_s", "heartbeat_ms"}
_CLIENT_KEYS = {"command", "cwd", "env", "expect_exit"}
_TOP_KEYS = {"scenario", "client", "step"}


class ScenarioError(EmuError):
    """The scenario file is invalid. ``str()`` is ``FILE:LINE: what (key ...)``."""

    def __init__(self, message: str, *, path: str = "", line: int | None = None, key: str = "") -> None:
        where = f"{path}:{line}: " if line else (f"{path}: " if path else "")
        super().__init__(where + message)
        self.path, self.line, self.key = path, line, key


@dataclass(frozen=True)
class Step:
    """One timed step.

    Attributes:
        index: 1-based position in the file.
        line: line of the step's ``[[step]]`` header.
        at: absolute start, board ms since the daemon started; or None.
        after: start relative to the end of the previous step, ms (used when ``at`` is None).
        action: one of ``ACTIONS``.
        value: the action's value (a line list, a fault name, a condition, ms...).
        params: fault parameters.
        within: window of ``expect``/``expect_not`` in ms.
        every / duration: a repeated ``send`` (every ``every`` ms for ``duration`` ms).
        name: label for the report.
        requests: the control requests a board action makes (checked by the action catalogue).
    """

    index: int
    line: int
    action: str
    value: Any
    at: float | None = None
    after: float = 0.0
    params: dict[str, Any] = field(default_factory=dict)
    within: float = 1000.0
    every: float | None = None
    duration: float | None = None
    name: str = ""
    requests: tuple[Request, ...] = ()

    def describe(self) -> str:
        """``send 'A'``, ``expect event armed src=jetson within 1000 ms`` ..."""
        if self.name:
            return self.name
        a, v = self.action, self.value
        if a == "send":
            lines = ", ".join(repr(x) for x in v)
            rep = f" every {self.every:g} ms for {self.duration:g} ms" if self.every else ""
            return f"send {lines}{rep}"
        if a == "fault":
            ps = " ".join(f"{k}={p}" for k, p in self.params.items())
            return f"fault {v} {ps}".rstrip()
        if a in ("expect", "expect_not"):
            verb = "expect" if a == "expect" else "expect no"
            return f"{verb} {v.describe()} within {self.within:g} ms"
        if a == "rc":
            return "rc " + " ".join(f"{k}={x}" for k, x in v.items())
        if a in ("release", "stand"):
            return a
        if a == "wait":
            return f"wait {v:g} ms"
        if a == "heartbeat":
            return f"heartbeat every {v:g} ms" if v else "heartbeat off"
        return f"{a} {v}"


@dataclass(frozen=True)
class Client:
    """The optional client command from the file's ``[client]`` table."""

    command: list[str]
    cwd: str | None = None
    env: dict[str, str] = field(default_factory=dict)
    expect_exit: int = 0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    ``overrides`` (numeric profile keys, ``--matrix safety.arm_tilt_deg=...``) and ``schedule``
    (faults laid over the steps, ``--inject``) come from the command line, never from the file.
    """

    path: str
    name: str
    description: str
    profile: str
    seed: int
    timeout_s: float
    heartbeat_ms: float
    steps: tuple[Step, ...]
    client: Client | None
    overrides: tuple[tuple[str, float], ...] = ()
    schedule: tuple[ScheduledFault, ...] = ()


# ---------------------------------------------------------------------- line lookup
_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")


class _Lines:
    """Where tables and keys are in the raw text (tomllib keeps no positions)."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.headers: list[tuple[int, str]] = []  # (1-based line, table name)
        # table name -> index into headers of each occurrence: a lookup per step must not scan
        # the whole file, or 20 000 steps take minutes to load
        self._by_name: dict[str, list[int]] = {}
        for n, raw in enumerate(self.lines, 1):
            m = _HEADER.match(raw)
            if m and not raw.lstrip().startswith("#"):
                name = m.group(1).strip().strip("\"'")
                self._by_name.setdefault(name, []).append(len(self.headers))
                self.headers.append((n, name))

    def table(self, name: str, occurrence: int = 0) -> tuple[int, int]:
        """(header line, last line) of the ``occurrence``-th table called ``name``; (0, 0) if absent."""
        found = self._by_name.get(name, [])
        if occurrence >= len(found):
            return 0, 0
        i = found[occurrence]
        n = self.headers[i][0]
        end = self.headers[i + 1][0] - 1 if i + 1 < len(self.headers) else len(self.lines)
        return n, end

    def key(self, key: str, span: tuple[int, int]) -> int | None:
        """Line of ``key = ...`` inside a table span (or the top level when span is (0, 0))."""
        start, end = span
        if start == 0:
            end = self.headers[0][0] - 1 if self.headers else len(self.lines)
        pat = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*(\.|=)")
        for n in range(start + 1 if start else 1, end + 1):
            if pat.match(self.lines[n - 1]):
                return n
        return start or None


def _num(value: Any, what: str, *, lo: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what}: expected a number, got {value!r}")
    if not math.isfinite(value):  # TOML has nan and inf; no step can wait for them
        raise ValueError(f"{what}: expected a finite number, got {value!r}")
    if value < lo:
        raise ValueError(f"{what}: must be ≥ {lo:g}, got {value!r}")
    return float(value)


def _string(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what}: expected a non-empty string, got {value!r}")
    return value


# ---------------------------------------------------------------------- parsing
def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (raises ScenarioError naming line and key)."""
    p = Path(path)
    try:
        text = decode_text(p.read_bytes())
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario: {exc.strerror or exc}", path=str(path)) from None
    except TomlFileError as exc:
        raise ScenarioError(str(exc), path=str(path), line=exc.line) from None
    return parse_scenario(text, path=str(path))


def parse_scenario(text: str, *, path: str = "<scenario>") -> Scenario:
    """Validate scenario TOML text; ``path`` is used in messages and for relative ``cwd``."""
    try:
        doc = parse_text(text)
    except TomlFileError as exc:
        raise ScenarioError(str(exc), path=path, line=exc.line, key=exc.key) from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        raise ScenarioError(f"not valid TOML: {exc}", path=path, line=int(m.group(1)) if m else None) from None
    where = _Lines(text)

    def fail(msg: str, key: str, span: tuple[int, int]) -> ScenarioError:
        return ScenarioError(msg, path=path, line=where.key(key, span) if key else (span[0] or None), key=key)

    for key in doc:
        if key not in _TOP_KEYS:
            raise fail(f"unknown top-level key {key!r} (allowed: [scenario], [client], [[step]])", key, (0, 0))
    head = doc.get("scenario", {})
    span = where.table("scenario")
    if not isinstance(head, dict):
        raise fail("'scenario' must be a table", "scenario", (0, 0))
    for key in head:
        if key not in _SCENARIO_KEYS:
            raise fail(f"[scenario] unknown key {key!r} (allowed: {', '.join(sorted(_SCENARIO_KEYS))})", key, span)
    try:
        name = str(head.get("name", Path(path).stem))
        profile = _string(head.get("profile", DEFAULT_PROFILE), "profile")
        seed = head.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed: expected an integer, got {seed!r}")
        timeout_s = _num(head.get("timeout_s", 60), "timeout_s", lo=0.001)
        heartbeat_ms = _num(head.get("heartbeat_ms", 0), "heartbeat_ms")
    except ValueError as exc:
        key = str(exc).split(":", 1)[0]
        raise fail(f"[scenario] {exc}", key, span) from None
    _check_profile(profile, lambda msg: fail(f"[scenario] profile: {msg}", "profile", span))

    client = _parse_client(doc.get("client"), where, fail, path)
    raw_steps = doc.get("step", [])
    if not isinstance(raw_steps, list):
        raise fail("'step' must be an array of tables: write each step as [[step]]", "step", (0, 0))
    steps = tuple(_parse_step(i, raw, where.table("step", i - 1), fail) for i, raw in enumerate(raw_steps, 1))
    if not steps and client is None:
        raise ScenarioError("scenario has no [[step]] and no [client]: nothing to run", path=path)
    return Scenario(path, name, str(head.get("description", "")), profile, seed, timeout_s, heartbeat_ms, steps, client)


def _check_profile(profile: str, fail: Any) -> None:
    from esp32emu.errors import ProfileError
    from esp32emu.profile import load_profile

    try:
        load_profile(profile)
    except ProfileError as exc:
        msg = str(exc)  # "profile 'x' not found": the caller already says "profile: "
        raise fail(msg.removeprefix("profile ") if msg.startswith("profile '") else msg) from None


def _parse_client(raw: Any, where: _Lines, fail: Any, path: str) -> Client | None:
    if raw is None:
        return None
    span = where.table("client")
    if not isinstance(raw, dict):
        raise fail("'client' must be a table", "client", (0, 0))
    for key in raw:
        if key not in _CLIENT_KEYS:
            raise fail(f"[client] unknown key {key!r} (allowed: {', '.join(sorted(_CLIENT_KEYS))})", key, span)
    cmd = raw.get("command")
    if isinstance(cmd, str):
        cmd = shlex.split(cmd)
    if not isinstance(cmd, list) or not cmd or not all(isinstance(c, str) for c in cmd):
        raise fail("[client] command: expected a string or a non-empty list of strings", "command", span)
    env = raw.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(v, (str, int, float)) for v in env.values()):
        raise fail("[client] env: expected a table of strings", "env", span)
    expect_exit = raw.get("expect_exit", 0)
    if isinstance(expect_exit, bool) or not isinstance(expect_exit, int):
        raise fail(f"[client] expect_exit: expected an integer, got {expect_exit!r}", "expect_exit", span)
    cwd = raw.get("cwd")
    if cwd is not None and not isinstance(cwd, str):
        raise fail("[client] cwd: expected a path string", "cwd", span)
    base = Path(path).resolve().parent
    cwd_path = str(base / cwd) if cwd else str(base)
    return Client(list(cmd), cwd_path, {k: str(v) for k, v in env.items()}, expect_exit)


def _parse_step(index: int, raw: Any, span: tuple[int, int], fail: Any) -> Step:
    label = f"[[step]] #{index}"
    if not isinstance(raw, dict):
        raise fail(f"{label}: a step is a table", "", span)
    known = step_actions()
    for key in raw:
        if key not in _TIMING_KEYS and key not in known:
            raise fail(f"{label}: unknown key {key!r} (actions: {', '.join(known)}; timing: at, after)", key, span)
    actions = [k for k in known if k in raw]
    if len(actions) != 1:
        what = "no action" if not actions else f"several actions ({', '.join(actions)})"
        raise fail(
            f"{label}: {what}; a step has exactly one of {', '.join(known)}",
            actions[-1] if actions else "",
            span,
        )
    action = actions[0]
    if "at" in raw and "after" in raw:
        raise fail(
            f"{label}: give 'at' (absolute ms) or 'after' (ms after the previous step), not both",
            "after",
            span,
        )

    def bad(key: str, msg: str) -> ScenarioError:
        err: ScenarioError = fail(f"{label}: {key}: {msg}", key, span)
        return err

    try:
        at = _num(raw["at"], "at") if "at" in raw else None
        after = _num(raw.get("after", 0), "after")
        within = _num(raw.get("within", 1000), "within", lo=1)
    except ValueError as exc:
        key = str(exc).split(":", 1)[0]
        raise bad(key, str(exc).split(": ", 1)[1]) from None
    for key, allowed in (("params", ("fault",)), ("within", ("expect", "expect_not")), ("every", ("send",))):
        if key in raw and action not in allowed:
            raise bad(key, f"only applies to {' / '.join(allowed)}")
    if "for" in raw and "every" not in raw:
        raise bad("for", "only applies to a repeated send (with 'every')")
    try:
        value, params, every, duration, requests = _action_value(action, raw[action], raw)
    except ValueError as exc:
        key, msg = _step_key(action, str(exc))
        raise bad(key, msg) from None
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise bad("name", "expected a string")
    return Step(index, span[0], action, value, at, after, params, within, every, duration, name, requests)


def _step_key(action: str, msg: str) -> tuple[str, str]:
    """The key a step's value error is about, and the message without that key in front.

    ``bad()`` writes ``<key>: <msg>``; the helpers that raise also start with the name of what
    they checked (``wait: must be ≥ 0``, ``every: ...``, the catalogue's ``hold deg=91: ...``).
    Left there, the message names its key twice (``wait: wait: must be ≥ 0``).
    """
    for k in ("params", "every", "for"):
        if msg.startswith(k + ": "):
            return k, msg[len(k) + 2 :]
    if msg.startswith(action + ": "):
        return action, msg[len(action) + 2 :]
    if re.match(rf"{re.escape(action)} \w+=", msg):  # "hold deg=91: ..." -> "deg=91: ..."
        return action, msg[len(action) + 1 :]
    return action, msg


def _action_value(
    action: str, value: Any, raw: dict[str, Any]
) -> tuple[Any, dict[str, Any], Any, Any, tuple[Request, ...]]:
    """The step's value, fault params, repeat timing and the control requests it makes."""
    params: dict[str, Any] = {}
    every = duration = None
    spec = catalogue.ACTIONS.get(action)
    if spec is None or not spec.scenario:  # the runner's own: wait, heartbeat, expect, expect_not
        if action in ("wait", "heartbeat"):
            return _num(value, action), params, every, duration, ()
        cond: Condition = parse_condition(value)
        return cond, params, every, duration, ()
    fields = spec.step_requests(value, raw)
    requests = tuple((action, f) for f in fields)
    if action == "send":
        if "every" in raw:
            every = _num(raw["every"], "every", lo=1)
            if "for" not in raw:
                raise ValueError("every: a repeated send needs 'for' (ms)")
            duration = _num(raw["for"], "for")
        return [f["line"] for f in fields], params, every, duration, requests
    if action == "fault":
        return fields[0]["name"], fields[0]["params"], every, duration, requests
    if not spec.args:
        return True, params, every, duration, requests
    if len(spec.args) == 1:
        return fields[0][spec.args[0].name], params, every, duration, requests
    return value, params, every, duration, requests
