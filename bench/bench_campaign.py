"""Bench: campaign runs per second per core, and the ratio from 1 to 2 workers.

The same planned runs (``examples/campaign_arm.toml``, seeds x one random fault schedule each)
run three ways: one after the other in this process (the reference, measured in the same run:
what one core does with no executor at all), on local worker processes (``--workers``), and on a
local Dask cluster of worker processes (``LocalCluster``, one thread each) when dask.distributed
is installed. Runs per CPU second (the workers' own CPU time, from the records) is the figure a
busy machine leaves alone; runs per wall second is what a user waits for. Each executor is
warmed up first (its processes started and esp32emu imported) so the figure is the steady rate
a long campaign sees. The machine's load average is printed
beside the figures: on a shared machine a second worker gets less than a second core.

Usage: ``python bench/bench_campaign.py [--runs 120] [--no-dask]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _installed import banner

from esp32emu.campaign.execute import run_one
from esp32emu.campaign.executors import DaskExecutor, Executor, LocalExecutor
from esp32emu.campaign.plan import RunSpec, plan_runs
from esp32emu.scenario.suite import load_suite, parse_matrix

SCENARIO = str(Path(__file__).resolve().parents[1] / "examples" / "campaign_arm.toml")


def _plan(runs: int) -> tuple[dict[str, str], list[RunSpec]]:
    specs = plan_runs(load_suite([SCENARIO], parse_matrix([f"seed=1..{runs}"])), faults=1, seed=0)
    return {SCENARIO: Path(SCENARIO).read_text()}, specs


def _in_process(texts: dict[str, str], specs: list[RunSpec]) -> tuple[float, float]:
    """Runs per wall second and per CPU second, one after the other in this process."""
    t0, c0 = time.perf_counter(), time.process_time()
    for spec in specs:
        run_one(spec, texts[spec.path])
    return len(specs) / (time.perf_counter() - t0), len(specs) / (time.process_time() - c0)


def _on(executor: Executor, texts: dict[str, str], specs: list[RunSpec]) -> tuple[float, float, list[str]]:
    """Runs per wall second, runs per CPU second of the workers (their records' ``cpu_s``), outcomes."""
    try:
        executor.run(texts, specs[: 4 * executor.workers], lambda _r: None)  # warm-up
        t0 = time.perf_counter()
        records = executor.run(texts, specs, lambda _r: None)
        wall = time.perf_counter() - t0
        return len(specs) / wall, len(specs) / sum(r["cpu_s"] for r in records), [r["outcome"] for r in records]
    finally:
        executor.close()


def _local(workers: int, texts: dict[str, str], specs: list[RunSpec]) -> tuple[float, float, list[str]]:
    return _on(LocalExecutor(workers), texts, specs)


def _dask(workers: int, texts: dict[str, str], specs: list[RunSpec]) -> tuple[float, float, list[str]]:
    from distributed import LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        return _on(DaskExecutor(cluster.scheduler_address), texts, specs)


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=120)
    p.add_argument("--no-dask", action="store_true", help="leave out the local Dask cluster")
    args = p.parse_args()
    banner()
    texts, specs = _plan(args.runs)
    print(
        f"{len(specs)} runs of {Path(SCENARIO).name}, one random fault schedule each; {os.cpu_count()} cores; {_load()}"
    )
    ref, ref_cpu = _in_process(texts, specs)
    print(f"  reference, in this process, no executor: {ref:.1f} runs/s, {ref_cpu:.1f} runs per CPU second")
    kinds = ["local"]
    if not args.no_dask:
        try:
            import distributed  # noqa: F401
        except ImportError:
            print("  (no dask.distributed installed: the Dask rows are left out)")
        else:
            kinds.append("dask")
    expected: list[str] = []
    for kind in kinds:
        rates = {}
        for workers in (1, 2):
            rate, per_cpu, outcomes = (_local if kind == "local" else _dask)(workers, texts, specs)
            expected = expected or outcomes
            assert outcomes == expected, f"{kind} x{workers}: outcomes differ from the first executor's"
            rates[workers] = rate
            print(
                f"  {kind:5} {workers} worker{'s' if workers > 1 else ' '}: {rate:6.1f} runs/s, "
                f"{rate / workers:6.1f} runs/s per worker ({rate / workers / ref:.2f}x the reference), "
                f"{per_cpu:.1f} runs per worker CPU second ({per_cpu / ref_cpu:.2f}x the reference); {_load()}"
            )
        print(f"  {kind:5} 1 -> 2 workers: x{rates[2] / rates[1]:.2f} (2.00 is perfect scaling)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
