"""The UART replay: equal rates are transparent, other rates garble like real hardware."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from esp32emu.uart import resample

LINE = b'{"t":12345,"st":"ARMED","es":0,"kill":0,"p":0.42}\n'


@given(st.binary(max_size=200), st.sampled_from([9600, 57600, 115200, 921600]))
@settings(max_examples=50, deadline=None)
def test_equal_rates_give_back_the_input(data: bytes, baud: int) -> None:
    assert resample(data, baud, baud) == data


def test_a_slow_receiver_reads_few_junk_bytes_from_a_fast_sender() -> None:
    out = resample(LINE * 4, 115200, 9600)
    assert out and out != LINE * 4
    assert len(out) < len(LINE * 4) / 4  # 12 sender bits per receiver bit
    assert b'"st"' not in out


def test_a_fast_receiver_reads_more_junk_bytes_from_a_slow_sender() -> None:
    out = resample(b"H\nA\n", 9600, 115200)
    assert len(out) > 4
    assert b"A\n" not in out and b"H\n" not in out


def test_near_rates_still_decode_but_far_rates_do_not() -> None:
    # a UART tolerates ~2 % clock error over one 10-bit frame; 115200 vs 111111 (3.5 %)
    # is the edge, 57600 (2x) is hopeless.
    assert resample(LINE, 115200, 115000) == LINE
    assert resample(LINE, 115200, 57600) != LINE


def test_replay_is_deterministic() -> None:
    rng = random.Random(7)
    data = bytes(rng.randrange(256) for _ in range(500))
    assert resample(data, 115200, 38400) == resample(data, 115200, 38400)


@given(st.binary(min_size=1, max_size=300), st.sampled_from([50, 300, 4_000_000, 6_000_000, 4294967295]))
@settings(max_examples=60, deadline=None)
def test_a_receiver_decodes_at_most_one_byte_per_falling_edge_whatever_the_rates(data: bytes, baud: int) -> None:
    # at most 5 falling edges per 8N1 frame: the work per byte is bounded independently of the ratio
    assert len(resample(data, 115200, baud)) <= 5 * len(data)
    assert len(resample(data, baud, 115200)) <= 5 * len(data)


def test_a_four_gigabaud_receiver_costs_no_more_per_byte_than_a_9600_one() -> None:
    import time

    line = LINE * 20
    t0 = time.process_time()
    for _ in range(5):
        resample(line, 115200, 9600)
    ref = time.process_time() - t0
    t0 = time.process_time()
    for _ in range(5):
        resample(line, 115200, 4294967295)
    extreme = time.process_time() - t0
    assert extreme < 50 * ref + 0.05, (extreme, ref)  # it was ~10^4 times the reference
