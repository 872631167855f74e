"""A failing fault schedule made smaller while it still fails the same way.

Greedy and deterministic: each round runs every one-step-smaller schedule of each failure still
shrinking (:func:`~esp32emu.campaign.plan.shrink_candidates`: a fault left out, a parameter back
to its default, a fault's time set halved) through the campaign's executor, all failures at
once so the workers stay busy, and keeps the first candidate, in that fixed order, that fails
with the same signature (outcome, failing step, invariant). A failure stops shrinking when no
candidate does. The result does not depend on the executor or on completion order.
"""

from __future__ import annotations

from typing import Any

from esp32emu.campaign.execute import signature
from esp32emu.campaign.executors import Executor, OnDone
from esp32emu.campaign.plan import RunSpec, shrink_candidates

__all__ = ["MAX_ROUNDS", "shrink_failures"]

#: Rounds after which a failure keeps the smallest schedule found so far.
MAX_ROUNDS = 40


def shrink_failures(
    executor: Executor,
    texts: dict[str, str],
    failures: list[tuple[RunSpec, dict[str, Any]]],
    on_done: OnDone,
) -> dict[int, tuple[RunSpec, dict[str, Any]]]:
    """Run index -> (smallest failing spec, its record), for each failure given."""
    best = {spec.index: (spec, record) for spec, record in failures}
    active = [spec.index for spec, _ in failures if spec.schedule]
    for _ in range(MAX_ROUNDS):
        if not active:
            break
        trials: list[tuple[int, RunSpec]] = []
        for run in active:
            spec, _ = best[run]
            trials += [(run, spec.with_schedule(c)) for c in shrink_candidates(spec.schedule)]
        numbered = [(run, _renumbered(t, i)) for i, (run, t) in enumerate(trials)]
        records = executor.run(texts, [t for _, t in numbered], on_done)
        still: list[int] = []
        for run in active:
            want = signature(best[run][1])
            found = next(
                (
                    (t, r)
                    for (owner, t), r in zip(numbered, records, strict=True)
                    if owner == run and signature(r) == want
                ),
                None,
            )
            if found is not None:
                spec, record = found
                best[run] = (_renumbered(spec, run), {**record, "run": run})
                still.append(run)
        active = still
    return best


def _renumbered(spec: RunSpec, index: int) -> RunSpec:
    from dataclasses import replace

    return replace(spec, index=index)
