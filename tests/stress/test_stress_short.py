"""Short, seeded runs of every script of the reliability suite in stress/ (the full sizes run by hand).

Each asserts the script's oracle at a size that keeps the whole file well under a minute on a
loaded two-core machine. Counts that depend on the machine keeping up (lines a slow reader
missed) are bounded by what the board counted; crashes, hangs, arming and motor output must be
exactly zero.
"""

from __future__ import annotations

import random

import pytest

from esp32emu.firmware.protocol import Command, CommandKind, LineDecoder
from stress import control_fuzz, file_fuzz, net_fuzz, port_sharing, pty_fuzz, soak
from stress._rig import Rig

pytestmark = pytest.mark.e2e


def test_pty_fuzz_lines_never_carry_a_valid_arm_as_the_board_reads_them() -> None:
    """``\r`` ends a line too: ``H\rA`` is an ``H`` and a valid ``A``, so the oracle's premise needs checking."""
    lines = pty_fuzz.fuzz_lines(50_000, random.Random(1))
    decoded = LineDecoder().feed(b"".join(line + b"\n" for line in lines))
    assert not [c for c in decoded if isinstance(c, Command) and c.kind is CommandKind.ARM]
    assert any(b"\rA" in line for line in lines)  # the generator still makes the near-miss


def test_pty_fuzz_short() -> None:
    res = pty_fuzz.run(1500, seed=3)
    assert res["crashes"] == 0  # includes exiting 0 on SIGTERM (a daemon that had to be killed is not 0)
    assert res["spurious arms"] == 0 and res["_nonzero"] == 0
    expected, on_pty = res["_errs"]
    assert 0 < on_pty <= expected  # at most one err per bad line (a slow reader may miss some)


def test_net_fuzz_short() -> None:
    res = net_fuzz.run(150, seed=3)
    assert res["crashes"] == 0 and res["_stuck"] == 0
    assert res["spurious arms"] == 0 and res["_nonzero"] == 0
    assert res["_closed_bad"] > 0  # the fuzz did reach the bad-sequence path


def test_control_fuzz_short() -> None:
    res = control_fuzz.run(400, huge=1, stalled=2, seed=3, pipeline=2000)
    counts = res["_counts"]
    assert res["crashes"] == 0  # includes exiting 0 on SIGTERM (a daemon that had to be killed is not 0)
    assert counts["sent"] == counts["replies"] == 400 and counts["mismatch"] == 0
    assert counts["internal"] == 0 and counts["unparsable"] == 0
    assert res["_pongs_ok"] == 2000 and res["_faults_left"] == 0


def test_file_fuzz_short() -> None:
    res = file_fuzz.run(24, seed_value=3, bound=10.0, deep=False)
    stats = res["_stats"]
    assert stats["tracebacks"] == 0 and stats["hangs"] == 0 and stats["unnamed"] == 0
    assert stats["exit 2"] > 0


def test_soak_short() -> None:
    res = soak.run(0.1, seed=3)
    assert res["crashes"] == 0  # includes exiting 0 on SIGTERM (a daemon that had to be killed is not 0)
    # lines lost only where the board dropped them whole and counted them (a reader starved of
    # CPU); none torn. How many arrive in the wall time is the machine's, not asserted.
    assert res["_telemetry"] > 0 and res["_torn"] == 0
    assert res["_lost"] <= res["board tx_overflow_lines"], res


def test_port_sharing_short() -> None:
    rep = port_sharing.Report()
    rig = Rig(seed=3)
    try:
        rig.wait_ready()
        port_sharing.beside(rep, rig, 12, seed=3)
    finally:
        rig.stop()
    assert rep.cycles == 12 and set(rep.tried) == set(port_sharing.BESIDE)
    assert rep.failures == 0 and rep.torn_lines == 0, rep.failed
    assert rep.fds[-1] <= rep.fds[0] + 1
