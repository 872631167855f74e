"""``esp32emu campaign``: the plan (random fault schedules from the catalogue, reproducible from
``--seed``), shrinking, the records and reports, bad input, on local worker processes.

The runs across a real Dask cluster (same outcomes as local workers, a planted failure shrunk
and reproduced, a worker killed mid-campaign) are in ``tests/e2e/test_campaign_dask.py``.
"""

from __future__ import annotations

import json
import random
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from esp32emu.campaign import main
from esp32emu.campaign.execute import run_one
from esp32emu.campaign.plan import MAX_FAULTS, RunSpec, draw_schedule, plan_runs, planned_ms, shrink_candidates
from esp32emu.campaign.report import reproduce_command
from esp32emu.faults import FAULTS, validate_fault
from esp32emu.scenario.model import load_scenario
from esp32emu.scenario.suite import load_suite, parse_matrix

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ARM = str(EXAMPLES / "campaign_arm.toml")


def _plan(seed: int, faults: int = 3) -> list[RunSpec]:
    return plan_runs(load_suite([ARM], parse_matrix(["seed=1..4"])), faults=faults, seed=seed)


def test_schedules_come_from_the_catalogue_within_its_ranges_and_the_run() -> None:
    length = planned_ms(load_scenario(ARM))
    assert length == 1500 + 700 + 300  # ready window, then armed, then the expect_not window
    seen: set[str] = set()
    for n in range(300):
        schedule = draw_schedule(random.Random(n), length)
        assert 1 <= len(schedule) <= MAX_FAULTS
        assert len({f.name for f in schedule}) == len(schedule)
        for f in schedule:
            seen.add(f.name)
            assert validate_fault(f.name, dict(f.params)) == dict(f.params)  # every parameter given, in range
            assert 0 <= f.start_ms <= length
            if FAULTS[f.name].momentary:
                assert f.clear_ms is None
            else:
                assert f.clear_ms is not None and f.start_ms < f.clear_ms <= length + 1
    assert seen == set(FAULTS)


def test_the_plan_is_reproducible_from_the_seed() -> None:
    a, b, other = _plan(7), _plan(7), _plan(8)
    assert len(a) == 4 * 3
    assert [s.schedule for s in a] == [s.schedule for s in b]
    assert [s.schedule for s in a] != [s.schedule for s in other]
    assert [s.name for s in a[:2]] == ["campaign-arm[seed=1,faults=1]", "campaign-arm[seed=1,faults=2]"]
    assert [s.index for s in a] == list(range(12))


def test_shrink_candidates_are_each_one_step_smaller() -> None:
    schedule = _plan(7)[0].schedule + _plan(7)[1].schedule
    for cand in shrink_candidates(schedule):
        removed = len(cand) < len(schedule)
        defaulted = sum(
            v == FAULTS[f.name].param(k).default  # type: ignore[union-attr]
            for f in cand
            for k, v in f.params
        ) > sum(v == FAULTS[f.name].param(k).default for f in schedule for k, v in f.params)  # type: ignore[union-attr]
        shorter = sum((f.clear_ms or f.start_ms) - f.start_ms for f in cand) < sum(
            (f.clear_ms or f.start_ms) - f.start_ms for f in schedule
        )
        assert removed or defaulted or shorter, cand


def test_a_run_record_says_what_failed_and_the_command_reproduces_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from esp32emu.scenario import main as scenario_main
    from esp32emu.scenario.schedule import parse_injection

    text = Path(ARM).read_text()
    spec = RunSpec(0, ARM, "campaign-arm", (("seed", "3"),), 3, "esp32s3-balance")
    assert run_one(spec, text)["outcome"] == "pass"
    failing = spec.with_schedule((parse_injection("remote_estop@1200..1400"),))
    record = run_one(failing, text)
    assert {k: record[k] for k in ("outcome", "exit_code", "failing_step", "invariant")} == {
        "outcome": "fail",
        "exit_code": 1,
        "failing_step": 3,  # the arming hold aborted: "armed" never came
        "invariant": None,
    }
    assert record["faults"] == ["remote_estop@1200..1400"]
    command = reproduce_command(failing)
    assert command == f"esp32emu scenario {ARM} --virtual --invariants --seed 3 --inject remote_estop@1200..1400"
    capsys.readouterr()
    assert scenario_main(command.split()[2:]) == 1
    assert record["reason"] in capsys.readouterr().out


def test_a_broken_invariant_is_the_run_s_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.unit.test_scenario_schedule import _plant_short_hold

    _plant_short_hold(monkeypatch)
    record = run_one(RunSpec(0, ARM, "campaign-arm", (), 1, "esp32s3-balance"), Path(ARM).read_text())
    assert (record["outcome"], record["invariant"], record["failing_step"]) == ("fail", "arm_hold", 3)
    assert record["reason"].startswith("safety invariant arm_hold broken at board 1101 ms")


def test_a_local_campaign_writes_a_record_and_a_test_case_per_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results, junit = tmp_path / "r.jsonl", tmp_path / "out" / "j.xml"
    argv = [ARM, "--matrix", "seed=1..3", "--faults", "random:2", "--workers", "2", "--seed", "5"]
    rc = main([*argv, "--results", str(results), "--junit", str(junit), "--shrink", "1"])
    out = capsys.readouterr().out
    lines = [json.loads(line) for line in results.read_text().splitlines()]
    header, runs = lines[0], [r for r in lines[1:] if "outcome" in r]
    assert header["esp32emu"] == "campaign" and header["runs"] == 6
    assert sorted(r["run"] for r in runs) == list(range(6))
    failed = [r for r in runs if r["outcome"] != "pass"]
    assert rc == (1 if failed else 0)
    assert all(r["reproduce"].startswith(f"esp32emu scenario {ARM} --virtual --invariants") for r in failed)
    cases = ET.parse(junit).getroot().findall("testsuite/testcase")
    assert sorted(c.get("name") for c in cases) == sorted(r["name"] for r in runs)
    assert len([c for c in cases if c.find("failure") is not None]) == len(failed)
    assert f"campaign: {6 - len(failed)}/6 runs passed" in out
    assert "campaign-arm" in out  # the table's one cell


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--faults", "random:0"], "expected random:N"),
        (["--faults", "all"], "expected random:N"),
        (["--matrix", "colour=red"], "KEY one of seed, profile"),
        (["--matrix", "safety.arm_tilt_deg=50"], "must not exceed"),
        (["--dask", "tcp://127.0.0.1:9"], "no Dask scheduler answered"),
    ],
)
def test_bad_input_is_exit_2_with_a_clear_message(
    argv: list[str], words: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from esp32emu.campaign import executors

    monkeypatch.setattr(executors.DaskExecutor.__init__, "__kwdefaults__", {"timeout_s": 2.0})  # nobody at port 9
    assert main([ARM, *argv]) == 2
    assert words in capsys.readouterr().err


def test_a_bad_flag_prints_usage_and_a_user_file_is_never_replaced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main([ARM, "--workers", "0"])
    assert exc.value.code == 2
    assert "usage: esp32emu campaign" in capsys.readouterr().err
    mine = tmp_path / "notes.jsonl"
    mine.write_text("my notes\n")
    assert main([ARM, "--results", str(mine)]) == 2
    assert "esp32emu did not write it" in capsys.readouterr().err
    assert mine.read_text() == "my notes\n"
