"""Run one task over many sessions on a Dask cluster, and keep every row as it finishes.

    outcome = run_batch("fit", paths, {"mode": "per_level"}, "results.parquet")              # local
    outcome = run_batch("fit", paths, settings, out, scheduler="tcp://10.0.0.5:8786")       # cluster

Without `scheduler`, a `distributed.LocalCluster` is started: processes (the kernels are
CPU-bound and hold the GIL between compiled calls), one thread each, one worker per core unless
`workers` says otherwise, BLAS pools at one thread. With `scheduler`, the existing cluster's
workers must have the same damper-workbench installed and see the session paths.

Sessions already done with the same settings hash are skipped. Each session is one task
(`tasks.run_task`, by path); rows come back through `as_completed` in the order they finish,
and those that finished together are written to the results store (one durable file) before
the next are taken. Ctrl-C (or SIGTERM, see the
command) cancels what is still queued or running, consolidates the rows kept and returns an
outcome marked `interrupted`; rerunning the same command runs only the rest.
"""
from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from sessions.version import __version__
from workbench.batch import tasks
from workbench.batch.progress import BatchProgress
from workbench.batch.results import ResultsStore
from workbench.batch.settings import settings_hash
from workbench.errors import UserError

#: environment of the local cluster's worker processes: one thread per BLAS / OpenMP pool
CONNECT_TIMEOUT = "20s"
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1"}


@dataclass
class BatchOutcome:
    out: Path
    task: str
    settings_hash: str
    sessions: int          # named on the command line
    skipped: int           # already done with these settings
    ok: int                # finished in this run
    failed: int
    remaining: int         # not finished (interrupted)
    interrupted: bool
    seconds: float


def local_cluster(workers: int | None = None, **kwargs):
    """The default cluster: processes, one thread each, BLAS pools at one thread."""
    from distributed import LocalCluster

    n = int(workers or os.cpu_count() or 1)
    options = dict(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                   env=dict(WORKER_ENV), silence_logs=logging.CRITICAL)
    options.update(kwargs)
    return LocalCluster(**options)


def _client_for(stack: ExitStack, scheduler: str | None, workers: int | None, client):
    from distributed import Client

    if client is not None:
        return client
    if scheduler:
        try:
            return stack.enter_context(Client(scheduler, timeout=CONNECT_TIMEOUT))
        except (OSError, ValueError, TypeError) as exc:
            raise UserError(f"cannot reach the Dask scheduler at {scheduler} "
                            f"({tasks.one_line(exc)})") from None
    cluster = stack.enter_context(local_cluster(workers))
    return stack.enter_context(Client(cluster))


def _row_of(future, result, task: str, path: str, settings: dict, key_hash: str) -> dict:
    """The task's row; a row saying why when the task never returned one (its worker died,
    it was cancelled, the cluster lost it)."""
    if future.status == "finished" and isinstance(result, dict):
        return result
    if isinstance(result, BaseException):
        reason = f"the cluster lost the task ({tasks.one_line(result)})"
    else:
        reason = f"the task ended as {future.status}"
    return tasks.failed_row(task, path, settings, reason, key_hash)


def run_batch(task: str, paths: Sequence[str | os.PathLike], settings: dict | None,
              out: str | os.PathLike, *, scheduler: str | None = None, workers: int | None = None,
              client=None, retry_failed: bool = False, progress: bool = True,
              on_row: Callable[[dict], None] | None = None,
              say: Callable[[str], None] | None = None) -> BatchOutcome:
    """Run `task` on every session of `paths` not yet done in `out`; see the module doc.

    `client`: an existing `distributed.Client` to use (it is not closed). `on_row(row)` is
    called after each row is stored (a KeyboardInterrupt raised there is an interrupt)."""
    t0 = time.perf_counter()
    spec = tasks.get_task(task)
    why = spec.unavailable()
    if why:
        raise UserError(why)
    try:
        settings = spec.normalise(settings or {})
    except ValueError as exc:
        raise UserError(str(exc)) from None
    key_hash = settings_hash(task, settings)
    say = say or (lambda line: None)
    all_paths = [str(Path(os.path.abspath(p))) for p in paths]
    with ResultsStore(out) as store:
        done = store.done_keys(retry_failed=retry_failed)
        pending = [p for p in all_paths if (p, key_hash) not in done]
        skipped = len(all_paths) - len(pending)
        outcome = BatchOutcome(store.out, task, key_hash, len(all_paths), skipped, 0, 0,
                               len(pending), False, 0.0)
        if skipped:
            say(f"{skipped} of {len(all_paths)} session(s) already done with these settings "
                f"({key_hash[:12]}): skipped")
        if not pending:
            store.consolidate()
            outcome.seconds = time.perf_counter() - t0
            return outcome
        bar = BatchProgress(len(pending), desc=f"batch {task}", enabled=progress)
        futures = []
        try:
            with ExitStack() as stack:
                c = _client_for(stack, scheduler, workers, client)
                from distributed import as_completed

                if not c.scheduler_info().get("workers"):
                    say(f"the scheduler at {c.scheduler.address} has no worker yet; the "
                        "sessions wait for one")

                run_id = uuid.uuid4().hex[:8]
                keys = [f"{task}-{run_id}-{k:06d}-{Path(p).name}" for k, p in enumerate(pending)]
                futures = c.map(tasks.run_task, [task] * len(pending), pending,
                                [settings] * len(pending), [key_hash] * len(pending),
                                [__version__] * len(pending), key=keys, pure=False)
                path_of = {f.key: p for f, p in zip(futures, pending)}
                try:
                    finished = as_completed(futures, with_results=True, raise_errors=False)
                    for batch in finished.batches():
                        rows = [_row_of(f, r, task, path_of[f.key], settings, key_hash)
                                for f, r in batch]
                        for f, _r in batch:
                            f.release()
                        store.append_rows(rows)
                        for row in rows:
                            bar.update(row)
                            outcome.ok, outcome.failed = bar.ok, bar.failed
                            outcome.remaining = bar.remaining
                            if on_row is not None:
                                on_row(row)
                except KeyboardInterrupt:
                    outcome.interrupted = True
                    c.cancel([f for f in futures if not f.done()])
        except KeyboardInterrupt:            # while the cluster started or closed
            outcome.interrupted = True
        finally:
            bar.close()
            store.consolidate()
        outcome.seconds = time.perf_counter() - t0
        return outcome
