"""The README walkthrough, typed line by line at human pace into real terminals.

Three tmux windows play the README's three terminals: the board (the README's command line),
miniterm as the Jetson, and a shell for ``esp32emu ctl``. Every row of the README's walkthrough
table is typed literally (only ``/tmp/esp32`` and ``.venv/bin/`` are replaced by this test's
own link and interpreter), :data:`PACE_S` seconds apart, and what the board answers within
that time is checked against what the README says. A ``ctl`` line's pause starts when its
command has returned (a person reads the answer, then types on). A transcript of every line's answer is
printed (``pytest -s``) and written next to the test's tmp files.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError
from tests.tui.tmux import tmux_binary

pytestmark = [pytest.mark.tui, pytest.mark.e2e]

ROOT = Path(__file__).resolve().parents[2]
#: Seconds between typed lines: a person reading the answer and typing the next line.
PACE_S = float(os.environ.get("ESP32EMU_WALKTHROUGH_PACE", "2.0"))


def readme_walkthrough() -> tuple[str, str, list[tuple[int, str, str]]]:
    """The board command, the miniterm command and the table rows (number, terminal, typed)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- BEGIN walkthrough -->", 1)[1].split("<!-- END walkthrough -->", 1)[0]
    rows = []
    for line in block.splitlines():
        m = re.match(r"\| (\d+) \| (\d) \| (`[^`]+`|Ctrl-C) \|", line)
        if m:
            rows.append((int(m[1]), m[2], m[3].strip("`")))
    board = re.search(r"^\.venv/bin/esp32emu --pty .*$", text, re.M)
    miniterm = re.search(r"^\.venv/bin/python -m serial\.tools\.miniterm .*$", text, re.M)
    assert board and miniterm, "README lost the terminal 1 / terminal 2 commands"
    return board[0], miniterm[0], rows


def ev(name: str, **fields: Any) -> dict[str, Any]:
    return {"ev": name, **fields}


# What the README says each line does, as checks: events that must arrive before the next line
# is typed (in this order), a state predicate at the end of the pause, text in terminal 3.
EXPECT: dict[int, dict[str, Any]] = {
    1: {"events": [ev("jetson", link="active"), ev("jetson", link="lost")]},
    2: {"events": [ev("arming", src="jetson"), ev("armed", src="jetson")], "state": lambda s: s["st"] == "ARMED"},
    3: {"events": [ev("jetson", link="active"), ev("jetson", link="lost")], "state": lambda s: s["st"] == "ARMED"},
    4: {"events": [ev("err", why="unknown_cmd")]},
    5: {
        "events": [ev("estop", src="jetson"), ev("disarmed", why="estop")],
        "state": lambda s: s["es"] == 1 and abs(s["robot"]["pitch"]) > 45,
    },
    6: {"events": [ev("estop_cleared", src="jetson")], "state": lambda s: s["es"] == 0},
    7: {"events": [ev("arm_refused", src="jetson", why="tilt")]},
    8: {"state": lambda s: abs(s["robot"]["pitch"]) < 0.5 and abs(s["p"]) < 5 and s["robot"]["held"]},
    9: {"events": [ev("arming", src="jetson"), ev("armed", src="jetson")]},
    10: {"events": [ev("disarmed", why="cmd")]},
    11: {"state": lambda s: abs(s["robot"]["pitch"]) < 0.5 and abs(s["p"]) < 5},
    12: {"shell": '"robot": {'},
    13: {"events": [ev("rc", link="live")]},
    14: {"events": [ev("arming", src="rc"), ev("armed", src="rc")]},
    15: {"state": lambda s: s["st"] == "ARMED" and abs(s["robot"]["pitch"]) < 10},
    16: {"events": [ev("estop", src="rc_kill"), ev("disarmed", why="tilt")]},
    17: {"state": lambda s: abs(s["robot"]["pitch"]) < 0.5 and abs(s["p"]) < 5},
    18: {"events": [ev("arming", src="rc"), ev("armed", src="rc")]},
    19: {"events": [ev("rc", link="lost"), ev("disarmed", why="rc_failsafe")]},
    20: {"state": lambda s: abs(s["robot"]["pitch"]) < 0.5 and abs(s["p"]) < 5},
    21: {"events": [ev("estop", src="remote")], "state": lambda s: s["es"] == 1},
    22: {"events": [], "state": lambda s: s["es"] == 1 and not s["remote_estop"]},
    23: {"events": [ev("estop_cleared", src="jetson")]},
    24: {"shell": '{"fault": "imu_noise", "params": {"factor": 5.0}}'},
    25: {"shell": '{"fault": "imu_noise", "was_active": true}'},
    26: {"state": lambda s: abs(s["robot"]["pitch"] - 30) < 0.5},
    27: {"state": lambda s: abs(s["robot"]["pitch"]) > 45},
    28: {"state": lambda s: abs(s["robot"]["pitch"]) < 0.5},
    29: {"shell": '"name": "imu_nan"'},
    30: {"events": [ev("boot"), ev("ready")]},
    32: {"events": [ev("jetson", link="active"), ev("jetson", link="lost")], "shell": '"ev": "jetson"'},
}


def _matches(got: dict[str, Any], want: dict[str, Any]) -> bool:
    return all(got.get(k) == v for k, v in want.items())


class Terminals:
    """One private tmux server with a window per README terminal."""

    def __init__(self, env: dict[str, str], cwd: Path) -> None:
        self.bin = tmux_binary()
        self.server = f"esp32emu-walk-{os.getpid()}-{int(time.monotonic() * 1000) % 100000}"
        self.env = env
        shell = "env PS1='$ ' bash --noprofile --norc"
        self.run("new-session", "-d", "-x", "200", "-y", "50", "-s", "w", "-n", "t1", "-c", str(cwd), shell)
        for name in ("t2", "t3"):
            self.run("new-window", "-t", "w", "-n", name, "-c", str(cwd), shell)

    def run(self, *args: str) -> str:
        r = subprocess.run(
            [self.bin, "-L", self.server, *args], capture_output=True, text=True, env=self.env, timeout=20
        )
        if r.returncode != 0:
            raise AssertionError(f"tmux {' '.join(args)}: {r.stderr.strip()}")
        return r.stdout

    def type(self, window: str, text: str) -> None:
        if text == "Ctrl-C":
            self.run("send-keys", "-t", f"w:{window}", "C-c")
            return
        self.run("send-keys", "-t", f"w:{window}", "-l", text)
        self.run("send-keys", "-t", f"w:{window}", "Enter")

    def screen(self, window: str) -> str:
        """Everything the window showed, wrapped lines joined."""
        return self.run("capture-pane", "-p", "-J", "-S", "-5000", "-t", f"w:{window}")

    def kill(self) -> None:
        subprocess.run([self.bin, "-L", self.server, "kill-server"], capture_output=True, env=self.env, timeout=20)


class EventLog:
    """Events and control actions as the control socket streams them, with arrival times."""

    def __init__(self, path: str) -> None:
        self.client = ControlClient(path, timeout=None)  # type: ignore[arg-type]
        self.client.subscribe(["event", "control"])
        self.items: list[tuple[float, dict[str, Any]]] = []
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for msg in self.client.messages():
                if msg.get("type") == "event":
                    with self.lock:
                        self.items.append((time.monotonic(), msg["data"]))
        except (ControlError, OSError, ValueError):
            return

    def since(self, t0: float) -> list[dict[str, Any]]:
        with self.lock:
            return [d for t, d in self.items if t >= t0]

    def close(self) -> None:
        self.client.close()
        self.thread.join(timeout=5)


def _prompts(screen: str) -> int:
    return len(re.findall(r"(?m)(?:^|\^C)\$(?: |$)", screen))  # after Ctrl-C: "^C$ "


def _wait_prompt(term: Terminals, before: str, timeout: float = 30.0) -> float:
    """When terminal 3 shows a new shell prompt (the command returned)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _prompts(term.screen("t3")) > _prompts(before):
            return time.monotonic()
        time.sleep(0.05)
    raise AssertionError(f"terminal 3 never returned to its prompt:\n{term.screen('t3')[-1000:]}")


def _wait_path(path: Path, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not os.path.exists(path):
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} never appeared")
        time.sleep(0.05)


@pytest.mark.timeout(300)
def test_readme_walkthrough_typed_at_human_pace(tmp_path: Path) -> None:
    board_cmd, miniterm_cmd, rows = readme_walkthrough()
    assert [n for n, _, _ in rows] == list(range(1, len(rows) + 1))
    assert set(EXPECT) <= {n for n, _, _ in rows}
    link = tmp_path / "esp32"
    control = tmp_path / "c.sock"
    bindir = os.path.dirname(sys.executable) + "/"

    def local(line: str) -> str:
        return line.replace("/tmp/esp32", str(link)).replace(".venv/bin/", bindir)

    env = {k: v for k, v in os.environ.items() if k not in ("TMUX", "COLUMNS", "LINES")}
    env.update(TERM="xterm-256color", ESP32EMU_CONTROL=str(control), PATH=bindir + os.pathsep + env.get("PATH", ""))
    term = Terminals(env, ROOT)
    log: EventLog | None = None
    transcript: list[str] = []
    try:
        term.type("t1", local(board_cmd))
        _wait_path(control)
        _wait_path(link)
        log = EventLog(str(control))
        with ControlClient(str(control)) as c:  # a person waits for {"ev":"ready"} too
            deadline = time.monotonic() + 20
            while c.request("state")["state"]["cal"] != 1:
                assert time.monotonic() < deadline, "board never calibrated"
                time.sleep(0.1)
        term.type("t2", local(miniterm_cmd))
        time.sleep(PACE_S)
        failures: list[str] = []
        for number, where, typed in rows:
            window = f"t{where}"
            shell_before = term.screen("t3")
            t0 = time.monotonic()
            term.type(window, local(typed))
            answered = t0
            if where == "3" and not typed.startswith("esp32emu ctl watch"):
                # A person reads the answer once the command has returned, then types on: on a
                # loaded machine starting `esp32emu ctl` alone can take a second.
                answered = _wait_prompt(term, shell_before)
            time.sleep(max(0.0, answered + PACE_S - time.monotonic()))
            got = log.since(t0)
            shell_new = term.screen("t3")[len(shell_before.rstrip()) :] if where == "3" or number == 32 else ""
            want = EXPECT.get(number, {})
            state = None
            if number != len(rows):  # the last line stops the board
                with ControlClient(str(control)) as c:
                    state = c.request("state")["state"]
            answer = " ".join(json.dumps(e, separators=(",", ":")) for e in got) or "(no event)"
            if state is not None:
                truth = state["robot"]
                answer += f"  | st={state['st']} es={state['es']} kill={state['kill']} p={state['p']}"
                answer += f" true_pitch={truth['pitch']:.1f} held={truth['held']}"
            shown = [ln for ln in shell_new.strip().splitlines()[1:] if ln.strip() and ln.strip() != "$"]
            if where == "3" and shown:
                answer += "  | terminal 3: " + (shown[0][:100] + (" ..." if len(shown) > 1 else ""))
            transcript.append(f"{number:2d} [T{where}] {typed:40s} -> {answer}")
            # check it against the README
            events = want.get("events")
            if events is not None:
                it = iter(got)
                if not all(any(_matches(g, w) for g in it) for w in events):
                    failures.append(f"line {number} {typed!r}: wanted events {events}, got {got}")
                if not events and got:
                    failures.append(f"line {number} {typed!r}: wanted no event, got {got}")
            pred = want.get("state")
            if pred is not None and (state is None or not pred(state)):
                failures.append(f"line {number} {typed!r}: state check failed: {state}")
            if "shell" in want and want["shell"] not in shell_new:
                failures.append(f"line {number} {typed!r}: terminal 3 lacks {want['shell']!r}: {shell_new[-500:]}")
            if where == "3" and "esp32emu ctl:" in shell_new:
                failures.append(f"line {number} {typed!r}: ctl refused it: {shell_new[-300:]}")
        # miniterm showed the board's answers (the serial side, not just the control socket)
        serial_screen = term.screen("t2")
        for line in ('{"ev":"armed","src":"jetson"}', '{"ev":"arm_refused","src":"jetson","why":"tilt"}',
                     '{"ev":"disarmed","why":"rc_failsafe"}', '{"ev":"err","why":"unknown_cmd"}'):  # fmt: skip
            if line not in serial_screen:
                failures.append(f"miniterm never showed {line}")
        # the last line, ctl shutdown, stopped the board: its terminal is back at the prompt
        deadline = time.monotonic() + 10
        while os.path.exists(control) and time.monotonic() < deadline:
            time.sleep(0.1)
        if os.path.exists(control):
            failures.append("ctl shutdown left the control socket behind")
        report = "\n".join(transcript)
        (tmp_path / "walkthrough.txt").write_text(report + "\n\n--- terminal 2 (miniterm) ---\n" + serial_screen)
        out = os.environ.get("ESP32EMU_WALKTHROUGH_LOG")
        if out:
            Path(out).write_text(report + "\n\n--- terminal 2 (miniterm) ---\n" + serial_screen)
        print("\n" + report)
        assert not failures, "\n".join(failures) + "\n\n" + report
    finally:
        if log is not None:
            log.close()
        term.kill()
