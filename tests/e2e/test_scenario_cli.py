"""``esp32emu scenario`` as CI runs it: a real daemon on a pty, real time, every exit code.

Each test runs the command in a subprocess and checks its exit status, its report and, where
it matters, the JUnit file and what the client command saw. Every example scenario of
``examples/`` runs here too, in real time (the unit tests run them on the virtual clock).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _scenario(*args: str, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ESP32EMU_")}
    return subprocess.run(
        [sys.executable, "-m", "esp32emu", "scenario", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        stdin=subprocess.DEVNULL,
    )


def _write(tmp_path: Path, body: str, name: str = "s.toml") -> Path:
    f = tmp_path / name
    f.write_text(textwrap.dedent(body))
    return f


_PASSING = """
    [scenario]
    name = "ok"
    seed = 1
    heartbeat_ms = 200

    [[step]]
    expect = { event = "ready" }
    within = 5000

    [[step]]
    send = "A"

    [[step]]
    expect = { event = "armed", src = "jetson" }
    within = 2000
"""


@pytest.mark.smoke
def test_exit_0_pass_with_junit(tmp_path: Path) -> None:
    junit = tmp_path / "out" / "junit.xml"
    res = _scenario(str(_write(tmp_path, _PASSING)), "--pty", "--junit", str(junit))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "realtime, port /dev/pts/" in res.stdout
    assert "PASS ok: 2/2 expectations passed" in res.stdout
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite")
    assert suite is not None
    assert (suite.get("name"), suite.get("tests"), suite.get("failures"), suite.get("errors")) == (
        "ok",
        "2",
        "0",
        "0",
    )
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["mode"] == "realtime" and props["seed"] == "1"


def test_exit_1_failed_expectation_junit_has_the_failure(tmp_path: Path) -> None:
    f = _write(tmp_path, _PASSING.replace('src = "jetson"', 'src = "rc"'))
    junit = tmp_path / "junit.xml"
    res = _scenario(str(f), "--junit", str(junit))
    assert res.returncode == 1, res.stdout + res.stderr
    assert "FAIL  #3 expect event armed src=rc within 2000 ms  (not seen in 2000 ms)" in res.stdout
    assert "armed src=jetson" in res.stdout  # what happened instead
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1"
    failure = next(iter(suite.iter("failure")))
    assert failure.get("message") == "not seen in 2000 ms"
    assert "last events" in (failure.text or "")


def test_exit_2_bad_file_names_line_and_key(tmp_path: Path) -> None:
    f = _write(tmp_path, '[[step]]\nsend = "A"\n\n[[step]]\nat = 100\nfualt = "rc_loss"\n')
    res = _scenario(str(f))
    assert res.returncode == 2
    assert f"{f}:6: [[step]] #2: unknown key 'fualt'" in res.stderr
    assert res.stdout == ""  # nothing was started


def test_exit_3_client_fails_and_its_output_is_shown(tmp_path: Path) -> None:
    f = _write(tmp_path, _PASSING)
    code = "import os, sys; print('port is', os.environ['ESP32EMU_PORT']); sys.exit(5)"
    res = _scenario(str(f), "--", sys.executable, "-c", code)
    assert res.returncode == 3, res.stdout + res.stderr
    assert "client exited with status 5 (expected 0)" in res.stdout
    assert "client| port is /dev/pts/" in res.stdout


def test_exit_3_client_command_missing(tmp_path: Path) -> None:
    res = _scenario(str(_write(tmp_path, _PASSING)), "--", "/nonexistent/jetson-node")
    assert res.returncode == 3
    assert "client command could not start" in res.stdout


def test_exit_4_timeout_stops_a_hanging_client(tmp_path: Path) -> None:
    f = _write(tmp_path, '[scenario]\ntimeout_s = 3\n\n[[step]]\nexpect = { event = "ready" }\nwithin = 2500\n')
    marker = tmp_path / "client.pid"
    code = f"import os, time; open({str(marker)!r}, 'w').write(str(os.getpid())); time.sleep(120)"
    junit = tmp_path / "junit.xml"
    res = _scenario(str(f), "--junit", str(junit), "--", sys.executable, "-c", code)
    assert res.returncode == 4, res.stdout + res.stderr
    assert "scenario timeout: 3 s passed (client still running: stopped)" in res.stdout
    pid = int(marker.read_text())
    assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text().split()[2]
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("errors") == "1"


@pytest.mark.smoke
def test_client_talks_to_the_board_over_the_link(tmp_path: Path) -> None:
    link = tmp_path / "esp32"
    client = tmp_path / "client.py"
    client.write_text(
        textwrap.dedent(
            """
            import json, os, sys, time, serial
            port = os.environ["ESP32EMU_PORT"]
            assert os.path.islink(port), port
            with serial.Serial(port, 115200, timeout=0.2) as ser:
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline:
                    line = ser.readline()
                    if line.startswith(b"{") and json.loads(line).get("cal") == 1:
                        break
                ser.write(b"H\\nA\\n")
                while time.monotonic() < deadline:
                    if b'"armed"' in ser.readline():
                        print("client saw armed")
                        sys.exit(0)
            sys.exit(1)
            """
        )
    )
    f = _write(tmp_path, '[[step]]\nexpect = { event = "armed", src = "jetson" }\nwithin = 20000\n')
    res = _scenario(str(f), "--link", str(link), "--", sys.executable, str(client))
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"port {link}" in res.stdout
    assert "client| client saw armed" in res.stdout
    assert not link.exists()  # the daemon removed its link at exit


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.stem)
def test_example_scenario_passes_in_real_time(path: Path, tmp_path: Path) -> None:
    junit = tmp_path / "junit.xml"
    res = _scenario(str(path), "--junit", str(junit))
    assert res.returncode == 0, res.stdout + res.stderr
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "0" and suite.get("errors") == "0"


# ---------------------------------------------------------------------- every way a run ends cleans up
def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if stat.rsplit(")", 1)[-1].split()[1] == str(pid):
                kids.append(int(entry))
    return kids


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] == "Z"
    except OSError:
        return True


_LONG = """
    [scenario]
    name = "long"
    timeout_s = {timeout}

    [[step]]
    expect = {{ event = "ready" }}
    within = 20000

    [[step]]
    {last}
"""


@pytest.mark.parametrize(
    ("how", "last", "timeout", "want"),
    [
        ("SIGTERM", "wait = 60000", 120, 128 + 15),
        ("SIGHUP", "wait = 60000", 120, 128 + 1),
        ("timeout", "wait = 60000", 4, 4),
        ("failure", 'expect = { event = "armed" }\n    within = 300', 120, 1),
    ],
)
def test_every_end_of_a_run_stops_its_board_and_removes_its_temp_dir(
    tmp_path: Path, how: str, last: str, timeout: int, want: int
) -> None:
    """SIGTERM/SIGHUP to the runner, its timeout_s, a failed step: the daemon is gone after, and so
    is the temp dir it ran in (the runner's TMPDIR is a fresh directory that must end up empty)."""
    import signal
    import tempfile
    import time

    f = _write(tmp_path, _LONG.format(timeout=timeout, last=last))
    junit = tmp_path / "junit.xml"
    scratch = tempfile.mkdtemp(prefix="i-", dir="/tmp")  # short: unix socket paths are limited
    env = {k: v for k, v in os.environ.items() if not k.startswith("ESP32EMU_")}
    env["TMPDIR"] = scratch
    proc = subprocess.Popen(
        [sys.executable, "-m", "esp32emu", "scenario", str(f), "--junit", str(junit)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # printed once the board is up
        assert first.startswith("scenario long"), first + proc.stderr.read()
        daemons = _children(proc.pid)
        assert daemons and os.listdir(scratch), "the board and its temp dir should exist while it runs"
        if how.startswith("SIG"):
            deadline = time.monotonic() + 60  # until the board is calibrated: mid-run, not at start
            while "PASS  #1" not in proc.stdout.readline():
                assert time.monotonic() < deadline
            proc.send_signal(getattr(signal, how))
        rest, err = proc.communicate(timeout=120)
        assert proc.returncode == want, first + rest + err
        assert all(_gone(pid) for pid in daemons), f"board {daemons} still running after {how}"
        assert os.listdir(scratch) == [], f"left in the temp dir after {how}: {os.listdir(scratch)}"
        root = ET.parse(junit).getroot()
        if how.startswith("SIG"):
            assert f"stopped by {how}" in rest
            error = root.find("testsuite/testcase/error")
            assert error is not None and error.get("message") == f"stopped by {how}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _children(proc.pid):
            os.kill(pid, signal.SIGKILL)
        for name in os.listdir(scratch):
            subprocess.run(["rm", "-rf", os.path.join(scratch, name)], check=False)
        os.rmdir(scratch)


def test_two_files_in_real_time_make_one_junit_file(tmp_path: Path) -> None:
    a = _write(tmp_path, _PASSING, "a.toml")
    b = _write(tmp_path, _PASSING.replace('name = "ok"', 'name = "ok2"'), "b.toml")
    junit = tmp_path / "junit.xml"
    res = _scenario(str(a), str(b), "--junit", str(junit))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "suite: 2/2 runs passed (exit 0)" in res.stdout
    names = [s.get("name") for s in ET.parse(junit).getroot().findall("testsuite")]
    assert names == ["ok", "ok2"]
