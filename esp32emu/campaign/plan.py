"""What a campaign runs: one :class:`RunSpec` per (file, matrix combination, fault schedule).

The plan is made once, in the process the user started, from the scenario files, the matrix
and ``--seed``; workers only execute specs. Every random fault schedule comes from a generator
seeded by the campaign seed and the run's own place in the plan (its cell, its scenario seed and
its schedule number), never from a worker's state, so the same command draws the same
schedules on one core, on ``--workers 8`` or on a cluster, in any order of completion.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field, replace
from typing import Any

from esp32emu.argspec import ArgSpec
from esp32emu.faults import FAULTS, FaultSpec
from esp32emu.scenario.model import Scenario
from esp32emu.scenario.schedule import ScheduledFault
from esp32emu.scenario.suite import SuiteEntry

__all__ = ["MAX_FAULTS", "RunSpec", "draw_schedule", "plan_runs", "planned_ms", "shrink_candidates"]

#: Most faults one random schedule holds.
MAX_FAULTS = 3


@dataclass(frozen=True)
class RunSpec:
    """One run: a scenario file with its matrix values and fault schedule (what a worker needs)."""

    index: int
    path: str
    cell: str  # the file's scenario name and the matrix values other than seed
    variant: tuple[tuple[str, str], ...]  # the matrix values, seed included
    seed: int
    profile: str
    overrides: tuple[tuple[str, float], ...] = ()
    schedule: tuple[ScheduledFault, ...] = ()
    schedule_no: int = 0  # 0: no faults drawn; else which of the cell's --faults random:N
    shrunk_from: int | None = field(default=None, compare=False)  # the failing run this candidate shrinks

    @property
    def name(self) -> str:
        """The run's name in reports: ``checklist-arm-hold[profile=a,seed=3,faults=2]``."""
        parts = [f"{k}={v}" for k, v in self.variant if k != "seed"] + [f"seed={self.seed}"]
        if self.schedule_no:
            parts.append(f"faults={self.schedule_no}")
        return f"{self.cell.split('[', 1)[0]}[{','.join(parts)}]"

    def with_schedule(self, schedule: tuple[ScheduledFault, ...]) -> RunSpec:
        return replace(self, schedule=schedule, shrunk_from=self.index)

    def scenario(self, base: Scenario) -> Scenario:
        """``base`` (the file as loaded) as this run runs it."""
        return replace(base, seed=self.seed, profile=self.profile, overrides=self.overrides, schedule=self.schedule)


def planned_ms(sc: Scenario) -> float:
    """How long the steps may take, in scenario ms: each step's start plus its longest window."""
    t = end = 0.0
    for step in sc.steps:
        start = step.at if step.at is not None else t + step.after
        if step.action == "wait":
            span = float(step.value)
        elif step.action in ("expect", "expect_not"):
            span = step.within
        else:
            span = step.duration or 0.0
        t = start + span
        end = max(end, t)
    return end


def _draw_param(rng: random.Random, p: ArgSpec) -> Any:
    if p.choices:
        return rng.choice(p.choices)
    lo, hi = float(p.lo if p.lo is not None else 0.0), float(p.hi if p.hi is not None else 1.0)
    value = float(f"{rng.uniform(lo, hi):.3g}")  # a short number the reproduce command can carry
    return min(max(value, lo), hi)


def _draw_fault(rng: random.Random, spec: FaultSpec, length_ms: int) -> ScheduledFault:
    params = tuple((p.name, _draw_param(rng, p)) for p in spec.params)
    start = rng.randint(0, length_ms)
    clear = None if spec.momentary else rng.randint(start + 1, length_ms + 1)
    return ScheduledFault(spec.name, params, float(start), None if clear is None else float(clear))


def draw_schedule(rng: random.Random, length_ms: float) -> tuple[ScheduledFault, ...]:
    """1 to :data:`MAX_FAULTS` different faults of the catalogue, each with parameters drawn within
    its ranges, set at a time within the run and (unless momentary) cleared later within it."""
    names = rng.sample(sorted(FAULTS), rng.randint(1, MAX_FAULTS))
    faults = [_draw_fault(rng, FAULTS[n], max(1, int(length_ms))) for n in names]
    return tuple(sorted(faults, key=lambda f: (f.start_ms, f.name)))


def plan_runs(entries: list[SuiteEntry], *, faults: int, seed: int) -> list[RunSpec]:
    """Every run of the campaign, in a fixed order (entries as loaded; for each, its schedules)."""
    runs: list[RunSpec] = []
    for entry in entries:
        sc = entry.scenario
        assert sc is not None
        rest = [(k, v) for k, v in entry.variant.items() if k != "seed"]
        cell = sc.name + ("[" + ",".join(f"{k}={v}" for k, v in rest) + "]" if rest else "")
        base = RunSpec(0, entry.path, cell, tuple(entry.variant.items()), sc.seed, sc.profile, sc.overrides)
        if not faults:
            runs.append(replace(base, index=len(runs)))
            continue
        length = planned_ms(sc)
        for n in range(1, faults + 1):
            rng = random.Random(f"esp32emu-campaign/{seed}/{cell}/{sc.seed}/{n}")
            runs.append(replace(base, index=len(runs), schedule=draw_schedule(rng, length), schedule_no=n))
    return runs


def shrink_candidates(schedule: tuple[ScheduledFault, ...]) -> list[tuple[ScheduledFault, ...]]:
    """Schedules one step smaller than ``schedule``, most shrinking first: each fault left out,
    each parameter back to its default, each fault's time set halved."""
    out = [(*schedule[:i], *schedule[i + 1 :]) for i in range(len(schedule))]
    for i, f in enumerate(schedule):
        spec = FAULTS[f.name]
        for j, (key, value) in enumerate(f.params):
            param = spec.param(key)
            if param is not None and value != param.default:
                params = (*f.params[:j], (key, param.default), *f.params[j + 1 :])
                out.append(_swap(schedule, i, replace(f, params=params)))
    for i, f in enumerate(schedule):
        if f.clear_ms is not None and f.clear_ms - f.start_ms >= 2:
            out.append(_swap(schedule, i, replace(f, clear_ms=f.start_ms + (f.clear_ms - f.start_ms) // 2)))
    return out


def _swap(schedule: tuple[ScheduledFault, ...], i: int, fault: ScheduledFault) -> tuple[ScheduledFault, ...]:
    return (*schedule[:i], fault, *schedule[i + 1 :])
