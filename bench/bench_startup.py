"""Wall time from exec to the pty path on stdout, and to the board serving (the first ``state``
answered on the control socket). Reference: ``python -c pass`` in the same run.

A plain start (``esp32emu --pty --control PATH``, as here) prints the path before the rest of
esp32emu is imported (:mod:`esp32emu.launch`); ``--telemetry-hz 50`` (the profile's own rate)
makes the same start the ordinary way, where every check comes before the path.

Measured as a user's second and later starts: bytecode caches written. A first start (or an
environment with ``PYTHONDONTWRITEBYTECODE`` set, as some CI images have) also compiles every
module it imports, which this bench removes from its children's environment and warms once.
Target: the port line within 2.5x ``python -c pass``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, percentile
from _installed import banner

from esp32emu.control.client import ControlClient


def _serving_s(d: BenchDaemon, spawned: float) -> float:
    """Seconds from ``spawned`` to the daemon's first answer on its control socket."""
    with ControlClient(d.control, timeout=30.0) as client:
        client.request("state")
    return time.perf_counter() - spawned


def main() -> None:
    banner()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    BenchDaemon(env=env).stop()  # writes the bytecode caches of an editable install
    ref: list[float] = []
    port: dict[str, list[float]] = {"plain": [], "ordinary": []}
    serving: dict[str, list[float]] = {"plain": [], "ordinary": []}
    for _ in range(10):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
        ref.append(time.perf_counter() - t0)
        for kind, args in (("plain", ()), ("ordinary", ("--telemetry-hz", "50"))):
            spawned = time.perf_counter()
            d = BenchDaemon(*args, env=env)
            port[kind].append(d.startup_s)
            serving[kind].append(_serving_s(d, spawned))
            d.stop()
    floor = percentile(ref, 0.5)
    print(f"python -c pass                 median {floor * 1000:.0f} ms")
    for kind in ("plain", "ordinary"):
        p, s = percentile(port[kind], 0.5), percentile(serving[kind], 0.5)
        print(
            f"{kind:8s} port line            median {p * 1000:.0f} ms  max {max(port[kind]) * 1000:.0f} ms  "
            f"ratio {p / floor:.1f}x"
        )
        print(f"{kind:8s} serving (ctl state) median {s * 1000:.0f} ms  ratio {s / floor:.1f}x")


if __name__ == "__main__":
    main()
