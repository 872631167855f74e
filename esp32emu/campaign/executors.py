"""Where a campaign's runs execute: local worker processes, or a Dask cluster.

Both take the same batches of specs and hand back the same records; neither decides anything
about a run. Locally, :class:`concurrent.futures.ProcessPoolExecutor` starts ``--workers``
fresh interpreters. With ``--dask tcp://HOST:PORT`` the batches go to a scheduler the user runs
(``dask scheduler``, ``dask worker`` on each host): Dask places them, retries a batch whose
worker was lost and moves the rest to the workers left. esp32emu keeps no scheduler of its own.
"""

from __future__ import annotations

import abc
import importlib
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from esp32emu.campaign.execute import run_batch
from esp32emu.campaign.plan import RunSpec
from esp32emu.errors import EmuError

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "batches"]

Records = list[dict[str, Any]]
#: Called with each batch's records as it completes (the progress bar, the results file).
OnDone = Callable[[Records], None]


class CampaignExecutorError(EmuError):
    """The executor could not start (no Dask installed, no scheduler at the address)."""


def batches(specs: list[RunSpec], workers: int) -> Iterator[list[RunSpec]]:
    """Specs cut into batches: about 8 a worker so the load evens out, at most 16 runs in one."""
    size = max(1, min(16, len(specs) // max(1, workers * 8)))
    for i in range(0, len(specs), size):
        yield specs[i : i + size]


class Executor(abc.ABC):
    """Runs batches of specs somewhere; :meth:`run` returns the records in the specs' order."""

    #: How many runs it executes at once (for batch sizes and the report).
    workers = 1
    where = ""

    def run(self, texts: dict[str, str], specs: list[RunSpec], on_done: OnDone) -> Records:
        by_index: dict[int, dict[str, Any]] = {}
        for records in self._completed(texts, list(batches(specs, self.workers))):
            for r in records:
                by_index[r["run"]] = r
            on_done(records)
        return [by_index[s.index] for s in specs]

    @abc.abstractmethod
    def _completed(self, texts: dict[str, str], work: list[list[RunSpec]]) -> Iterable[Records]:
        """Each batch's records, as batches complete."""

    @abc.abstractmethod
    def close(self) -> None:
        """Let the workers go."""


class LocalExecutor(Executor):
    """``--workers N`` worker processes on this machine (fresh interpreters: spawn)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.where = f"{self.workers} local worker process{'es' if self.workers != 1 else ''}"
        self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))

    def _completed(self, texts: dict[str, str], work: list[list[RunSpec]]) -> Iterable[Records]:
        futures = [self._pool.submit(run_batch, texts, batch) for batch in work]
        for fut in as_completed(futures):
            yield fut.result()

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)


class DaskExecutor(Executor):
    """The workers of a running Dask scheduler at ``address`` (``tcp://HOST:PORT``)."""

    #: How often Dask runs a batch again after an error in it (a lost worker is moved anyway).
    retries = 2

    def __init__(self, address: str, *, timeout_s: float = 30.0) -> None:
        try:  # through Any: dask.distributed is an optional extra without type information
            distributed: Any = importlib.import_module("distributed")
        except ImportError:
            raise CampaignExecutorError("--dask needs dask.distributed: pip install 'esp32emu[campaign]'") from None
        try:
            self._client: Any = distributed.Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except OSError as exc:
            raise CampaignExecutorError(f"--dask {address}: no Dask scheduler answered: {exc}") from None
        threads = sum(self._client.nthreads().values())
        self.workers = max(1, threads)
        self.where = f"Dask at {address} ({threads} worker thread{'s' if threads != 1 else ''})"

    def _completed(self, texts: dict[str, str], work: list[list[RunSpec]]) -> Iterable[Records]:
        dask_completed = importlib.import_module("distributed").as_completed
        # the files' text travels with each batch (a few kB): nothing a lost worker held is needed
        futures = [self._client.submit(run_batch, texts, batch, pure=False, retries=self.retries) for batch in work]
        for fut in dask_completed(futures, loop=self._client.loop):  # not set_as_default: say which client
            yield fut.result()

    def close(self) -> None:
        self._client.close()
