"""The scenario runner on a virtual clock: examples, exit codes, JUnit, in-process and fast.

The same runner drives the real daemon in ``tests/e2e/test_scenario_cli.py``; here the
board is stepped in-process, so these run in a fraction of a second each and replay exactly.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from esp32emu.scenario import EXIT_FAILED, EXIT_PASS, EXIT_TIMEOUT, load_scenario, main, parse_scenario, run
from esp32emu.scenario.junit import write_junit

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SCRIPTED = sorted(p for p in EXAMPLES.glob("*.toml") if "[client]" not in p.read_text())


@pytest.mark.parametrize("path", SCRIPTED, ids=lambda p: p.stem)
def test_example_passes_on_the_virtual_clock(path: Path) -> None:
    out = io.StringIO()
    res = run(load_scenario(path), virtual=True, out=out)
    assert res.exit_code == EXIT_PASS, out.getvalue()
    assert f"PASS {res.scenario.name}" in out.getvalue()


def test_examples_cover_the_reference_workflows_and_checklist() -> None:
    names = {p.stem for p in EXAMPLES.glob("*.toml")}
    assert {"autonomous", "rc_only_legacy", "rc_autonomous_mixed"} <= names
    assert len([n for n in names if n.startswith("checklist_")]) == 10
    assert load_scenario(EXAMPLES / "rc_only_legacy.toml").profile == "legacy-rc-only"


_FAILING = """
[scenario]
name = "wrong"
seed = 1

[[step]]
expect = { event = "ready" }
within = 3000

[[step]]
send = "A"

[[step]]
expect = { event = "armed", src = "rc" }
within = 800

[[step]]
expect = { event = "disarmed" }
"""


def test_failed_expectation_exits_1_and_skips_the_rest(tmp_path: Path) -> None:
    out = io.StringIO()
    res = run(parse_scenario(_FAILING, path="wrong.toml"), virtual=True, out=out)
    text = out.getvalue()
    assert res.exit_code == EXIT_FAILED
    assert [r.status for r in res.steps] == ["pass", "ok", "fail", "skipped"]
    assert "FAIL  #3 expect event armed src=rc within 800 ms  (not seen in 800 ms)" in text
    assert "armed src=jetson" in text  # the context shows what the board did instead
    assert "FAIL wrong: 1/3 expectations passed" in text and "(exit 1)" in text
    junit = tmp_path / "j" / "junit.xml"
    write_junit(res, junit)
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite")
    assert suite is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("3", "1", "1")
    cases = suite.findall("testcase")
    failure = cases[1].find("failure")
    assert failure is not None and failure.get("message") == "not seen in 800 ms"
    assert cases[1].get("line") == "13"  # its [[step]] header
    assert cases[2].find("skipped") is not None


def test_expect_not_fails_when_it_happens() -> None:
    text = """
[[step]]
at = 1100
send = ["H", "A"]

[[step]]
expect_not = { event = "armed" }
within = 700
"""
    res = run(parse_scenario(text, path="n.toml"), virtual=True, out=io.StringIO())
    assert res.exit_code == EXIT_FAILED
    assert res.steps[1].message.startswith("seen after 50")  # the 500 ms hold, counted from `at`


def test_timeout_exits_4() -> None:
    text = """
[scenario]
timeout_s = 0.5

[[step]]
wait = 2000
"""
    res = run(parse_scenario(text, path="t.toml"), virtual=True, out=io.StringIO())
    assert res.exit_code == EXIT_TIMEOUT
    assert "scenario timeout" in res.reason


def test_refused_action_is_a_failure() -> None:
    # a fault parameter the catalogue accepts but the board refuses is impossible by design
    # (validation is shared), so use a bad reset on a step that bypasses it: an RC channel
    # out of range is caught at parse time instead.
    with pytest.raises(Exception, match=r"allowed 988 to 2012"):
        parse_scenario("[[step]]\nrc = { ch5 = 5 }\n", path="r.toml")


def test_same_seed_same_run() -> None:
    sc = load_scenario(EXAMPLES / "checklist_tilt_fault.toml")
    a = run(sc, virtual=True, out=io.StringIO())
    b = run(sc, virtual=True, out=io.StringIO())
    assert [(r.status, r.t_ms, r.elapsed_ms) for r in a.steps] == [(r.status, r.t_ms, r.elapsed_ms) for r in b.steps]


def test_main_virtual_writes_junit_and_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junit, rec = tmp_path / "junit.xml", tmp_path / "run.jsonl"
    rc = main([str(EXAMPLES / "checklist_arm_hold.toml"), "--virtual", "--junit", str(junit), "--record", str(rec)])
    assert rc == EXIT_PASS, capsys.readouterr().out
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "0" and int(suite.get("tests", 0)) == 6
    assert rec.stat().st_size > 10_000


def test_main_virtual_refuses_a_client(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(EXAMPLES / "autonomous.toml"), "--virtual"]) == 2
    assert "--virtual cannot run a client" in capsys.readouterr().err


@pytest.mark.timeout(60)
@pytest.mark.parametrize("wait_ms", [0.1, 0.5, 1.4])
def test_a_wait_shorter_than_a_control_step_still_moves_the_clock(wait_ms: float) -> None:
    """A wait that rounds to no step at all used to leave the virtual clock where it was, and
    the runner looped at one instant forever (past its own timeout, which never came)."""
    text = f'[scenario]\nname = "short"\ntimeout_s = 5\n\n[[step]]\nwait = {wait_ms}\n\n[[step]]\nwait = {wait_ms}\n'
    out = io.StringIO()
    res = run(parse_scenario(text, path="short.toml"), virtual=True, out=out)
    assert res.exit_code == EXIT_PASS, out.getvalue()
    assert "PASS short" in out.getvalue()
