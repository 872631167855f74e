"""Soak: the board at full rate for ``--minutes`` with a Jetson-like client; RSS, fds, lost lines.

A plain termios client reads the pty continuously and sends a heartbeat every 100 ms, while
a control-socket client polls ``state`` and a subscriber follows the telemetry stream. Every
minute (and at the end) the daemon's RSS and open fds are printed. Lost telemetry lines are
counted from gaps in the ``t`` field (the board stamps each line with its ms clock, at
``telemetry.hz``); torn lines are lines that start a JSON object and do not parse.

    python -m stress.soak --minutes 15
"""

from __future__ import annotations

import argparse
import json
import os
import select
import threading
import time
from typing import Any

from stress._common import StressDaemon, print_table
from stress.pty_fuzz import _open_raw


def run(minutes: float, seed: int) -> dict[str, Any]:
    d = StressDaemon(seed=seed)
    hz = int(d.request("profile")["profile"]["telemetry"]["hz"])
    period_ms = 1000 // hz
    rss0, fds0 = d.stats()
    fd = _open_raw(d.port)
    got = {"telemetry": 0, "lost": 0, "torn": 0, "other": 0}
    stop = threading.Event()

    def reader() -> None:
        buf = b""
        last_t: int | None = None
        next_beat = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                os.write(fd, b"H\n")
                next_beat = now + 0.1
            if not select.select([fd], [], [], 0.05)[0]:
                continue
            buf += os.read(fd, 1 << 16)
            *lines, buf = buf.split(b"\n")
            for line in lines:
                text = line.rstrip(b"\r")
                if not text.startswith(b"{"):
                    got["other"] += 1
                    continue
                try:
                    msg = json.loads(text)
                except ValueError:
                    got["torn"] += 1
                    continue
                if "st" in msg and "t" in msg:
                    got["telemetry"] += 1
                    t = int(msg["t"])
                    if last_t is not None and t - last_t > period_ms * 1.5:
                        got["lost"] += round((t - last_t) / period_ms) - 1
                    last_t = t

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    samples: list[str] = []
    t0 = time.monotonic()
    end = t0 + minutes * 60
    next_sample = t0 + 60
    worst_ping = 0.0
    while time.monotonic() < end:
        time.sleep(min(1.0, max(0.0, end - time.monotonic())))
        worst_ping = max(worst_ping, d.ping_s())
        d.request("state")
        if time.monotonic() >= next_sample:
            rss, fds = d.stats()
            line = f"minute {len(samples) + 1}: RSS {rss:.1f} MB, fds {fds}, "
            line += f"telemetry {got['telemetry']}, lost {got['lost']}"
            print(line, flush=True)
            samples.append(line)
            next_sample += 60
    stop.set()
    th.join(timeout=5)
    rss1, fds1 = d.stats()
    state = d.request("state")["state"]
    os.close(fd)
    crashed = not d.alive()
    rc, stop_s, err = d.stop()
    expected = int(minutes * 60 * hz)
    return {
        "minutes": minutes,
        "telemetry lines read (about expected)": f"{got['telemetry']} (~{expected})",
        "lost telemetry lines (gaps in t)": got["lost"],
        "torn lines": got["torn"],
        "board tx_overflow_lines": state["serial"]["tx_overflow_lines"],
        "crashes": int(crashed or rc != 0 or "Traceback" in err),
        "hangs (SIGTERM > 5 s)": int(rc is None or stop_s > 5),
        "worst ping s": round(worst_ping, 3),
        "RSS MB before/after": f"{rss0:.1f} / {rss1:.1f}",
        "fds before/after": f"{fds0} / {fds1}",
        "_lost": got["lost"],
        "_torn": got["torn"],
        "_expected": expected,
        "_telemetry": got["telemetry"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=15.0)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    res = run(args.minutes, args.seed)
    print_table(f"soak: {args.minutes} minutes, seed {args.seed}", res)
    ok = res["crashes"] == 0 and res["hangs (SIGTERM > 5 s)"] == 0 and res["torn lines"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
