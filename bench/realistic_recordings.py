"""Record the same 20 s on the ideal default and on ``realistic``: the pictures in docs/physical.md.

Each run boots on the stand, calibrates, arms with ``A``, stands 10 s at ``C0,0`` and then takes
a ``C500,0`` speed step for 10 s, on the virtual clock (seed 1). The recordings (``.jsonl``)
carry the firmware's estimate and the physical truth; ``esp32emu plot`` draws each:

    python bench/realistic_recordings.py OUTDIR
    esp32emu plot OUTDIR/esp32s3-balance.jsonl -o docs/img/standstill-step-ideal.png
    esp32emu plot OUTDIR/realistic.jsonl -o docs/img/standstill-step-realistic.png
"""

from __future__ import annotations

import sys
from pathlib import Path

from esp32emu import Emulator, VirtualClock
from esp32emu.profile import load_profile
from esp32emu.record import open_recorder


def record(profile_name: str, path: Path, seed: int = 1) -> None:
    emu = Emulator(load_profile(profile_name), clock=VirtualClock(), seed=seed)
    with open_recorder(path, emu):
        emu.run_for(1.5)
        emu.feed(b"H\nA\n")
        for k in range(21_000):
            if k % 100 == 0:
                emu.feed(b"C0,0\n" if k < 11_000 else b"C500,0\n")
            emu.run_for(emu.dt)


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    out.mkdir(parents=True, exist_ok=True)
    for name in ("esp32s3-balance", "realistic"):
        target = out / f"{name}.jsonl"
        target.unlink(missing_ok=True)
        record(name, target)
        print(target)
    return 0


if __name__ == "__main__":
    sys.exit(main())
