"""What runs in a pool worker process: its setup (signals left to the parent, a watchdog that ends
it when the parent dies), the run's warm-up once per process, and the trial itself."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from collections.abc import Callable

_WATCHDOG_S = 0.5  # seconds between a worker's checks that its parent is alive


def init_worker(parent: int) -> None:
    """Worker setup: leave Ctrl-C and SIGTERM to the parent, and exit if the parent dies (e.g.
    SIGKILL).

    ``parent`` is the pool owner's pid, passed in rather than read here: a parent killed while
    this worker was still starting up has already left it to another parent, and a watchdog that
    took that one for its own would never fire (the worker then waited forever on its task queue).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCHDOG_S)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watchdog").start()


@dataclasses.dataclass(frozen=True)
class RunWarmup:
    """A run's ``warmup`` and a token of the run: a worker that serves several runs warms up once
    for each."""

    fn: Callable[[], object]
    token: str

    def once(self) -> None:
        """``fn()`` unless this worker process has already warmed up for this run (the Ray tasks
        call it too)."""
        if self.token not in _warmed:
            # if it raises, this trial's record is the error, and the next trial tries again
            self.fn()
            _warmed.add(self.token)


_warmed: set[str] = set()  # tokens of the runs this worker process has warmed up for


def worker_trial(warmup: RunWarmup | None, trial_fn, index: int, seed_seq):
    """``trial_fn(index, seed_seq)`` in a worker process, after ``warmup.fn()`` once per process and
    run."""
    if warmup is not None:
        warmup.once()
    return trial_fn(index, seed_seq)
