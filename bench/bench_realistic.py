"""Bench: CPU cost of the realistic world against the ideal default, same run, same script.

Both profiles run the same virtual-clock script (boot, calibrate, arm, then drive with a ``C``
every 100 ms, 5 s out and 5 s back) for ``--seconds`` of board time; each is run ``--repeat``
times, alternating, and the best of each is kept (the least disturbed by other load). The
figure is the ratio realistic / default: what the ESC model, Hall odometry, floor events, the
pack, the IMU's imperfections and the slope and traction terms cost a control step here.

Usage: ``python bench/bench_realistic.py [--seconds 30] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from esp32emu import Emulator, VirtualClock
from esp32emu.profile import load_profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _installed import banner


def run_once(profile_name: str, seconds: float, seed: int = 1) -> tuple[float, Emulator]:
    """Wall seconds for ``seconds`` of board time on ``profile_name``."""
    emu = Emulator(load_profile(profile_name), clock=VirtualClock(), seed=seed)
    t0 = time.process_time()
    emu.run_for(1.5)
    emu.feed(b"H\nA\n")
    emu.run_for(0.6)
    left, tick = seconds - 2.1, 0
    while left > 1e-9:
        step = min(0.1, left)
        emu.feed(b"C200,0\n" if (tick // 50) % 2 == 0 else b"C-200,100\n")
        emu.run_for(step)
        left -= step
        tick += 1
    return time.process_time() - t0, emu


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    banner()
    best = {"esp32s3-balance": float("inf"), "realistic": float("inf")}
    states = {}
    for _ in range(args.repeat):
        for name in best:
            cpu, emu = run_once(name, args.seconds)
            best[name] = min(best[name], cpu)
            states[name] = emu.board.telemetry()["st"]
    ideal, real = best["esp32s3-balance"], best["realistic"]
    steps = round(args.seconds * 1000)
    for name, cpu in best.items():
        print(f"{name:16s} best {cpu:.3f} s CPU for {args.seconds:g} s of board time "
              f"({cpu / steps * 1e6:.1f} us a step, {args.seconds / cpu:.0f}x real time), "
              f"ends {states[name]}")  # fmt: skip
    print(f"ratio realistic / default: {real / ideal:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
