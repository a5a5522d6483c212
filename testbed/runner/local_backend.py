"""The local backend of `testbed.runner.pool.run_trials`: trials in a spawn process pool, at most
``in_flight`` submitted at a time, each saved by the caller's ``save`` as it completes (the Ray
backend is testbed.runner.ray_backend)."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from testbed.runner.run_folder import encode_error, encode_record
from testbed.runner.worker import RunWarmup, init_worker, worker_trial


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's processes so shutdown does not wait for running trials (SIGTERM is ignored
    there)."""
    for process in list(getattr(pool, "_processes", {}).values()):
        if process.is_alive():
            process.kill()


def run_local(
    trial_fn,
    todo: list[int],
    children,
    workers: int,
    in_flight: int,
    save,
    warmup: RunWarmup | None = None,
) -> None:
    """Submit at most ``in_flight`` trials at a time to a spawn pool; save each as it completes."""
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(todo)),
        mp_context=context,
        initializer=init_worker,
        initargs=(os.getpid(),),
    )
    pending: dict[Future, int] = {}
    queue = iter(todo)
    clean = False
    try:
        for i in queue:
            pending[pool.submit(worker_trial, warmup, trial_fn, i, children[i])] = i
            if len(pending) >= in_flight:
                break
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                i = pending.pop(future)
                exc = future.exception()
                if isinstance(exc, BrokenProcessPool):
                    raise exc
                if exc is not None and not isinstance(exc, Exception):
                    # KeyboardInterrupt or SystemExit inside the trial: not the trial's error
                    raise exc
                save(
                    i,
                    encode_error(i, exc) if exc is not None else encode_record(i, future.result()),
                )
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(worker_trial, warmup, trial_fn, nxt, children[nxt])] = nxt
        clean = True
    finally:
        if not clean:
            for future in pending:
                future.cancel()
            _kill_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)
