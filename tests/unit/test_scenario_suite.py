"""``esp32emu scenario a.toml b.toml 'dir/*.toml' --matrix ...``: one suite, one JUnit file.

These run on the virtual clock in-process (``--virtual``), so a suite of several runs takes a
fraction of a second; the real-time suite and its signal handling are in
``tests/e2e/test_scenario_cli.py``.
"""

from __future__ import annotations

import json
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from esp32emu.scenario import EXIT_BAD_FILE, EXIT_FAILED, EXIT_PASS, main
from esp32emu.scenario.suite import parse_matrix

_PASS = """
    [scenario]
    name = "{name}"
    [[step]]
    expect = {{ event = "ready" }}
    within = 3000
"""
_FAIL = """
    [scenario]
    name = "{name}"
    [[step]]
    expect = {{ event = "armed" }}
    within = 200
"""


def _file(tmp_path: Path, name: str, body: str) -> Path:
    f = tmp_path / f"{name}.toml"
    f.write_text(textwrap.dedent(body.format(name=name)))
    return f


def _suites(junit: Path) -> list[ET.Element]:
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites"
    return root.findall("testsuite")


def test_several_files_run_as_one_suite_and_keep_going_after_a_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b, c = _file(tmp_path, "a", _PASS), _file(tmp_path, "b", _FAIL), _file(tmp_path, "c", _PASS)
    junit = tmp_path / "out" / "junit.xml"
    rc = main([str(a), str(b), str(c), "--virtual", "--junit", str(junit)])
    out = capsys.readouterr().out
    assert rc == EXIT_FAILED, out
    assert "PASS c:" in out  # c still ran after b failed
    assert "suite: 2/3 runs passed (exit 1)" in out
    suites = _suites(junit)
    assert [s.get("name") for s in suites] == ["a", "b", "c"]
    assert [s.get("failures") for s in suites] == ["0", "1", "0"]
    assert ET.parse(junit).getroot().get("failures") == "1"


def test_fail_fast_stops_at_the_first_failed_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b, c = _file(tmp_path, "a", _PASS), _file(tmp_path, "b", _FAIL), _file(tmp_path, "c", _PASS)
    junit = tmp_path / "junit.xml"
    rc = main([str(a), str(b), str(c), "--virtual", "--fail-fast", "--junit", str(junit)])
    out = capsys.readouterr().out
    assert rc == EXIT_FAILED
    assert "PASS c:" not in out and "suite: 1/3 runs passed, 1 not run" in out
    last = _suites(junit)[-1]
    assert last.get("name") == "c" and last.get("skipped") == "1"
    skipped = last.find("testcase/skipped")
    assert skipped is not None and "--fail-fast" in skipped.get("message", "")


def test_a_glob_expands_sorted_and_a_glob_matching_nothing_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("z2", "z1", "z3"):
        _file(tmp_path, name, _PASS)
    junit = tmp_path / "junit.xml"
    assert main([str(tmp_path / "z*.toml"), "--virtual", "--junit", str(junit)]) == EXIT_PASS
    assert [s.get("name") for s in _suites(junit)] == ["z1", "z2", "z3"]
    assert main([str(tmp_path / "nothing*.toml"), "--virtual"]) == EXIT_BAD_FILE
    assert "no scenario file matches" in capsys.readouterr().err


def test_matrix_runs_every_combination(tmp_path: Path) -> None:
    a = _file(tmp_path, "a", _PASS)
    junit, rec = tmp_path / "junit.xml", tmp_path / "rec.jsonl"
    argv = [str(a), "--virtual", "--junit", str(junit), "--record", str(rec)]
    assert main([*argv, "--matrix", "seed=1,2,3", "profile=esp32s3-balance,legacy-rc-only"]) == EXIT_PASS
    suites = _suites(junit)
    assert len(suites) == 6
    assert suites[0].get("name") == "a[seed=1,profile=esp32s3-balance]"
    props = {p.get("name"): p.get("value") for p in suites[5].iter("property")}
    assert props["seed"] == "3" and props["profile"] == "legacy-rc-only"
    # --record of a suite: one file per run, each from the board's boot on
    recs = sorted(tmp_path.glob("rec-*.jsonl"))
    assert len(recs) == 6
    first = [json.loads(line) for line in recs[0].read_text().splitlines()]
    assert first[0]["stream"] == "meta"
    events = [r["data"]["ev"] for r in first if r["stream"] == "event"]
    assert events[:2] == ["boot", "ready"]


@pytest.mark.parametrize(
    ("items", "words"),
    [
        (["color=red"], "KEY one of seed, profile"),
        (["seed=1,x"], "expected whole numbers"),
        (["seed=1", "seed=2"], "given twice"),
        (["profile=nope"], "profile 'nope' not found"),
        (["seed=1,,2"], "an empty value"),
    ],
)
def test_bad_matrix_is_a_clear_error(items: list[str], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_matrix(items)


def test_bad_matrix_on_the_command_line_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _file(tmp_path, "a", _PASS)
    assert main([str(a), "--virtual", "--matrix", "colour=red"]) == EXIT_BAD_FILE
    assert "--matrix 'colour=red'" in capsys.readouterr().err


def test_a_bad_file_stops_the_suite_before_any_board_and_still_writes_junit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = _file(tmp_path, "good", _PASS)
    bad = tmp_path / "bad.toml"
    bad.write_text('[[step]]\nexpect = { event = "redy" }\n')
    junit = tmp_path / "junit.xml"
    assert main([str(good), str(bad), "--virtual", "--junit", str(junit)]) == EXIT_BAD_FILE
    captured = capsys.readouterr()
    assert "did you mean 'ready'?" in captured.err
    assert "scenario good" not in captured.out  # nothing ran
    suites = _suites(junit)
    error = suites[1].find("testcase/error")
    assert error is not None and "bad.toml:2:" in error.get("message", "") and "redy" in error.get("message", "")
    assert suites[0].find("testcase/skipped") is not None
    assert ET.parse(junit).getroot().get("errors") == "1"


def test_a_single_bad_file_writes_junit_with_the_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[step]]\nexpect = { telemetry = { pitch = { gt = 5 } } }\n")
    junit = tmp_path / "junit.xml"
    assert main([str(bad), "--junit", str(junit)]) == EXIT_BAD_FILE
    assert "did you mean 'p'?" in capsys.readouterr().err
    error = _suites(junit)[0].find("testcase/error")
    assert error is not None and "unknown field 'pitch'" in error.get("message", "")


def test_seed_and_matrix_seed_together_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _file(tmp_path, "a", _PASS)
    assert main([str(a), "--virtual", "--seed", "3", "--matrix", "seed=1,2"]) == EXIT_BAD_FILE
    assert "not both" in capsys.readouterr().err
