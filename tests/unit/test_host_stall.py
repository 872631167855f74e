"""A host that falls behind halts the board like a CPU under a debugger (virtual clock, no sleeps).

The clock jumps as it does for a suspended daemon (SIGSTOP, a swapped-out machine): the board's
clock pauses where it was, nothing is replayed in a burst, and input that arrived meanwhile is
decoded at the resume instant in arrival order.
"""

from __future__ import annotations

import dataclasses

import pytest

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.errors import ProfileError
from esp32emu.profile import Profile, profile_from_dict


def ticking(seconds: float, emu: Emulator, clock: VirtualClock, line: bytes | None = None) -> None:
    """Real-time style: the clock moves 1 ms, the shell syncs, a heartbeat every 100 ms."""
    for k in range(round(seconds * 1000)):
        if line is not None and k % 100 == 0:
            emu.feed(line)
        clock.advance(0.001)
        emu.sync()


def calibrated(profile: Profile | None = None) -> tuple[Emulator, VirtualClock]:
    clock = VirtualClock()
    emu = Emulator(profile, clock=clock, seed=3)
    ticking(1.5, emu, clock, b"H\n")
    assert emu.board.calibrator.calibrated
    return emu, clock


def names(emu: Emulator, start: int = 0) -> list[str]:
    return [f"{e['ev']}:{e.get('why') or e.get('link') or e.get('src') or ''}" for e in emu.events()[start:]]


def test_a_jump_beyond_the_bound_pauses_board_time() -> None:
    emu, clock = calibrated()
    before_ms, before_out = emu.board_ms, len(emu.outputs)
    clock.advance(3.0)
    assert emu.sync() == 0
    assert emu.board_ms == before_ms  # halted: no board time passed over the gap
    assert len(emu.outputs) == before_out  # nothing replayed
    stalls = emu.state()["stalls"]
    assert stalls["count"] == 1
    assert stalls["total_ms"] == pytest.approx(3000.0, abs=1.0)
    assert stalls["last_ms"] == pytest.approx(3000.0, abs=1.0)
    # after the resume the board runs at the clock's pace again, from where it stopped
    clock.advance(0.050)
    assert emu.sync() == 50
    assert emu.board_ms == before_ms + 50
    clock.advance(0.5)
    emu.sync()
    assert emu.state()["stalls"]["count"] == 2  # a second stall is counted too
    assert emu.state()["stalls"]["total_ms"] == pytest.approx(3500.0, abs=1.0)


def test_a_lag_within_the_bound_is_caught_up() -> None:
    emu, clock = calibrated()
    before_ms = emu.board_ms
    clock.advance(0.080)
    assert emu.sync() == 80
    assert emu.board_ms == before_ms + 80
    assert emu.state()["stalls"]["count"] == 0


def test_arm_then_disarm_sent_during_a_stall_never_arms() -> None:
    """``A`` just before the host froze and ``D`` while frozen: the hold must not complete."""
    emu, clock = calibrated()
    start = len(emu.events())
    emu.feed(b"A\n")
    ticking(0.010, emu, clock)
    clock.advance(3.0)  # frozen for 3 s; D was written 0.3 s in and waits in the pty
    emu.sync()
    emu.feed(b"D\n")  # read at the resume instant
    ticking(2.0, emu, clock, b"H\n")
    got = names(emu, start)
    assert got[:2] == ["arming:jetson", "arm_aborted:cmd"]
    assert not any(n.startswith("armed") for n in got)
    assert emu.robot.held


def test_arrival_order_is_kept_at_the_resume_instant() -> None:
    emu, clock = calibrated()
    start = len(emu.events())
    clock.advance(2.0)
    emu.sync()
    t = emu.board_ms
    emu.feed(b"A\n")
    emu.feed(b"D\n")  # both waited in the pty; one read hands them over in order
    got = emu.events()[start:]
    assert [e["ev"] for e in got] == ["arming", "arm_aborted"]
    assert all(e.t == t for e in emu.outputs[-2:])


def test_no_spurious_jetson_lost_after_a_stall() -> None:
    emu, clock = calibrated()
    start = len(emu.events())
    clock.advance(3.0)
    emu.sync()
    emu.feed(b"H\n" * 30)  # the heartbeats written while the host was frozen
    ticking(2.0, emu, clock, b"H\n")
    assert not [e for e in emu.events()[start:] if e["ev"] == "jetson"]


def test_armed_board_keeps_balancing_through_a_stall() -> None:
    emu, clock = calibrated()
    emu.feed(b"A\n")
    ticking(1.5, emu, clock, b"H\n")
    assert emu.board.telemetry()["st"] == "ARMED"
    pitch = emu.robot.pitch_deg
    clock.advance(5.0)
    emu.sync()
    assert emu.robot.pitch_deg == pitch  # the physics paused with the board
    ticking(2.0, emu, clock, b"H\n")
    assert emu.board.telemetry()["st"] == "ARMED"
    assert abs(emu.robot.pitch_deg) < 5.0


def test_the_bound_is_a_profile_knob() -> None:
    p = load_profile()
    assert p.firmware.stall_halt_ms == 100
    relaxed = p.replace(firmware=dataclasses.replace(p.firmware, stall_halt_ms=500))
    emu, clock = calibrated(relaxed)
    clock.advance(0.300)
    assert emu.sync() == 300  # within this profile's bound: caught up
    clock.advance(0.600)
    assert emu.sync() == 0
    assert emu.state()["stalls"]["count"] == 1


@pytest.mark.parametrize("value", [0, 5, 70_000])
def test_bad_bound_names_key_and_range(value: int) -> None:
    raw = {"name": "x", "version": 1, "firmware": {"stall_halt_ms": value}}
    with pytest.raises(ProfileError) as info:
        profile_from_dict(raw)
    text = str(info.value)
    assert "firmware.stall_halt_ms" in text and "10" in text and "60000" in text.replace("_", "")


def test_a_planned_sleep_runs_as_usual_and_only_lateness_beyond_it_halts() -> None:
    """The real-time loop may choose to let the board fall behind (it sleeps 100 ms while nobody
    is connected): that much is run as usual, and only what comes on top of it is a stall."""
    emu, clock = calibrated()
    before_ms = emu.board_ms
    clock.advance(0.150)  # a 150 ms lag is a stall for an unplanned sync (bound 100 ms)...
    assert emu.sync(planned_s=0.100) == 150  # ...but only 50 ms late for a planned 100 ms sleep
    assert emu.board_ms == before_ms + 150
    assert emu.state()["stalls"]["count"] == 0
    clock.advance(0.100 + 3.0)  # a 3 s stall on top of the planned 100 ms
    assert emu.sync(planned_s=0.100) == 100  # the planned part runs
    assert emu.board_ms == before_ms + 250
    stalls = emu.state()["stalls"]
    assert stalls["count"] == 1
    assert stalls["last_ms"] == pytest.approx(3000.0, abs=1.0)  # the board halted over the rest
    clock.advance(0.010)
    assert emu.sync() == 10  # and keeps the clock's pace from there


def test_a_planned_sync_is_the_same_board_as_step_by_step() -> None:
    """Batching 100 ms at a time changes when the host runs the steps, not what they do."""
    a, clock_a = calibrated()
    b, clock_b = calibrated()
    for _ in range(20):
        clock_a.advance(0.100)
        a.sync(planned_s=0.100)
    ticking(2.0, b, clock_b)
    assert a.board_ms == b.board_ms
    assert a.wire_bytes() == b.wire_bytes()
