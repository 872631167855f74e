"""By hand, as root: the board on a disk that fills up under ``--record`` and ``--log``.

    sudo .venv/bin/python -m stress.disk_full --seconds 60 [--format mcap]

Mounts a tmpfs of ``--size`` (default 2 MiB) with ``--prefill`` of it taken by a filler file
(so it fills within seconds: the recording stops some 20 s in and the disk stays full), starts
a detached daemon with ``--record`` and ``--log`` on it and an RFC 2217 endpoint, and for
``--seconds`` reads the pty like a C termios program (no flush, every byte) while an RFC 2217
client flips its baud every 0.5 s (each flip is a line for the log). The recording fills the
disk and stops with ``ENOSPC``; the log's next line does not fit and the log stops too; the
board must not notice.

Measured, for the run on the full disk and for a reference run of the same length in the same
invocation on a roomy tmpfs (the same client, the same daemon flags): telemetry lines per
second, the largest wall-clock gap between two lines, how many gaps exceed 100 ms, and whether
the board times ``t`` step by exactly 20 ms (no line lost). Then the recording is read back.
Exit status 0: the daemon served throughout, both files stopped with ``ENOSPC``, 0 gaps over
100 ms, no line lost, and the recording reads back up to the stop.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from esp32emu.control.client import ControlClient
from esp32emu.errors import ControlError
from esp32emu.record import read_recording
from stress._common import print_table

GAP_LIMIT_S = 0.100


class _Mount:
    """A tmpfs of ``size`` bytes at a fresh directory, ``prefill`` bytes of it taken."""

    def __init__(self, size: int, prefill: int) -> None:
        self.path = Path(tempfile.mkdtemp(prefix="esp32emu-disk-"))
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(self.path)], check=True)
        if prefill:
            (self.path / "filler").write_bytes(b"\0" * prefill)

    def close(self) -> None:
        subprocess.run(["umount", str(self.path)], check=True)
        self.path.rmdir()


class _Daemon:
    """``PORT=$(esp32emu --pty --rfc2217 127.0.0.1:0 --record R --log L | head -2)``: detached."""

    def __init__(self, workdir: Path, record: Path, log: Path) -> None:
        self.control = workdir / "c.sock"
        cmd = [sys.executable, "-m", "esp32emu", "--pty", "--rfc2217", "127.0.0.1:0", "--control", str(self.control),
               "--record", str(record), "--log", str(log)]  # fmt: skip
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        assert proc.stdout is not None
        self.port = proc.stdout.readline().decode().strip()
        self.rfc2217 = proc.stdout.readline().decode().strip()
        proc.stdout.close()  # the daemon detaches
        proc.wait(timeout=30)
        self.pid = self._pid(log)

    def _pid(self, log: Path) -> int:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            text = log.read_text(errors="replace") if log.exists() else ""
            if "(pid " in text:
                return int(text.split("(pid ")[1].split(")")[0])
            time.sleep(0.05)
        raise RuntimeError(f"no 'detached' line in {log}")

    def state(self) -> dict[str, Any]:
        with ControlClient(str(self.control)) as c:
            state: dict[str, Any] = c.request("state")["state"]
            return state

    def alive(self) -> bool:
        return os.path.exists(f"/proc/{self.pid}")

    def shutdown(self) -> None:
        with contextlib.suppress(ControlError), ControlClient(str(self.control)) as c:
            c.request("shutdown")
        deadline = time.monotonic() + 20
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.alive():
            os.kill(self.pid, 9)


def _flip_baud(url: str, stop: threading.Event) -> None:
    """An RFC 2217 client that switches between a wrong baud and the right one every 0.5 s."""
    import serial

    with serial.serial_for_url(url, baudrate=115200, timeout=0.1) as port:
        wrong = False
        while not stop.wait(0.5):
            wrong = not wrong
            port.baudrate = 9600 if wrong else 115200


def _read_port(port: str, seconds: float) -> tuple[list[float], list[int], int]:
    """Arrival times (monotonic s) and board times of the telemetry lines read for ``seconds``,
    and how many lines were not JSON (torn)."""
    fd = os.open(port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    arrivals: list[float] = []
    ts: list[int] = []
    torn = 0
    buf = b""
    end = time.monotonic() + seconds
    try:
        while (left := end - time.monotonic()) > 0:
            if not select.select([fd], [], [], min(left, 0.05))[0]:
                continue
            buf += os.read(fd, 65536)
            now = time.monotonic()
            *lines, buf = buf.split(b"\n")
            for raw in lines:
                line = raw.strip()
                if not line.startswith(b'{"t":'):
                    torn += not line.startswith(b"{") and bool(line)
                    continue
                try:
                    ts.append(json.loads(line)["t"])
                except ValueError:
                    torn += 1
                    continue
                arrivals.append(now)
    finally:
        os.close(fd)
    return arrivals, ts, torn


def _measure(workdir: Path, disk: Path, seconds: float, suffix: str) -> dict[str, Any]:
    record, log = disk / f"run{suffix}", disk / "daemon.log"
    daemon = _Daemon(workdir, record, log)
    stop = threading.Event()
    flipper = threading.Thread(target=_flip_baud, args=(daemon.rfc2217, stop), daemon=True)
    flipper.start()
    try:
        arrivals, ts, torn = _read_port(daemon.port, seconds)
        served = daemon.alive()
        files = daemon.state()["files"]
    finally:
        stop.set()
        flipper.join(5)
        daemon.shutdown()
    gaps = [b - a for a, b in itertools.pairwise(arrivals)]
    steps = {b - a for a, b in itertools.pairwise(ts)}
    elapsed = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else 0.0
    warnings: list[str] = []
    recs = list(read_recording(record, warn=warnings.append))
    last_ts = max((r.ts for r in recs), default=0)
    return {
        "telemetry lines": len(ts),
        "lines per second": round((len(ts) - 1) / elapsed, 2) if elapsed else 0.0,
        "largest gap ms": round(max(gaps, default=0.0) * 1000, 1),
        f"gaps > {GAP_LIMIT_S * 1000:.0f} ms": sum(g > GAP_LIMIT_S for g in gaps),
        "board t steps (ms)": sorted(steps),
        "torn lines": torn,
        "daemon served throughout": served,
        "record": f"{files['record']['state']} {files['record']['error'] or ''}".strip(),
        "log": f"{files['log']['state']} {files['log']['error'] or ''}".strip(),
        "record stopped at (emulator ms)": files["record"].get("stopped_at_ms"),
        "log stopped at (emulator ms)": files["log"].get("stopped_at_ms"),
        "records read back": len(recs),
        "last record read back (emulator ms)": last_ts,
        "read-back warning": warnings[0].split(": ", 1)[1] if warnings else "none",
        "_files": files,
        "_last_ts": last_ts,
        "_steps": steps,
        "_gaps_over": sum(g > GAP_LIMIT_S for g in gaps),
    }


def run(seconds: float, size: int, prefill: int, suffix: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The reference run (a roomy disk), then the full one; returns both results."""
    workdir = Path(tempfile.mkdtemp(prefix="esp32emu-diskfull-"))
    try:
        roomy = _Mount(256 << 20, 0)
        try:
            reference = _measure(workdir, roomy.path, seconds, suffix)
        finally:
            roomy.close()
        full = _Mount(size, prefill)
        try:
            measured = _measure(workdir, full.path, seconds, suffix)
        finally:
            full.close()
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return reference, measured


def _size(text: str) -> int:
    units = {"k": 1 << 10, "m": 1 << 20}
    return int(float(text[:-1]) * units[text[-1].lower()]) if text[-1].lower() in units else int(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0, help="length of each run (default: %(default)s)")
    p.add_argument("--size", type=_size, default="2m", help="the full tmpfs (default: %(default)s)")
    p.add_argument("--prefill", type=_size, help="taken by a filler file (default: 1.5m; 1.95m for mcap, "
                   "which is compressed and fills a disk some 10 times slower)")  # fmt: skip
    p.add_argument("--format", choices=["jsonl", "mcap"], default="jsonl")
    args = p.parse_args(argv)
    if args.prefill is None:
        args.prefill = _size("1.95m" if args.format == "mcap" else "1.5m")
    if os.geteuid() != 0:
        print("stress.disk_full mounts tmpfs filesystems: run it as root", file=sys.stderr)
        return 2
    reference, measured = run(args.seconds, args.size, args.prefill, f".{args.format}")
    print_table(f"reference: {args.seconds:g} s, --record and --log on a roomy tmpfs", reference)
    print_table(f"disk full: {args.seconds:g} s on a {args.size >> 10} KiB tmpfs, {args.prefill >> 10} KiB prefilled",
                measured)  # fmt: skip
    files = measured["_files"]
    enospc = "No space left on device (ENOSPC)"
    ok = (
        measured["daemon served throughout"]
        and measured["_gaps_over"] == 0
        and measured["_steps"] == {20}
        and measured["torn lines"] == 0
        and files["record"]["error"] == enospc
        and files["log"]["error"] == enospc
        and measured["records read back"] > 0
        and measured["_last_ts"] <= files["record"]["stopped_at_ms"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
