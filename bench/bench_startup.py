"""Wall time from exec to the pty path on stdout. Reference: ``python -c pass`` in the same run.

Measured as a user's second and later starts: bytecode caches written. A first start (or an
environment with ``PYTHONDONTWRITEBYTECODE`` set, as some CI images have) also compiles every
module it imports, which this bench removes from its children's environment and warms once.
Target (issue 12): <= 3x ``python -c pass``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import BenchDaemon, percentile
from _installed import banner


def main() -> None:
    banner()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    BenchDaemon(env=env).stop()  # writes the bytecode caches of an editable install
    ref, emu = [], []
    for _ in range(10):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
        ref.append(time.perf_counter() - t0)
        d = BenchDaemon(env=env)
        emu.append(d.startup_s)
        d.stop()
    print(f"python -c pass      median {percentile(ref, 0.5) * 1000:.0f} ms")
    print(f"esp32emu --pty path median {percentile(emu, 0.5) * 1000:.0f} ms  max {max(emu) * 1000:.0f} ms")
    print(f"ratio {percentile(emu, 0.5) / percentile(ref, 0.5):.1f}x")


if __name__ == "__main__":
    main()
