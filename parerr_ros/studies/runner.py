"""Running design evaluations on Dask distributed, streaming rows into the results table.

Dask does all the scheduling: a :class:`~distributed.LocalCluster` (one single-threaded
worker process per core) by default, or an existing cluster by scheduler address. A task is a
batch of designs (:func:`.tasks.score_candidates`); rows are stored as each task finishes.

A call may ask for its designs to be spread over the cluster (``batch_size`` =
:data:`SPREAD`, what the optimizer does with each generation): then each worker thread gets
:data:`TASKS_PER_THREAD` tasks of several designs, so a generation costs a handful of task
round trips and record batches instead of one per design, and a slow design (one with many
nodes out of reach) still leaves the other threads work to take.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator

from .params import design_id
from .scoring import ScoringSettings, judge
from .table import ResultsTable
from .tasks import CandidateBatch, score_candidates, warm_up

#: ``batch_size`` that spreads a call's designs over the cluster's worker threads.
SPREAD = 0
#: Tasks per worker thread when a call is spread (load balance against round trips and the
#: scheduler's CPU in this process: 5 cost 1-3 s more of it over the shipped study).
TASKS_PER_THREAD = 2
#: Dask settings of the default LocalCluster (its workers inherit them): no statistical
#: profiler in the workers, and the periodic housekeeping (event-loop watchdog, system
#: monitor, work stealing) at 1-5 s instead of 20-500 ms. On two cores, an idle cluster's
#: callbacks took 7 % of a core in this process alone (0.4 s instead of 1.0 s per 15 s).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.scheduler.work-stealing-interval": "1s",
}


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator:
    """A connected ``distributed.Client``, closed (with its LocalCluster) on exit.

    Args:
        scheduler: address of an existing scheduler (``tcp://host:8786``); None starts a
            LocalCluster with ``workers`` single-threaded worker processes (None: one per
            core).
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    count = workers or len(os.sched_getaffinity(0))
    # Worker processes start with SIGINT ignored (inherited), so Ctrl-C in a terminal, which
    # reaches the whole process group, interrupts only this process: it then keeps the
    # finished rows and shuts the cluster down itself.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        # No dashboard, and quiet housekeeping: on two cores its periodic callbacks take
        # CPU time from the scoring (nobody looks at them here).
        with dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(
                n_workers=count,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                env={"PARERR_THREADS": "1"},
            )
    finally:
        signal.signal(signal.SIGINT, previous)
    client = Client(cluster)
    try:
        yield client
    finally:
        # After Ctrl-C the in-process scheduler may still be telling the closing client about
        # the cancelled tasks, and logs that race as CRITICAL: it is our own shutdown, so quiet.
        scheduler_log = logging.getLogger("distributed.scheduler")
        level = scheduler_log.level
        scheduler_log.setLevel(logging.CRITICAL + 1)
        try:
            client.close()
            cluster.close()
        finally:
            scheduler_log.setLevel(level)


class Progress:
    """A one-line progress report on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, enabled: bool | None = None) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.started = time.perf_counter()
        self.done = 0
        self.total = 0

    def add_total(self, count: int) -> None:
        self.total += count
        self._show()

    def advance(self, count: int, feasible: int) -> None:
        self.done += count
        self._show(feasible)

    def _show(self, feasible: int | None = None) -> None:
        if not self.enabled or not self.total:
            return
        elapsed = time.perf_counter() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        extra = f", {feasible} feasible" if feasible is not None else ""
        sys.stderr.write(
            f"\rstudy: {self.done}/{self.total} designs{extra}, {rate:.2f} designs/s, "
            f"eta {eta:.0f} s   "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.total:
            sys.stderr.write("\n")


def scoring_settings(spec) -> ScoringSettings:
    """What every candidate of ``spec`` is scored on (certified bound when it is the
    objective)."""
    return ScoringSettings(
        orientations=spec.orientations,
        step=spec.step,
        method=spec.method,
        edge_points=spec.edge_points,
        certify=spec.objective == "certified_worst_position_error",
        certify_gap=spec.certify_gap,
        certify_seconds=spec.certify_seconds,
    )


class StudyRunner:
    """Evaluates candidate designs of one study, skipping those already in the table.

    Args:
        spec: the :class:`~.spec.StudySpec`; table: its :class:`~.table.ResultsTable`;
        client: a ``distributed.Client``; progress: a :class:`Progress` (or None);
        on_rows: called with each finished batch's rows (e.g. by tests, to interrupt).
    """

    def __init__(
        self,
        spec,
        table: ResultsTable,
        client,
        progress: Progress | None = None,
        on_rows: Callable[[list[dict]], None] | None = None,
    ) -> None:
        self.spec = spec
        self.table = table
        self.client = client
        self.progress = progress
        self.on_rows = on_rows
        self.study_hash = spec.study_hash()
        self.settings = scoring_settings(spec)
        self.evaluated = 0
        self.skipped = 0
        self._stored_before = set(table.rows)
        self._feasible = sum(1 for row in table.rows.values() if row["feasible"])
        self._warming = self._warm_up_workers()

    def _warm_up_workers(self) -> list:
        """Load the kernels on every worker now, while this process sets the search up, so
        that no generation waits for a worker's first load (about a second each). The
        futures are kept: a released future's task may never run."""
        try:
            workers = list(self.client.scheduler_info()["workers"])
        except Exception:  # noqa: BLE001 - a client without the query: the first task loads
            return []
        return [
            self.client.submit(warm_up, self.settings, workers=[w], pure=False) for w in workers
        ]

    def judge(self, row: dict) -> tuple[bool, str]:
        """Feasibility of a row under this study's constraints."""
        return judge(row, self.spec.constraints)

    def evaluate(
        self, value_sets: list[dict[str, float]], batch_size: int | None = None
    ) -> list[dict]:
        """Rows for parameter value sets (same order), evaluating only designs not yet stored.

        Raises:
            KeyboardInterrupt: after cancelling the outstanding tasks; every finished row is
                already in the table.
        """
        batch_size = self.spec.batch_size if batch_size is None else batch_size
        canonical = [{k: float(f"{v:.12g}") for k, v in values.items()} for values in value_sets]
        ids = [design_id(self.study_hash, values) for values in canonical]
        todo: dict[str, dict] = {}
        for identifier, values in zip(ids, canonical, strict=True):
            if identifier in self._stored_before:
                self._stored_before.discard(identifier)  # count each resumed design once
                self.skipped += 1
            elif identifier not in self.table:
                todo[identifier] = values
        if todo:
            if batch_size == SPREAD:
                batch_size = self.spread_batch(len(todo))
            self._run(list(todo.items()), batch_size)
        return [self.table.rows[identifier] for identifier in ids]

    def spread_batch(self, count: int) -> int:
        """Designs per task that give each worker thread about TASKS_PER_THREAD tasks."""
        try:
            threads = sum(self.client.nthreads().values())
        except Exception:  # noqa: BLE001 - a client without the query: one design per task
            return 1
        return max(1, -(-count // (TASKS_PER_THREAD * max(1, threads))))

    def _run(self, items: list[tuple[str, dict]], batch_size: int) -> None:
        from distributed import as_completed

        batches = [
            CandidateBatch(self.spec, items[start : start + batch_size])
            for start in range(0, len(items), batch_size)
        ]
        if self.progress:
            self.progress.add_total(len(items))
        submitted = self.client.map(score_candidates, batches, settings=self.settings, pure=False)
        futures = dict(zip(submitted, batches, strict=True))
        try:
            # Results come with the futures, gathered by as_completed's own coroutine: this
            # thread then only waits on a condition, where Ctrl-C lands cleanly. A per-future
            # result() waits in distributed's sync(), whose cancel callback can run before its
            # future exists and logs a NameError traceback when Ctrl-C comes at that moment.
            completed = as_completed(list(futures), with_results=True, raise_errors=False)
            for future, result in completed:
                batch = futures[future]
                if future.status == "finished":
                    rows = result
                else:  # a lost task fails its designs only
                    error = result[1] if isinstance(result, tuple) else result
                    reason = f"task failed: {type(error).__name__}: {error}"
                    rows = [
                        {"design_id": i, **v, "status": "failed", "reason": reason}
                        for i, v in batch.items
                    ]
                for row in rows:
                    row["feasible"], text = self.judge(row)
                    row["reason"] = text if row["status"] == "ok" else row["reason"]
                self.table.append(rows)
                self.evaluated += len(rows)
                self._feasible += sum(1 for row in rows if row["feasible"])
                if self.progress:
                    self.progress.advance(len(rows), self._feasible)
                if self.on_rows:
                    self.on_rows(rows)
        except BaseException:
            self.client.cancel(list(futures))
            raise
