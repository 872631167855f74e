"""The conformance checks as data: the checklist's items in its order, the person's version, prompts."""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import pytest

from esp32emu.conformance import for_person, load_checks
from esp32emu.conformance.port import Prompter
from esp32emu.errors import EmuError

_REFERENCE_ITEMS = [
    "Jetson can arm robot without RC (send 'A' command)",
    "Robot motors respond to Jetson drive commands when armed",
    "Robot disarms on Jetson 'D' command",
    "RC kill switch (CH5 OFF) triggers emergency stop without disarming",
    "Robot can be re-armed after RC kill switch via Jetson 'A' command",
    "RC failsafe still works (500ms signal loss = disarm)",
    "Jetson heartbeat timeout works (500ms without H/C = motors zero)",
    "Tilt fault still triggers immediate stop",
    "IMU calibration required before arm",
    "Arming hold timer (500ms) enforced",
]


def test_one_check_per_checklist_item_in_its_order() -> None:
    assert [c.description for c in load_checks()] == _REFERENCE_ITEMS
    assert [c.name for c in load_checks(["rc-kill", "arm-hold"])] == ["rc-kill", "arm-hold"]
    with pytest.raises(EmuError, match="unknown check nope"):
        load_checks(["nope"])


def test_checks_run_on_a_running_board() -> None:
    """No check waits for a boot it cannot see, and the timing lower bounds are the document's."""
    for sc in load_checks():
        for step in sc.steps:
            assert not (step.action == "expect" and step.value.kind == "event" and step.value.match({"ev": "ready"})
                        and step.index == 1), sc.name  # fmt: skip
    hold = {s.name: s for s in load_checks(["arm-hold"])[0].steps if s.name}
    assert hold["not armed during the hold"].within == 400


def test_the_person_version_gives_time_after_hand_steps_and_drops_tight_bounds() -> None:
    sc = load_checks(["rc-failsafe"])[0]
    person = for_person(sc)
    before = [(s.action, s.within) for s in sc.steps]
    after = [(s.action, s.within) for s in person.steps]
    assert ("expect_not", 350.0) in before and all(a != "expect_not" for a, _ in after)
    # the expectation right after "rc up" waits 10 s more; a send resets the slack
    assert after[1] == ("expect", before[1][1] + 10_000)
    arm = load_checks(["arm-without-rc"])[0]
    assert [(s.action, s.within) for s in for_person(arm).steps] == [(s.action, s.within) for s in arm.steps]


def _prompter(answer: bytes | None, timeout: float = 5.0) -> tuple[Prompter, io.StringIO, int, object]:
    master, slave = os.openpty()
    stdin = os.fdopen(slave, "r")
    if answer is not None:
        os.write(master, answer)
    out = io.StringIO()
    return Prompter(timeout_s=timeout, stdin=stdin, out=out), out, master, stdin


@pytest.mark.parametrize(("answer", "done"), [(b"\n", True), (b"s\n", False), (b"skip\n", False)])
def test_prompt_answers(answer: bytes, done: bool) -> None:
    p, out, master, stdin = _prompter(answer)
    beats: list[int] = []
    try:
        assert p.interactive
        assert p.ask("Flip CH5 ON", lambda: beats.append(1)) is done
    finally:
        stdin.close()  # type: ignore[attr-defined]
        os.close(master)
    assert "Flip CH5 ON, then press Enter (s + Enter to skip; 5 s timeout)" in out.getvalue()
    assert beats, "heartbeats keep going while the prompt waits"


def test_an_unanswered_prompt_times_out_as_not_done() -> None:
    p, out, master, stdin = _prompter(None, timeout=0.5)
    try:
        assert p.ask("Tilt the robot", lambda: None) is False
    finally:
        stdin.close()  # type: ignore[attr-defined]
        os.close(master)
    assert "(timed out)" in out.getvalue()


def test_a_pipe_is_not_a_person() -> None:
    r, w = os.pipe()
    with os.fdopen(r) as stdin:
        os.close(w)
        assert not Prompter(timeout_s=1, stdin=stdin).interactive


def test_check_files_are_packaged() -> None:
    pyproject = (Path(__file__).parents[2] / "pyproject.toml").read_text()
    assert re.search(r'"conformance/checks/\*\.toml"', pyproject)


def test_a_check_window_counts_the_board_time_its_telemetry_shows() -> None:
    """A late board (an emulator starved of CPU) is judged in its own time, as scenarios are:
    the driver's board time is what the telemetry ``t`` has shown passing, resets included."""
    from esp32emu.conformance.port import PortDriver, PortLink

    master, slave = os.openpty()
    link = PortLink(os.ttyname(slave))
    try:
        driver = PortDriver(link, control=None, prompter=None)
        before = driver.now_ms()
        assert before <= driver.board_time_ms() <= driver.now_ms()  # no stamp yet: the wall clock
        for t in (4000, 4020, 4500):
            link._file(f'{{"t":{t},"st":"DISARMED"}}')
        assert driver.board_time_ms() == 500
        link._file('{"t":40,"st":"CAL"}')  # a reset: t starts again from 0
        assert driver.board_time_ms() == 540
    finally:
        link.close()
        os.close(master)
        os.close(slave)
