"""By hand: a raw client reading 512 B every 100 ms for 30 s, with exact line accounting.

    .venv/bin/python -m stress.slow_reader --seconds 30 [--pace]

The board prints ~8 KB/s of telemetry; the client takes ~5 KB/s at most, and the port's
queue fills. Board output must then be lost by whole lines, counted. At the end the test
stops the board's output (fault ``serial_drop`` on ``tx``), drains the client, and checks

    lines released to the client == whole lines received + lines dropped (``tx_stall_lines``)

with 0 torn lines. With ``--pace`` the CH343 pacing runs too; lines its TX buffer had no
room for are counted separately (``tx_overflow_lines - tx_stall_lines``).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import time
from dataclasses import dataclass

from stress._rig import Rig, raw_open, whole_lines


@dataclass
class Report:
    seconds: float
    released: int
    received: int
    torn: int
    stall_dropped: int
    pace_dropped: int
    bytes_received: int

    def ok(self) -> bool:
        return self.torn == 0 and self.released == self.received + self.stall_dropped


def _paced_profile(rig_dir: str) -> str:
    path = os.path.join(rig_dir, "paced.toml")
    with open(path, "w") as fh:
        fh.write('name = "paced"\nversion = 1\nextends = "esp32s3-balance"\n[serial]\npace = true\n')
    return path


def run(
    seconds: float, *, pace: bool = False, chunk: int = 512, every_s: float = 0.1, quiet_s: float = 1.0, seed: int = 1
) -> Report:
    import tempfile

    args: list[str] = []
    if pace:
        args = ["--profile", _paced_profile(tempfile.mkdtemp(prefix="esp32emu-paced-"))]
    rig = Rig(*args, seed=seed)
    try:
        rig.wait_ready()
        before = rig.state()["serial"]
        fd, _ = raw_open(rig.port)
        data = bytearray()
        try:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if select.select([fd], [], [], every_s)[0]:
                    data += os.read(fd, chunk)
                time.sleep(every_s)
            rig.request("fault", name="serial_drop", params={"direction": "tx", "rate": 1.0})
            quiet_since = time.monotonic()
            while time.monotonic() - quiet_since < quiet_s:  # drain: read fast until nothing comes
                if select.select([fd], [], [], 0.1)[0]:
                    got = os.read(fd, 65536)
                    if got:
                        data += got
                        quiet_since = time.monotonic()
            after = rig.state()["serial"]
        finally:
            os.close(fd)
        lines, torn = whole_lines(bytes(data))
        stall = after["tx_stall_lines"] - before["tx_stall_lines"]
        overflow = after["tx_overflow_lines"] - before["tx_overflow_lines"]
        return Report(
            seconds=seconds,
            released=after["tx_lines"] - before["tx_lines"],
            received=len(lines),
            torn=torn,
            stall_dropped=stall,
            pace_dropped=overflow - stall,
            bytes_received=len(data),
        )
    finally:
        rig.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--pace", action="store_true")
    args = ap.parse_args()
    rep = run(args.seconds, pace=args.pace)
    print(json.dumps(rep.__dict__, indent=1))
    print(
        f"released {rep.released} = received {rep.received} + dropped {rep.stall_dropped}"
        f" ({rep.released - rep.received - rep.stall_dropped:+d}), torn {rep.torn}: {'OK' if rep.ok() else 'FAIL'}"
    )
    raise SystemExit(0 if rep.ok() else 1)


if __name__ == "__main__":
    main()
