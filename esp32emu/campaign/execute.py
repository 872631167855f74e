"""One campaign run, where a worker executes it: the scenario on the virtual clock, invariants on.

:func:`run_batch` is the function the executors ship to worker processes (local or Dask): it
takes the scenario files' text with the specs, so a worker on another host needs esp32emu
installed but not the files. It returns plain dicts (the JSONL record of each run), the same
on any worker because a run depends on nothing but its spec.
"""

from __future__ import annotations

import functools
import time
from typing import Any

from esp32emu.campaign.plan import RunSpec
from esp32emu.errors import EmuError
from esp32emu.scenario.model import Scenario, parse_scenario
from esp32emu.scenario.runner import EXIT_FAILED, EXIT_PASS, EXIT_TIMEOUT

__all__ = ["OUTCOMES", "run_batch", "run_one", "signature"]

#: A run's outcome by the scenario's exit status (anything else is an ``error``).
OUTCOMES = {EXIT_PASS: "pass", EXIT_FAILED: "fail", EXIT_TIMEOUT: "timeout"}


class _Discard:
    """Where a campaign run's step-by-step report goes: nowhere (the record says what happened)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


@functools.lru_cache(maxsize=64)
def _scenario(path: str, text: str) -> Scenario:
    return parse_scenario(text, path=path)


def run_one(spec: RunSpec, text: str) -> dict[str, Any]:
    """Run ``spec`` (its file's ``text``) and return its record."""
    from esp32emu.scenario.drivers import VirtualDriver
    from esp32emu.scenario.runner import run_scenario

    wall0, cpu0 = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {
        "run": spec.index,
        "name": spec.name,
        "cell": spec.cell,
        "file": spec.path,
        "seed": spec.seed,
        "profile": spec.profile,
        "overrides": dict(spec.overrides),
        "faults": [str(f) for f in spec.schedule],
    }
    try:
        sc = spec.scenario(_scenario(spec.path, text))
        driver = VirtualDriver(profile=sc.profile, seed=sc.seed, overrides=sc.overrides, invariants=True)
        res = run_scenario(sc, driver, out=_Discard())  # type: ignore[arg-type]
    except EmuError as exc:
        record.update(outcome="error", exit_code=2, board_ms=0, failing_step=None, step=None, invariant=None)
        record["reason"] = str(exc)
    else:
        failed = res.failed_step
        record.update(
            outcome=OUTCOMES.get(res.exit_code, "error"),
            exit_code=res.exit_code,
            board_ms=res.end_ms,
            failing_step=failed.step.index if failed else None,
            step=failed.step.describe() if failed else None,
            invariant=res.invariant or None,
            reason=res.reason,
        )
    # the two fields that depend on the machine: wall time, and the CPU time the run took
    record["wall_s"] = round(time.perf_counter() - wall0, 4)
    record["cpu_s"] = round(time.process_time() - cpu0, 4)
    return record


def run_batch(texts: dict[str, str], specs: list[RunSpec]) -> list[dict[str, Any]]:
    """Run ``specs`` one after the other (the unit of work an executor places on a worker)."""
    return [run_one(spec, texts[spec.path]) for spec in specs]


def signature(record: dict[str, Any]) -> tuple[Any, ...]:
    """What makes two failures the same failure: outcome, failing step and broken invariant."""
    return record["outcome"], record["failing_step"], record["invariant"]
