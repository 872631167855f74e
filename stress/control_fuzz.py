"""Fuzz the control socket: malformed, huge, wrongly typed, pipelined requests, clients that never read.

``--requests`` requests (default 10^5) go down one connection in pipelined batches: random
bytes, truncated JSON, deep nesting, every command with fields of wrong types and edge values
(NaN, 10^30, "²", 5,000-digit channel numbers, a ``params`` key called ``name``), plus
``--huge`` oversized requests of 2-10 MB. Meanwhile ``--stalled`` clients subscribe to every
stream and send requests but never read a byte. The oracle: exactly one reply per request, no
"internal error" reply, pings stay fast, no fault left behind, the daemon exits 0 promptly;
RSS and fds before/after.

    python -m stress.control_fuzz --requests 100000 --huge 20 --stalled 50 --seed 1
"""

from __future__ import annotations

import argparse
import contextlib
import json
import random
import socket
import time
from typing import Any

from esp32emu.control.protocol import COMMANDS
from esp32emu.faults import FAULTS
from stress._common import StressDaemon, print_table

_KEYS = ["name", "params", "channels", "up", "deg", "ns", "kind", "line", "streams", "rate", "direction"]
_ODD = [None, True, False, 0, -1, 1.5, -1e308, 1e308, 10**30, "", "x", "²", "ch5", "٣", [], {}, "software"]


def _junk(rng: random.Random, depth: int = 0) -> Any:
    r = rng.random()
    if r < 0.1 and depth < 3:
        return [_junk(rng, depth + 1) for _ in range(rng.randrange(3))]
    if r < 0.2 and depth < 3:
        return {rng.choice([*_KEYS, "5", "ch6", "²"]): _junk(rng, depth + 1) for _ in range(rng.randrange(3))}
    return rng.choice(_ODD)


def request_line(rng: random.Random) -> bytes:
    """One hostile request line (without newline, never blank); never shutdown or subscribe."""
    r = rng.random()
    if r < 0.1:
        junk = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 60))).replace(b"\n", b" ")
        return junk if junk.strip() else b"?" + junk  # a blank line is no request and gets no reply
    if r < 0.15:
        text = json.dumps(
            {"cmd": rng.choice([c for c in COMMANDS if c not in ("shutdown", "subscribe")]), "x": _junk(rng)}
        )
        return text[: rng.randrange(1, len(text) + 1)].encode()
    if r < 0.17:
        depth = rng.randrange(100, 100_000)
        return b"[" * depth + b"]" * depth
    cmd = rng.choice([c for c in COMMANDS if c not in ("shutdown", "subscribe")])
    req: dict[str, Any] = {"cmd": cmd}
    for key in rng.sample(_KEYS, rng.randrange(4)):
        req[key] = _junk(rng)
    if cmd == "fault" and rng.random() < 0.7:
        spec = rng.choice(list(FAULTS.values()))
        if spec.name in ("brownout", "hangup") and rng.random() < 0.9:
            spec = FAULTS["serial_drop"]  # keep the board mostly up, so the other requests do work
        req["name"] = spec.name
        req["params"] = {
            p.name: rng.choice([_junk(rng), p.default, str(p.default), -1, 1e9, "both"])
            for p in spec.params
            if rng.random() < 0.7
        }
        if rng.random() < 0.05:
            req["params"]["name"] = 1
    elif cmd == "rc" and rng.random() < 0.5:
        key = rng.choice(["5", "ch6", "1", "16", "17", "0", "-1", "ch", "²", "5" * 5000])
        req["channels"] = {key: rng.choice([1500, 2000, 0, 10**9, "x", 1500.0])}
    return json.dumps(req, allow_nan=True).encode()


class _Short(Exception):
    def __init__(self, got: int, why: str) -> None:
        super().__init__(f"{why} after {got} replies")
        self.got = got


def _read_replies(s: socket.socket, n: int, buf: bytearray) -> list[bytes]:
    out: list[bytes] = []
    try:
        return _read_into(s, n, buf, out)
    except (ConnectionError, TimeoutError) as exc:
        raise _Short(len(out), type(exc).__name__) from None


def _read_into(s: socket.socket, n: int, buf: bytearray, out: list[bytes]) -> list[bytes]:
    while len(out) < n:
        nl = buf.find(b"\n")
        if nl >= 0:
            out.append(bytes(buf[:nl]))
            del buf[: nl + 1]
            continue
        chunk = s.recv(1 << 20)
        if not chunk:
            raise ConnectionError(f"closed after {len(out)} of {n} replies")
        buf += chunk
    return out


def run(requests: int, huge: int, stalled: int, seed: int, batch: int = 200, pipeline: int = 20000) -> dict[str, Any]:
    rng = random.Random(seed)
    d = StressDaemon(seed=seed)
    rss0, fds0 = d.stats()
    stalls = []
    for _ in range(stalled):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(d.control)
        s.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            s.send(b'{"cmd":"subscribe"}\n' + b'{"cmd":"state"}\n' * 2000)
        stalls.append(s)
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    conn.settimeout(300)  # a 10 MB request on a loaded machine
    conn.connect(d.control)
    buf = bytearray()
    counts = {"sent": 0, "replies": 0, "ok": 0, "refused": 0, "internal": 0, "unparsable": 0, "mismatch": 0}
    huge_at = set(rng.sample(range(max(1, requests // batch)), min(huge, max(1, requests // batch))))
    worst_ping = 0.0
    t0 = time.monotonic()
    done = 0
    round_no = 0
    while done < requests:
        n = min(batch, requests - done)
        lines = [request_line(rng) for _ in range(n)]
        if round_no in huge_at:
            lines[0] = b'{"cmd":"ping","pad":"' + b"x" * rng.randrange(2 << 20, 10 << 20) + b'"}'
        conn.sendall(b"\n".join(lines) + b"\n")
        try:
            replies = _read_replies(conn, n, buf)
        except _Short as exc:
            counts["mismatch"] += 1
            with open("/tmp/control_fuzz_failed_batch.txt", "wb") as fh:
                fh.write(b"\n".join(lines) + b"\n")
            for j in range(max(0, exc.got - 3), exc.got + 1):
                print(f"  reply stream broke: {exc}; request {j} of the batch: {lines[j][:300]!r}")
            break
        counts["sent"] += n
        for raw in replies:
            counts["replies"] += 1
            try:
                msg = json.loads(raw)
            except ValueError:
                counts["unparsable"] += 1
                continue
            if msg.get("ok"):
                counts["ok"] += 1
            else:
                counts["refused"] += 1
                if "internal error" in str(msg.get("error")):
                    counts["internal"] += 1
                    if counts["internal"] <= 5:
                        print(f"  internal error: {msg['error'][:200]}")
        done += n
        round_no += 1
        if round_no % 20 == 0:
            worst_ping = max(worst_ping, d.ping_s())
            if not d.alive():
                break
    took = time.monotonic() - t0
    # Pipelined pings on a fresh connection, read while sending (one reply each, in order)
    pipe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    pipe.settimeout(60)
    pipe.connect(d.control)
    t1 = time.monotonic()
    pipe.sendall(b'{"cmd":"ping"}\n' * pipeline)
    pongs = _read_replies(pipe, pipeline, bytearray())
    pipeline_s = time.monotonic() - t1
    pipe.close()
    pongs_ok = sum(p == b'{"ok":true,"pong":true}' for p in pongs)
    worst_ping = max(worst_ping, d.ping_s())
    clear = [d.request("clear", name=name) for name in list(d.request("state")["state"]["faults"])]
    left = d.request("state")["state"]["faults"]
    rss1, fds1 = d.stats()
    for s in stalls:
        s.close()
    conn.close()
    crashed = not d.alive()
    rc, stop_s, err = d.stop()
    return {
        "requests sent / replies": f"{counts['sent']} / {counts['replies']} (mismatched streams {counts['mismatch']})",
        "of which huge (2-10 MB)": len(huge_at),
        "accepted / refused / internal errors": f"{counts['ok']} / {counts['refused']} / {counts['internal']}",
        "unparsable replies": counts["unparsable"],
        "requests/s": round(counts["sent"] / took),
        f"{pipeline} pipelined pings: s / correct replies": f"{pipeline_s:.2f} / {pongs_ok}",
        "never-reading clients": stalled,
        "crashes": int(crashed or rc != 0 or "Traceback" in err),
        "hangs (SIGTERM > 5 s)": int(rc is None or stop_s > 5),
        "faults left after clearing": f"{len(left)} (cleared {len(clear)})",
        "worst ping s": round(worst_ping, 3),
        "RSS MB before/after": f"{rss0:.1f} / {rss1:.1f}",
        "fds before/after (with the clients open)": f"{fds0} / {fds1}",
        "_counts": counts,
        "_pongs_ok": pongs_ok,
        "_faults_left": len(left),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--requests", type=int, default=100_000)
    p.add_argument("--huge", type=int, default=20)
    p.add_argument("--stalled", type=int, default=50)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    res = run(args.requests, args.huge, args.stalled, args.seed)
    print_table(f"control socket fuzz: {args.requests} requests, seed {args.seed}", res)
    c = res["_counts"]
    ok = res["crashes"] == 0 and res["hangs (SIGTERM > 5 s)"] == 0 and c["internal"] == 0
    ok = ok and c["sent"] == c["replies"] and c["mismatch"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
