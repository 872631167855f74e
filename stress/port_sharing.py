"""By hand: a client opening the port with another opener beside it, and exclusive claims.

    .venv/bin/python -m stress.port_sharing --cycles 1000 --seed 1
    .venv/bin/python -m stress.port_sharing --cycles 0 --claims 20 --user nobody --python /usr/bin/python3

Beside (``--cycles``): each cycle a client A opens the port as a C program does (no flush) while
something else opens it beside A, picked from a seeded random source: ``stty -F PORT 115200``
started just before A's open or run just after it, or a second descriptor opened and closed
right after A's open or around it (open, A opens, close). A then reads; the cycle fails unless
A reads at least 20 whole lines within 10 s. Then A closes, and the next cycle starts after a
gap of 0, 1, 5 or 20 ms. Reports failures, torn lines, how long A waited for its first line and
its 20th (median and worst: figures of this machine, not an oracle), the bytes already waiting
at A's open by the gap before it (a reopen within a millisecond of a close may find the last
session's tail), and the daemon's fds before and after.

Claims (``--claims``, root only): the daemon runs as ``--user`` (its pty is that user's, as a
user's daemon would have it; ``--python`` must be an interpreter the user can run). Each
session is a libserial-like C client running as that user (open, ``TIOCEXCL``, write a line,
read, close without releasing the claim). While it holds the port, a second opener (``stty -F``
as the user) must be refused (EBUSY); after it exited the next opener is started at once
(counted: a real port drops the claim at the close, the daemon when it has seen the port
unused) and, if refused, again once ``ctl state`` says nobody is connected: that one must get
in. Each session also counts whether a claimant that closes and at once reopens the port (a
reconnect) is refused. Needs cc. Exit status 0 when every cycle and every session held.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from stress._rig import Rig, raw_open, whole_lines

GAPS_MS = (0.0, 1.0, 5.0, 20.0)
BESIDE = ("stty-before", "stty-after", "fd-after", "fd-around")
LINES = 20
READ_WAIT_S = 10.0
C_SOURCE = Path(__file__).resolve().parent.parent / "tests" / "clients" / "termios_client.c"


@dataclass
class Report:
    cycles: int = 0
    failures: int = 0
    failed: list[str] = field(default_factory=list)
    torn_lines: int = 0
    #: Cycles by what opened the port beside A, and the failed ones.
    tried: dict[str, int] = field(default_factory=dict)
    by_beside: dict[str, int] = field(default_factory=dict)
    first_line_ms: list[float] = field(default_factory=list)
    lines_ms: list[float] = field(default_factory=list)
    #: Cycles whose A found bytes waiting at its open, by the gap before it.
    stale_by_gap: dict[str, int] = field(default_factory=dict)
    fds: list[int] = field(default_factory=list)
    claims: int = 0
    refused_while_claimed: int = 0
    #: Sessions whose next opener, started as soon as the claimant had exited, got in.
    next_opener_in_at_once: int = 0
    #: Sessions whose next opener got in once the daemon reported the port unused.
    next_opener_in: int = 0
    #: Sessions whose claimant, closing and at once reopening the port, was refused.
    own_reopen_refused: int = 0
    claim_errors: list[str] = field(default_factory=list)

    def ok(self) -> bool:
        return (
            self.failures == 0
            and self.torn_lines == 0
            and self.refused_while_claimed == self.claims
            and self.next_opener_in == self.claims
        )

    def figures(self) -> dict[str, object]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("first_line_ms", "lines_ms")}
        for name in ("first_line_ms", "lines_ms"):
            values = getattr(self, name)
            if values:
                out[name] = {"median": round(statistics.median(values), 1), "max": round(max(values), 1)}
        return out


def _read_lines(fd: int, opened: float) -> tuple[list[bytes], int, float | None, float | None]:
    """(whole lines, torn ones, ms to the first, ms to the LINES-th) read from ``fd``."""
    data = b""
    first = done = None
    deadline = opened + READ_WAIT_S
    while (left := deadline - time.monotonic()) > 0:
        if not select.select([fd], [], [], left)[0]:
            continue
        try:
            data += os.read(fd, 65536)
        except BlockingIOError:
            continue
        count = data.count(b"\n")
        if count and first is None:
            first = (time.monotonic() - opened) * 1000.0
        if count >= LINES + 1:  # the first may be the tail of a line written before the open
            done = (time.monotonic() - opened) * 1000.0
            break
    got, torn = whole_lines(data)
    return got, torn, first, done


def _open_beside(port: str, how: str, stty: str) -> tuple[int, int]:
    """Open A the way ``how`` says, with the other opener beside it; (A's fd, bytes waiting at its open)."""
    if how == "stty-before":
        other = subprocess.Popen([stty, "-F", port, "115200"])
        opened = raw_open(port)
        other.wait(timeout=30)
    elif how == "stty-after":
        opened = raw_open(port)
        subprocess.run([stty, "-F", port, "115200"], check=True, timeout=30)
    elif how == "fd-after":
        opened = raw_open(port)
        os.close(os.open(port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK))
    else:
        beside = os.open(port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        opened = raw_open(port)
        os.close(beside)
    return opened


def beside(rep: Report, rig: Rig, cycles: int, seed: int) -> None:
    rng = random.Random(seed)
    stty = shutil.which("stty") or "stty"
    prev_gap = 1000.0
    rep.fds.append(rig.fds())
    for i in range(cycles):
        how = rng.choice(BESIDE)
        gap = rng.choice(GAPS_MS)
        opened = time.monotonic()
        fd, waiting = _open_beside(rig.port, how, stty)
        try:
            got, torn, first, done = _read_lines(fd, opened)
        finally:
            os.close(fd)
        rep.cycles += 1
        rep.tried[how] = rep.tried.get(how, 0) + 1
        rep.torn_lines += torn
        if waiting:
            key = f"after_{prev_gap:g}ms"
            rep.stale_by_gap[key] = rep.stale_by_gap.get(key, 0) + 1
        if done is None:
            rep.failures += 1
            rep.by_beside[how] = rep.by_beside.get(how, 0) + 1
            rep.failed.append(f"cycle {i} ({how}): {len(got)} lines in {READ_WAIT_S:g} s")
        else:
            rep.lines_ms.append(done)
        if first is not None:
            rep.first_line_ms.append(first)
        time.sleep(gap / 1000.0)
        prev_gap = gap
    rep.fds.append(rig.fds())


def _client_for(user: str) -> tuple[str, str]:
    """The C termios client compiled where ``user`` may run it; (binary, its directory)."""
    where = tempfile.mkdtemp(prefix="esp32emu-claims-")
    os.chmod(where, 0o755)
    binary = os.path.join(where, "termios_client")
    subprocess.run([shutil.which("cc") or "gcc", "-O1", "-o", binary, str(C_SOURCE)], check=True, timeout=120)
    os.chmod(binary, 0o755)
    return binary, where


def _until_unused(rig: Rig, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while rig.state()["serial"]["connected"] and time.monotonic() < deadline:
        time.sleep(0.005)


def claims(rep: Report, rig: Rig, sessions: int, user: str) -> None:
    client, where = _client_for(user)
    import pwd

    entry = pwd.getpwnam(user)
    as_user = ["setpriv", f"--reuid={entry.pw_uid}", f"--regid={entry.pw_gid}", "--clear-groups"]
    stty = shutil.which("stty") or "stty"
    try:
        for i in range(sessions):
            rep.claims += 1
            before = rig.state()["serial"]["rx_bytes"]
            holder = subprocess.Popen(
                [*as_user, client, rig.port, "115200", "excl", "w:H", "r:800"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            )  # fmt: skip
            deadline = time.monotonic() + 30
            while rig.state()["serial"]["rx_bytes"] <= before and time.monotonic() < deadline:
                time.sleep(0.01)  # it has claimed the port once its H reached the board
            second = subprocess.run([*as_user, stty, "-F", rig.port], capture_output=True, text=True, timeout=30)
            if second.returncode != 0 and "busy" in second.stderr.lower():
                rep.refused_while_claimed += 1
            out, err = holder.communicate(timeout=60)
            if holder.returncode != 0 or not whole_lines(out)[0]:
                rep.claim_errors.append(f"session {i}: the claiming client: rc {holder.returncode} {err!r}")
            nxt = subprocess.run([*as_user, stty, "-F", rig.port], capture_output=True, text=True, timeout=30)
            rep.next_opener_in_at_once += nxt.returncode == 0
            _until_unused(rig)
            nxt = subprocess.run([*as_user, stty, "-F", rig.port], capture_output=True, text=True, timeout=30)
            if nxt.returncode == 0:
                rep.next_opener_in += 1
            else:
                rep.claim_errors.append(f"session {i}: the next opener: {nxt.stderr.strip()}")
            own = subprocess.run(
                [*as_user, client, rig.port, "115200", "excl", "r:100", "reopen", "r:100"],
                capture_output=True, text=True, timeout=60,
            )  # fmt: skip
            rep.own_reopen_refused += own.returncode != 0 and "busy" in own.stderr.lower()
            _until_unused(rig)
    finally:
        shutil.rmtree(where, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--claims", type=int, default=0, help="exclusive-claim sessions (root only)")
    ap.add_argument("--user", default="nobody", help="who runs the daemon and the clients of --claims")
    ap.add_argument("--python", default=sys.executable, help="an interpreter --user can run (with --claims)")
    args = ap.parse_args()
    t0 = time.monotonic()
    rep = Report()
    if args.cycles:
        rig = Rig(seed=args.seed)
        try:
            rig.wait_ready()
            beside(rep, rig, args.cycles, args.seed)
        finally:
            rig.stop()
    if args.claims:
        rig = Rig(seed=args.seed, user=args.user, python=args.python)
        try:
            rig.wait_ready()
            claims(rep, rig, args.claims, args.user)
        finally:
            rig.stop()
    print(json.dumps(rep.figures(), indent=1))
    print(f"{rep.cycles} cycles, {rep.claims} claims in {time.monotonic() - t0:.1f} s: {'OK' if rep.ok() else 'FAIL'}")
    raise SystemExit(0 if rep.ok() else 1)


if __name__ == "__main__":
    main()
