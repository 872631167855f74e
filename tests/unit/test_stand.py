"""``stand``: after an e-stop the robot lies on the floor; set upright on its stand it can arm again."""

from __future__ import annotations

from pathlib import Path

from esp32emu import Emulator, VirtualClock
from esp32emu.control.protocol import handle_request, parse_request


def _fallen_after_estop() -> Emulator:
    emu = Emulator(clock=VirtualClock(), seed=4)
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    emu.run_for(1.0)
    assert emu.board.telemetry()["st"] == "ARMED"
    emu.feed(b"E\n")
    emu.run_for(2.0)  # motors cut: the robot falls and lies on the floor
    assert abs(emu.robot.pitch_deg) > 60
    emu.feed(b"Z\n")
    emu.run_for(0.1)
    return emu


def test_a_fallen_robot_refuses_to_arm_until_stood_up() -> None:
    emu = _fallen_after_estop()
    emu.feed(b"A\n")
    emu.run_for(0.1)
    assert emu.events()[-1] == {"ev": "arm_refused", "src": "jetson", "why": "tilt"}
    reply = handle_request(emu, parse_request(b'{"cmd":"stand"}'))
    assert reply == {"ok": True}
    emu.run_for(2.0)  # the hand turns it upright at 120 deg/s, the estimate follows through the gyro
    assert emu.robot.held and abs(emu.robot.pitch_deg) < 1e-9
    assert abs(emu.board.telemetry()["p"]) < 3.0
    assert emu.robot.wheel_speeds() == (0.0, 0.0)
    emu.feed(b"A\n")
    emu.run_for(1.0)
    assert [e["ev"] for e in emu.events()[-2:]] == ["arming", "armed"]
    emu.run_for(3.0)  # released by arming: it balances
    assert emu.board.telemetry()["st"] == "ARMED" and abs(emu.robot.pitch_deg) < 5


def test_stand_is_announced_on_the_control_stream() -> None:
    emu = _fallen_after_estop()
    emu.stand()
    assert emu.outputs[-1].kind == "control" and emu.outputs[-1].data == {"action": "stand"}


def test_ctl_stand_takes_no_arguments() -> None:
    from esp32emu.cli import _ctl_request
    from esp32emu.errors import ControlError

    assert _ctl_request("stand", []) == ("stand", {})
    try:
        _ctl_request("stand", ["0"])
    except ControlError as exc:
        assert "usage: esp32emu ctl stand" in str(exc)
    else:
        raise AssertionError("stand 0 was accepted")


def test_a_fault_is_announced_before_its_effects() -> None:
    emu = Emulator(clock=VirtualClock(), seed=2)
    emu.run_for(1.5)
    emu.set_fault("brownout", ms=0)
    kinds = [(o.kind, o.data.get("action") or o.data.get("ev")) for o in emu.outputs if o.kind in ("control", "event")]
    assert kinds[-2:] == [("control", "fault"), ("event", "boot")]
    emu.set_fault("remote_estop")
    assert [(o.kind, o.t) for o in emu.outputs[-2:]] == [("control", emu.board_ms), ("event", emu.board_ms)]
    assert emu.outputs[-1].data == {"ev": "estop", "src": "remote"}


STAND_SCENARIO = """\
[scenario]
name = "stand-after-estop"

[[step]]
at = 1500
send = ["H", "A"]

[[step]]
expect = { event = "armed" }
within = 1000

[[step]]
wait = 1000

[[step]]
push = 1.0

[[step]]
send = "E"

[[step]]
expect = { telemetry = { p = { abs_gt = 60 } } }
within = 3000

[[step]]
send = "Z"

[[step]]
stand = true

[[step]]
expect = { telemetry = { p = { abs_lt = 3 } } }
within = 2000

[[step]]
send = "A"

[[step]]
expect = { event = "armed", src = "jetson" }
within = 1500
"""


def test_a_scenario_can_stand_the_robot_up(tmp_path: Path) -> None:
    import subprocess
    import sys

    path = tmp_path / "stand.toml"
    path.write_text(STAND_SCENARIO)
    r = subprocess.run(
        [sys.executable, "-m", "esp32emu", "scenario", str(path), "--virtual"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ok    #8 stand" in r.stdout
    bad = path.with_name("bad.toml")
    bad.write_text(STAND_SCENARIO.replace("stand = true", "stand = 1"))
    r = subprocess.run(
        [sys.executable, "-m", "esp32emu", "scenario", str(bad), "--virtual"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "write stand = true" in r.stdout + r.stderr


def _fall_time_after(cut: bytes, *, seed: int) -> float:
    """Seconds from ``cut`` until the robot lies past 60°, on a board armed by a Jetson that
    never heartbeat: its motors were off from the stand's release on, so at the cut the robot
    is still exactly upright and still (the unstable balance point, bit for bit)."""
    emu = Emulator(clock=VirtualClock(), seed=seed)
    emu.run_for(2.5)
    emu.feed(b"A\n")
    emu.run_for(1.5)
    assert emu.board.telemetry()["st"] == "ARMED" and not emu.robot.held
    emu.feed(cut)
    for ms in range(5000):
        emu.run_for(0.001)
        if abs(emu.robot.pitch_deg) > 60:
            return ms / 1000
    raise AssertionError(f"still at {emu.robot.pitch_deg:.3f} deg 5 s after {cut!r}")


def test_a_robot_released_exactly_upright_still_falls_when_its_motors_are_cut() -> None:
    for cut in (b"D\n", b"E\n"):
        assert 0.5 < _fall_time_after(cut, seed=0) < 3.0


def test_a_released_robot_never_pushed_and_never_powered_falls_off_its_balance_point() -> None:
    emu = Emulator(clock=VirtualClock(), seed=2)
    emu.run_for(2.5)
    assert handle_request(emu, parse_request(b'{"cmd":"release"}')) == {"ok": True}
    emu.run_for(3.0)  # disarmed, let go: the motors never ran
    assert not emu.robot.held and abs(emu.robot.pitch_deg) > 60
