"""``ctl`` as a newcomer meets it: ``faults`` readable, ``stand`` after a fall, suggestions for typos."""

from __future__ import annotations

import json

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.wire import ctl, wait_state

pytestmark = pytest.mark.e2e


def test_faults_is_indented_json(ready_board: BoardHandle) -> None:
    out = ctl(ready_board, "faults")
    assert out.returncode == 0
    assert out.stdout.count("\n") > 50  # one key per line, like ctl state
    reply = json.loads(out.stdout)
    assert {f["name"] for f in reply["faults"]} >= {"imu_nan", "motor_dead"}
    assert reply["active"] == {}


def test_stand_sets_a_fallen_robot_upright(ready_board: BoardHandle) -> None:
    b = ready_board
    assert ctl(b, "hold", "20").returncode == 0
    wait_state(b, lambda s: abs(s["robot"]["pitch"] - 20) < 0.1)
    assert ctl(b, "release").returncode == 0  # disarmed and let go at 20 degrees: it falls
    wait_state(b, lambda s: abs(s["robot"]["pitch"]) > 60)
    out = ctl(b, "stand")
    assert out.returncode == 0 and out.stdout == ""
    s = wait_state(b, lambda s: abs(s["robot"]["pitch"]) < 1e-6 and abs(s["p"]) < 5.0, timeout=10)
    assert s["robot"]["held"] is True


def test_a_typo_gets_a_suggestion(ready_board: BoardHandle) -> None:
    out = ctl(ready_board, "fault", "imu_nna")
    assert out.returncode == 1
    assert "did you mean 'imu_nan'?" in out.stderr
    out = ctl(ready_board, "stnad")
    assert out.returncode == 1 and "did you mean 'stand'?" in out.stderr
