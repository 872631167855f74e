"""Fuzz the TCP (``socket://``) and RFC 2217 ports with random and near-valid Telnet bytes.

``--connections`` connections (default 10^5), alternating between the two ports, one at a
time, each sending one hostile packet, half-closing and waiting until the daemon has read it
and closed its end (a connection still open after 5 s counts as a hang):
random bytes, stray ``IAC`` commands, RFC 2217 subnegotiations with wrong lengths, unknown
option codes, absurd baud rates, DTR/RTS storms, unterminated ``IAC SB``. Byte 0x41 (``A``) is
never sent, so nothing can ask the board to arm. The oracle: the daemon never dies or stops
answering pings, no traceback on stderr, no arming or motor output, SIGTERM exits 0 promptly;
RSS and fds before/after.

    python -m stress.net_fuzz --connections 100000 --seed 1
"""

from __future__ import annotations

import argparse
import random
import socket
import struct
import time
from typing import Any

from stress._common import StreamOracle, StressDaemon, print_table

IAC, SB, SE = 0xFF, 0xFA, 0xF0
_NO_ARM = bytes.maketrans(b"A", b"B")


def packet(rng: random.Random, rfc2217: bool) -> bytes:
    """One hostile packet: random junk, or a Telnet/RFC 2217 sequence that is nearly right."""
    kind = rng.random()
    if kind < 0.3 or (not rfc2217 and kind < 0.8):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
    elif kind < 0.45:
        data = bytes([IAC, rng.choice([SE, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xFB, 0xFC, 0xFD, 0xFE, IAC])])
        data += bytes([rng.randrange(256)]) * rng.randrange(2)
    elif kind < 0.9:
        sub = rng.randrange(0, 16) if rng.random() < 0.8 else rng.randrange(256)
        body = bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 2, 3, 4, 5, 8])))
        if sub == 1 and rng.random() < 0.5:
            body = struct.pack("!I", rng.choice([0, 1, 49, 50, 300, 4_000_000, 6_000_001, 2**31, 2**32 - 1]))
        body = body.replace(b"\xff", b"\xff\xff") if rng.random() < 0.8 else body
        data = bytes([IAC, SB, 44 if rng.random() < 0.9 else rng.randrange(256), sub]) + body
        if rng.random() < 0.85:
            data += bytes([IAC, SE])
    else:
        # DTR/RTS storm: SET-CONTROL 8..12 (DTR on/off, RTS on/off) in random order
        data = b"".join(bytes([IAC, SB, 44, 5, rng.choice([8, 9, 10, 11, 12]), IAC, SE]) for _ in range(8))
    if rng.random() < 0.2:
        data += b"H\nC0,0\nxyz\n"  # some payload the firmware must also survive
    return data.translate(_NO_ARM)


def run(connections: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    d = StressDaemon("--tcp", "127.0.0.1:0", "--rfc2217", "0", seed=seed)
    ports = {}
    for url in d.endpoints[1:]:
        scheme, _, hostport = url.partition("://")
        host, _, port = hostport.rpartition(":")
        ports[scheme] = (host, int(port))
    rss0, fds0 = d.stats()
    oracle = StreamOracle(d.control)
    refused = 0
    stuck = 0
    worst_ping = 0.0
    t0 = time.monotonic()
    for i in range(connections):
        rfc = i % 2 == 1
        addr = ports["rfc2217" if rfc else "socket"]
        try:
            s = socket.create_connection(addr, timeout=5)
        except OSError:
            refused += 1  # e.g. the board was re-enumerating after a DTR/RTS reset storm
            time.sleep(0.01)
            continue
        try:
            s.sendall(packet(rng, rfc))
            s.shutdown(socket.SHUT_WR)
            deadline = time.monotonic() + 5
            while s.recv(65536):  # the daemon's replies, then EOF once it has dropped us
                if time.monotonic() > deadline:
                    stuck += 1
                    break
        except TimeoutError:
            stuck += 1
        except OSError:
            pass  # reset by the daemon: fine
        finally:
            s.close()
        if i % 2000 == 0:
            worst_ping = max(worst_ping, d.ping_s())
            if not d.alive():
                break
    took = time.monotonic() - t0
    worst_ping = max(worst_ping, d.ping_s())
    state = d.request("state")["state"]
    oracle.close()
    rss1, fds1 = d.stats()
    crashed = not d.alive()
    rc, stop_s, err = d.stop()
    closed_bad = err.count("closing the client connection after a bad Telnet/RFC 2217 sequence")
    return {
        "connections": connections,
        "connections/s": round(connections / took),
        "refused connects": refused,
        "crashes": int(crashed or rc != 0 or "Traceback" in err),
        "hangs (SIGTERM > 5 s / connection not closed in 5 s)": f"{int(rc is None or stop_s > 5)} / {stuck}",
        "rfc2217 connections closed for a bad sequence": closed_bad,
        "spurious arms": oracle.spurious_arms,
        "non-zero motor frames": f"{oracle.nonzero_motor} of {oracle.motor_frames}",
        "board boots (DTR/RTS resets)": state["boots"],
        "worst ping s": round(worst_ping, 3),
        "RSS MB before/after": f"{rss0:.1f} / {rss1:.1f}",
        "fds before/after": f"{fds0} / {fds1}",
        "_stuck": stuck,
        "_nonzero": oracle.nonzero_motor,
        "_closed_bad": closed_bad,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connections", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    res = run(args.connections, args.seed)
    print_table(f"TCP / RFC 2217 fuzz: {args.connections} connections, seed {args.seed}", res)
    ok = res["crashes"] == 0 and res["hangs (SIGTERM > 5 s / connection not closed in 5 s)"] == "0 / 0"
    ok = ok and res["spurious arms"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
