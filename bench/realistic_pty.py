"""Standstill over the real pty, as a Jetson reads it: pitch wobble, its frequency, motor command.

For each seed a daemon is started (``esp32emu --pty --profile NAME --seed N``), a client opens
its port with pyserial, arms with ``A`` and sends ``H`` every 100 ms; after ``--settle`` seconds
it reads ``--seconds`` of telemetry lines and reports, from the lines alone: the standard
deviation of ``p``, its dominant frequency (the largest peak of its spectrum above 0.2 Hz), the
RMS of the motor command ``(ml + mr) / 2``, and whether the board stayed ARMED. Seeds run in
parallel; each daemon paces itself on the wall clock, so a loaded machine shows as stalls
(counted by the board, printed) rather than as other figures.

Usage: ``python bench/realistic_pty.py [--profile realistic] [--seeds 1 2 3 4 5] [--seconds 60]``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import serial

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _installed import banner, esp32emu_command
from _spectrum import dominant_hz


def one_seed(profile: str, seed: int, settle: float, seconds: float, out: dict[int, dict[str, object]]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        sock = str(Path(tmp) / "ctl.sock")
        cmd = [*esp32emu_command(), "--pty", "--profile", profile, "--seed", str(seed), "--control", sock,
               "--exit-with-parent"]  # fmt: skip
        daemon = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        try:
            assert daemon.stdout is not None
            port = daemon.stdout.readline().strip()
            link = serial.Serial(port, 115200, timeout=0.05)
            lines: list[dict[str, object]] = []
            buf = b""
            armed_at: float | None = None
            next_hb = time.monotonic()
            while armed_at is None or time.monotonic() - armed_at < settle + seconds:
                now = time.monotonic()
                if now >= next_hb:  # a Jetson: heartbeat, and arm until the board says ARMED
                    link.write(b"H\n" if armed_at is not None else b"H\nA\n")
                    next_hb += 0.1
                buf += link.read(4096)
                *whole, buf = buf.split(b"\n")
                for raw in whole:
                    try:
                        msg = json.loads(raw)
                    except ValueError:
                        continue
                    if not isinstance(msg, dict) or "p" not in msg:
                        continue
                    if armed_at is None and msg.get("st") == "ARMED":
                        armed_at = now
                    if armed_at is not None and now - armed_at >= settle:
                        lines.append(msg)
            link.close()
            p = [float(m["p"]) for m in lines]
            motor = [0.5 * (float(m["ml"]) + float(m["mr"])) for m in lines]
            span = (float(lines[-1]["t"]) - float(lines[0]["t"])) / 1000.0
            rate = (len(lines) - 1) / span
            out[seed] = {
                "lines": len(lines),
                "p_std": float(np.std(p)),
                "p_mean": float(np.mean(p)),
                "hz": dominant_hz(p, rate),
                "motor_rms": math.sqrt(sum(m * m for m in motor) / len(motor)),
                "armed": all(m["st"] == "ARMED" for m in lines),
                "stalls": json.loads(subprocess.run(
                    [*esp32emu_command(), "ctl", "--control", sock, "state"], capture_output=True, text=True,
                ).stdout or "{}").get("stalls", {}),
            }  # fmt: skip
        finally:
            daemon.terminate()
            daemon.wait(10)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profile", default="realistic")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    p.add_argument("--settle", type=float, default=5.0)
    p.add_argument("--seconds", type=float, default=60.0)
    args = p.parse_args()
    banner()
    results: dict[int, dict[str, object]] = {}
    threads = [threading.Thread(target=one_seed, args=(args.profile, s, args.settle, args.seconds, results))
               for s in args.seeds]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for seed in args.seeds:
        r = results.get(seed)
        if r is None:
            print(f"seed {seed}: no result")
            continue
        print(f"{args.profile} seed {seed}: {r['lines']} lines, p mean {r['p_mean']:.2f} std {r['p_std']:.3f} deg, "
              f"dominant {r['hz']:.2f} Hz, motor RMS {r['motor_rms']:.1f}, armed throughout {r['armed']}, "
              f"stalls {r['stalls']}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
