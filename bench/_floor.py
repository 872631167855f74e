"""Same-run floors for the benches: the least a Python program doing the board's job costs here.

:class:`FloorBoard` runs a child process that is a bare pty "board": it prints a
telemetry-length line every 20 ms (deadline-paced with ``select``) and answers a line
containing ``E`` with a line as long as esp32emu's ``estop`` event. No physics, no firmware,
no protocol: whatever esp32emu costs above it is what esp32emu adds.
"""

from __future__ import annotations

import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))
from _daemon import process_cpu_seconds

#: A telemetry line of the default JSON dialect, as long as esp32emu's.
TELEMETRY = (
    b'{"t":1580,"st":"DISARMED","es":0,"kill":0,"p":-0.03,"r":-0.25,"gz":0.0,"v":0.0,"ml":0,"mr":0,'
    b'"spd":0,"str":0,"mode":"AUTO","rc":"NONE","jet":0,"cal":1,"bat":25.2}\n'
)
#: esp32emu's reply to ``E``.
ESTOP = b'{"ev":"estop","src":"jetson"}\n'

_CHILD = r"""
import os, select, sys, time, tty
tel, reply, hz = sys.argv[1].encode(), sys.argv[2].encode(), float(sys.argv[3])
m, s = os.openpty(); tty.setraw(s); print(os.ttyname(s), flush=True); os.close(s)
os.set_blocking(m, False)
period = 1.0 / hz if hz else 3600.0
due = time.monotonic() + period
while True:
    r, _, _ = select.select([m], [], [], max(0.0, due - time.monotonic()))
    if r:
        try:
            data = os.read(m, 4096)
        except OSError:  # no client: the master reports hang-up; wait for the next period
            time.sleep(max(0.0, due - time.monotonic()))
            data = b""
        if b"E" in data:
            os.write(m, reply)
    if time.monotonic() >= due:
        due += period
        try:
            os.write(m, tel)
        except OSError:
            pass
"""


class FloorBoard:
    """A bare pty board in a child process (see the module docstring)."""

    def __init__(self, *, telemetry_hz: float = 50.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD, TELEMETRY.decode(), ESTOP.decode(), str(telemetry_hz)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()

    def cpu_seconds(self) -> float:
        return process_cpu_seconds(self.proc.pid)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)
