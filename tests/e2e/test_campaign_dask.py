"""``esp32emu campaign --dask`` on a real dask.distributed cluster the test starts on 127.0.0.1:
``dask scheduler`` and two ``dask worker`` processes, as a user runs them on their hosts.

- the same campaign on ``--workers 2`` and on Dask gives the same record for every run;
- a planted failure (a scenario that fails whenever the battery reads low, which only the
  ``battery_sag`` fault causes) is found, its schedule shrunk to that one fault, and the
  printed command reproduces it;
- a worker killed (SIGKILL) in the middle of a campaign: the campaign still ends with every run
  and the same records as without the kill.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from esp32emu.campaign import main

pytestmark = pytest.mark.timeout(600)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ARM = str(EXAMPLES / "campaign_arm.toml")
DASK = str(Path(sys.executable).with_name("dask"))
PLANTED = """\
[scenario]
name = "battery-stays-up"
seed = 1

[[step]]
wait = 1000

[[step]]
name = "the battery never reads below 15 V"
expect_not = { telemetry = { bat = { lt = 15.0 } } }
within = 2000
"""


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)


def _start_cluster(tmp: Path) -> Cluster:
    info = tmp / "scheduler.json"
    common = ["--no-dashboard"]
    scheduler = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(info), *common],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp / "scheduler.log", "wb"),  # noqa: SIM115 - closed with the process
    )
    deadline = time.monotonic() + 120
    while not info.exists() or not info.read_text().strip():
        assert time.monotonic() < deadline, (tmp / "scheduler.log").read_text()
        time.sleep(0.1)
    address = json.loads(info.read_text())["address"]
    cluster = Cluster(address, scheduler)
    for n in range(2):
        cluster.workers.append(
            subprocess.Popen(
                [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1", *common],
                stdout=subprocess.DEVNULL,
                stderr=open(tmp / f"worker{n}.log", "wb"),  # noqa: SIM115 - closed with the process
            )
        )
    from distributed import Client  # the test extra installs it (esp32emu[campaign])

    with Client(address, timeout="60s") as client:
        client.wait_for_workers(2, timeout=120)
    return cluster


def _stop(cluster: Cluster) -> None:
    for p in [*cluster.workers, cluster.scheduler]:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in [*cluster.workers, cluster.scheduler]:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = _start_cluster(tmp_path)
    try:
        yield c
    finally:
        _stop(c)


def _records(path: Path) -> dict[int, dict[str, Any]]:
    """Run -> record without its wall and CPU time (the fields that depend on the machine)."""
    out: dict[int, dict[str, Any]] = {}
    for line in path.read_text().splitlines()[1:]:
        r = json.loads(line)
        if "outcome" in r:
            r.pop("wall_s")
            r.pop("cpu_s")
            out[r["run"]] = r
    return out


def test_local_workers_and_dask_give_the_same_outcome_for_every_run(cluster: Cluster, tmp_path: Path) -> None:
    argv = [ARM, "--matrix", "seed=1..5", "--faults", "random:2", "--seed", "3", "--shrink", "0"]
    local, dask = tmp_path / "local.jsonl", tmp_path / "dask.jsonl"
    rc_local = main([*argv, "--workers", "2", "--results", str(local)])
    rc_dask = main([*argv, "--dask", cluster.address, "--results", str(dask)])
    a, b = _records(local), _records(dask)
    assert sorted(a) == list(range(10))
    assert a == b
    assert rc_local == rc_dask == (1 if any(r["outcome"] != "pass" for r in a.values()) else 0)
    assert {r["outcome"] for r in a.values()} == {"pass", "fail"}  # both kinds compared


def test_a_planted_failure_is_found_shrunk_and_reproduced_by_its_command(
    cluster: Cluster, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    planted = tmp_path / "battery.toml"
    planted.write_text(PLANTED)
    results = tmp_path / "r.jsonl"
    argv = [str(planted), "--matrix", "seed=1..10", "--faults", "random:3", "--seed", "1"]
    assert main([*argv, "--dask", cluster.address, "--results", str(results)]) == 1
    out = capsys.readouterr().out
    lines = [json.loads(line) for line in results.read_text().splitlines()[1:]]
    failed = [r for r in lines if r.get("outcome") == "fail"]
    assert failed
    assert all(any(f.startswith("battery_sag:") for f in r["faults"]) for r in failed)  # only the plant fails
    shrunk = {r["run"]: r["shrunk"] for r in lines if "shrunk" in r}
    assert sorted(shrunk) == sorted(r["run"] for r in failed)
    for s in shrunk.values():
        assert len(s["faults"]) == 1 and s["faults"][0].startswith("battery_sag:"), s
    many = [r for r in failed if len(r["faults"]) > 1]
    assert many, "no failing schedule with more than one fault to shrink: choose another --seed"
    example = shrunk[many[0]["run"]]
    assert example["reproduce"] in out  # the printed command
    cmd = shlex.split(example["reproduce"])
    assert cmd[:2] == ["esp32emu", "scenario"]
    rerun = subprocess.run(
        [sys.executable, "-m", "esp32emu", *cmd[1:]], capture_output=True, text=True, timeout=300, check=False
    )
    assert rerun.returncode == 1, rerun.stdout + rerun.stderr
    assert f"{example['reason']} (exit 1)" in rerun.stdout  # the same step, time and reading


def test_a_worker_killed_mid_campaign_still_gives_a_complete_correct_result(cluster: Cluster, tmp_path: Path) -> None:
    argv = [ARM, "--matrix", "seed=1..20", "profile=esp32s3-balance,esp32s3-balance-cdc", "--faults", "random:1"]
    argv += ["--seed", "2", "--shrink", "0"]
    reference, results = tmp_path / "reference.jsonl", tmp_path / "r.jsonl"
    rc_reference = main([*argv, "--workers", "2", "--results", str(reference)])
    print(f"reference on --workers 2: exit {rc_reference}, {len(_records(reference))} runs")
    cmd = [sys.executable, "-m", "esp32emu", "campaign", *argv, "--dask", cluster.address, "--results", str(results)]
    print("$", shlex.join(cmd[2:]))
    campaign = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    while not results.exists() or len(results.read_text().splitlines()) < 1 + 4:
        assert campaign.poll() is None and time.monotonic() < deadline, "the campaign ended before the kill"
        time.sleep(0.02)
    done_at_kill = len(results.read_text().splitlines()) - 1
    victim = cluster.workers[0]
    os.kill(victim.pid, signal.SIGKILL)
    print(f"killed worker pid {victim.pid} (SIGKILL) after {done_at_kill}/40 runs")
    out, _ = campaign.communicate(timeout=300)
    print(out)
    assert victim.wait(timeout=30) == -signal.SIGKILL
    assert done_at_kill < 40, "the kill came after the last run: not mid-campaign"
    got, want = _records(results), _records(reference)
    assert sorted(got) == list(range(40))
    assert got == want
    assert campaign.returncode == rc_reference == 1
    assert {r["outcome"] for r in got.values()} == {"pass", "fail"}  # both kinds compared
    print(f"after the kill: exit {campaign.returncode}, {len(got)}/40 runs, every record as on --workers 2")
