"""Outputs on the virtual clock are bit-identical for a given seed: a golden digest.

Speed-ups of the real-time shell, the fused hot path and the static-plant skip must not change a
single byte the board sends, event it raises or motor frame it writes. If a change is meant to
alter behaviour, update the digests (``python -m tests.unit.golden_run``) and say why in the
commit message.
"""

from __future__ import annotations

import pytest

from tests.unit.golden_run import digests, run_golden

#: CPU-bound runs on the virtual clock: on a loaded CI machine (``-n 8`` beside busy processes)
#: they take many times their quiet duration, which is not a hang.
pytestmark = pytest.mark.timeout(900)

GOLDEN = {
    "wire": "794ef02a683fa834",
    "events": "35d51e54368246d8",
    "motor": "58f63a8914b06a10",
    "telemetry": "54e991406e2906f1",
    "control": "f0907814f0effbbf",
    "final": "3e898f065f910fcd",
    "counts": '{"control": 20, "event": 40, "motor": 2988, "telemetry": 2985, "text": 87}',
}


def test_seeded_60s_run_matches_golden_digest() -> None:
    emu = run_golden()
    assert emu.now_ms == 60_000
    assert digests(emu) == GOLDEN


def test_digest_sees_a_different_seed() -> None:
    """The digest is sensitive: another seed (other IMU noise and bias) changes every stream."""
    other = digests(run_golden(seed=8))
    for key in ("wire", "motor", "telemetry", "final"):
        assert other[key] != GOLDEN[key], key
