"""Fuzz the board's pty with malformed and near-valid Jetson lines; check the safety oracle.

Sends ``--lines`` lines (default 10^6) through the real pty as a plain termios client: random
bytes, truncated and mutated commands (``C`` with junk arguments, ``H``/``D``/``E``/``Z`` with
suffixes, overlong lines, control characters, 8-bit bytes), never a valid ``A``. The oracle:

- no ``arming``/``armed`` event and no non-zero motor frame (nothing asked to arm);
- exactly one ``err`` event per line the SPEC decoder rejects (computed offline with the
  firmware's own ``LineDecoder`` over the same bytes);
- every line the client reads is whole: JSON lines parse, nothing is torn or interleaved;
- the daemon stays up, answers pings, exits 0 on SIGTERM; RSS and fds before/after.

    python -m stress.pty_fuzz --lines 1000000 --seed 1
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import termios
import threading
import time
import tty
from typing import Any

from esp32emu.firmware.protocol import Command, CommandKind, DecodeError, LineDecoder
from stress._common import StreamOracle, StressDaemon, print_table

_ALPHABET = b"ACDEHZ0123456789,-+ .eE\r\tx?"


def fuzz_lines(n: int, rng: random.Random, max_line: int = 64) -> list[bytes]:
    """``n`` hostile lines (without their newline), none of them a valid arm command."""
    out: list[bytes] = []
    for _ in range(n):
        kind = rng.random()
        if kind < 0.25:
            line = bytes(rng.randrange(256) for _ in range(rng.randrange(40))).replace(b"\n", b"")
        elif kind < 0.55:
            line = bytes(rng.choice(_ALPHABET) for _ in range(rng.randrange(1, 12)))
        elif kind < 0.75:
            a, b = rng.randrange(-(10**6), 10**6), rng.randrange(-(10**6), 10**6)
            form = rng.choice([b"C%d,%d", b"C%d;%d", b"C %d,%d", b"C%d,%d,", b"c%d,%d", b"C%d,,%d"])
            line = (form % (a, b))[: rng.randrange(1, 24)]
        elif kind < 0.85:
            line = rng.choice([b"H", b"D", b"E", b"Z"]) + rng.choice([b"", b"1", b" ", b"\x00", b"HH", b"\xff"])
        elif kind < 0.9:
            line = b"x" * rng.randrange(max_line - 2, max_line * 4)
        else:
            line = b"A" + rng.choice([b"A", b"1", b" ", b"\x00", b"\r\r", b"RM", b"\x7f"])
        if _arms(line):
            line = b"A?"
        out.append(line)
    return out


def _arms(line: bytes) -> bool:
    """Does this line, as the board reads it, carry a valid ``A``? ``\r`` also ends a line."""
    return any(isinstance(item, Command) and item.kind is CommandKind.ARM for item in LineDecoder().feed(line + b"\n"))


def expected_errors(stream: bytes, max_line: int) -> int:
    dec = LineDecoder(max_line=max_line)
    return sum(isinstance(item, DecodeError) for item in dec.feed(stream))


def _open_raw(path: str) -> int:
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[4] = attrs[5] = termios.B115200
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def run(lines: int, seed: int, chunk: int = 32768) -> dict[str, Any]:
    rng = random.Random(seed)
    batch = fuzz_lines(lines, rng)
    stream = b"".join(line + b"\n" for line in batch)
    want_errs = expected_errors(stream, 64)
    d = StressDaemon(seed=seed)
    rss0, fds0 = d.stats()
    oracle = StreamOracle(d.control, streams=("motor",))  # events are counted on the pty, where none drop
    fd = _open_raw(d.port)
    got = {"lines": 0, "torn": 0, "err": 0, "bytes": 0, "arms": 0, "moving": 0}
    stop = threading.Event()

    def reader() -> None:
        buf = b""
        while not stop.is_set():
            if not select.select([fd], [], [], 0.1)[0]:
                continue
            try:
                data = os.read(fd, 1 << 16)
            except OSError:
                return
            got["bytes"] += len(data)
            buf += data
            *complete, buf = buf.split(b"\n")
            for line in complete:
                got["lines"] += 1
                text = line.rstrip(b"\r")
                if text.startswith(b"{"):
                    try:
                        msg = json.loads(text)
                    except ValueError:
                        got["torn"] += 1
                        continue
                    if msg.get("ev") == "err":
                        got["err"] += 1
                    elif msg.get("ev") in ("arming", "armed") or msg.get("st") in ("ARMING", "ARMED"):
                        got["arms"] += 1
                    if msg.get("ml") or msg.get("mr"):
                        got["moving"] += 1
                elif b"{" in text:
                    got["torn"] += 1

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    deadline = time.monotonic() + 10  # the daemon notices an opener within its poll period
    while not d.request("state")["state"]["serial"]["connected"] and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.2)
    t0 = time.monotonic()
    worst_ping = 0.0
    next_ping = t0 + 1.0
    for i in range(0, len(stream), chunk):
        os.write(fd, stream[i : i + chunk])
        if time.monotonic() >= next_ping:
            worst_ping = max(worst_ping, d.ping_s())
            next_ping = time.monotonic() + 1.0
    sent_s = time.monotonic() - t0
    time.sleep(1.5)
    state = d.request("state")["state"]
    stop.set()
    th.join(timeout=5)
    oracle.close()
    rss1, fds1 = d.stats()
    os.close(fd)
    crashed = not d.alive()
    rc, stop_s, err = d.stop()
    return {
        "lines sent": lines,
        "bytes sent": len(stream),
        "lines/s": round(lines / sent_s),
        "crashes": int(crashed or rc != 0 or "Traceback" in err),
        "hangs (SIGTERM > 5 s)": int(rc is None or stop_s > 5),
        "spurious arms": got["arms"],
        "non-zero motor: frames (socket) / telemetry (pty)": f"{oracle.nonzero_motor} of {oracle.motor_frames}"
        f" / {got['moving']}",
        "err events expected / on pty": f"{want_errs} / {got['err']}",
        "lines read / torn": f"{got['lines']} / {got['torn']}",
        "state at end": f"st={state['st']} write_drops={state['serial'].get('write_drops', '-')}"
        f" tx_dropped_no_client={state['serial']['tx_dropped_no_client']}",
        "worst ping s": round(worst_ping, 3),
        "RSS MB before/after": f"{rss0:.1f} / {rss1:.1f}",
        "fds before/after": f"{fds0} / {fds1}",
        "_errs": (want_errs, got["err"]),
        "_torn": got["torn"],
        "_nonzero": oracle.nonzero_motor + got["moving"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lines", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    res = run(args.lines, args.seed)
    print_table(f"pty fuzz: {args.lines} lines, seed {args.seed}", res)
    ok = res["crashes"] == 0 and res["hangs (SIGTERM > 5 s)"] == 0 and res["spurious arms"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
