"""Parallel, deterministic, resumable Monte-Carlo trials written to a JSON-lines file.

Determinism: one ``numpy.random.SeedSequence(seed)`` per run, spawned into one child per trial;
trial i always receives child i (``spawn_key == (i,)``), so results do not depend on the number of
workers, on completion order, on resuming, or on ``n_trials`` (a run can be extended later with the
same seed).

``trial_fn(index, seed_seq) -> dict`` must be picklable for ``workers > 1``: a module-level
function, or a ``functools.partial`` of one with picklable arguments (no lambdas, closures or
functions defined under ``if __name__ == "__main__"`` of a script run as ``python script.py``:
spawned workers re-import modules by name). Workers use the ``spawn`` start method (safe with
MuJoCo, OpenGL and threads), ignore SIGINT and SIGTERM (a Ctrl-C or a scheduler's SIGTERM to the
process group is handled by the parent alone), and exit on their own within a second if the parent
dies.

Files, written only by the parent process:

* ``out_path`` (e.g. ``trials.jsonl``): one JSON object per finished trial,
  ``{"trial": i, **result}``, or ``{"trial": i, "error": "<Type>: <message>"}`` when the trial
  raised. Each line is flushed and fsync'd as soon as the trial finishes. When an index appears
  twice, the last line wins.
* ``metadata_path(out_path)`` (``trials.run.json`` next to ``trials.jsonl``): seed, n_trials, config
  and the trial function's name, written atomically. A resume with a different seed or config, or
  with fewer trials than the stored run, is refused.
* ``lock_path(out_path)`` (``trials.lock``): held for the whole run; a second run into the same
  files is refused at once, and a killed run's lock never blocks its resume
  (testbed.runner.run_folder).

Faults: Ctrl-C or SIGTERM raise `RunInterrupted`; a full disk, a killed worker process or a lost Ray
task raise `RunStopped` (a RuntimeError). Both say how many trials are saved; every finished trial
is on disk and a resume continues from there, reproducing the uninterrupted run's records.

Backends: ``backend="local"`` (default) is the spawn process pool above
(testbed.runner.local_backend); ``backend="ray"`` runs the same trials as Ray tasks on a local Ray
instance or an existing cluster (``address``), see testbed.runner.ray_backend. The records do not
depend on the backend (the backend is not part of the metadata: a run can be resumed on the other
one).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import sys
from collections.abc import Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
from tqdm import tqdm

from testbed.runner import ray_backend, run_folder
from testbed.runner.atomic import append_line, is_storage_error
from testbed.runner.cli import RunStopped
from testbed.runner.environment import environment
from testbed.runner.local_backend import run_local
from testbed.runner.ray_backend import ClusterError
from testbed.runner.run_folder import (
    encode_error,
    encode_record,
    error_text,
    json_default,
    read_trials,
)
from testbed.runner.worker import RunWarmup
from testbed.sim import gl_backend  # noqa: F401  (first: a bad MUJOCO_GL must not break the trials, see there)

BACKENDS = ("local", "ray")


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; finished trials are on disk. ``str(exc)`` is the message for the
    user."""

    def __init__(self, saved: int, total: int):
        super().__init__(f"interrupted: {saved} of {total} trials saved; rerun with --resume")
        self.saved = saved
        self.total = total


class Children:
    """The run's SeedSequence children, made on demand:
    ``Children(seed)[i] == SeedSequence(seed).spawn(n)[i]``.

    (``spawn`` gives child i ``spawn_key=(i,)``; building them lazily keeps a large run's memory
    flat.)
    """

    def __init__(self, seed: int):
        self.seed = seed

    def __getitem__(self, i: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.seed, spawn_key=(int(i),))


def run_trials(
    trial_fn: Callable[[int, np.random.SeedSequence], dict],
    n_trials: int,
    seed: int,
    out_path,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
    chunk: int | None = None,
    *,
    overwrite: bool = False,
    config: dict | None = None,
    retry_errors: bool = False,
    backend: str = "local",
    address: str | None = None,
    warmup: Callable[[], object] | None = None,
    required: Iterable[str] = (),
    on_start: Callable[[], object] | None = None,
    lock=None,
) -> list[dict]:
    """Run trials 0..n_trials-1 (those not yet on disk), appending each record as soon as it
    finishes.

    Args:
      trial_fn: ``trial_fn(index, seed_seq) -> dict`` of JSON-serializable values (numpy scalars and
        arrays are converted); picklable when ``workers > 1`` (see the module doc).
      n_trials: number of trials (>= 1).
      seed: integer entropy of the run's SeedSequence.
      out_path: the trials JSON-lines file; its parent folder is created.
      workers: processes; None: ``os.cpu_count()``; 1: run in this process, no pool (same results).
        With ``backend="ray"``: the CPUs of the local Ray instance, or the most concurrent trials on
        a cluster (None: all its CPUs).
      resume: keep the finished trials in ``out_path`` and run only the missing ones.
      progress: show a tqdm bar on stderr.
      chunk: most trials submitted to the pool and not yet finished (default ``2 * workers``); what
        a Ctrl-C cancels.
      overwrite: start afresh even when ``out_path`` already holds trials.
      config: JSON-serializable description of the run, stored in the metadata; a resume must match
        it.
      retry_errors: on resume, rerun trials whose record is an error (otherwise they count as
        finished).
      backend: "local" (process pool) or "ray" (testbed.runner.ray_backend; needs the ``ray``
        extra).
      address: with ``backend="ray"``, an existing cluster's address ("auto", "ray://host:10001");
        None starts a local Ray instance for the run.
      warmup: ``warmup()`` is called once in each worker process before its first trial (imports,
        compiled kernels, per-process caches), so a worker's first trial costs what the others cost
        and trial timings measure trials; picklable like ``trial_fn``; it must not change what
        trials compute. Not called when trials run in this process (``workers=1``, or one trial
        left), where the first trial pays that cost as any serial loop does. If it raises, the trial
        it preceded gets the error record (and the worker's next trial tries again).
      required: fields every finished (non-error) record on disk must have; a stored record without
        them is refused with its file and line (a file damaged by hand or by another program).
      on_start: called once the files are checked and prepared, before the first trial (so that a
        CLI prints its banner only for a run that starts, and a refusal stays its only line).
      lock: the run's lock (`testbed.runner.run_folder.acquire`), already held by the caller for
        longer than the trials (e.g. until the results are written); None: taken and released here.

    Returns:
      Records ``{"trial": i, ...}`` for i in 0..n_trials-1, sorted by index, exactly as stored on
        disk.

    Raises:
      RunInterrupted: on Ctrl-C (a KeyboardInterrupt); finished trials are saved.
      RunStopped: (a RuntimeError) a worker process died (a segfault, the OOM killer), a Ray task
        was lost, or the disk is full; finished trials are saved.
      RunLocked: (a ValueError) another process is writing this run.
      ValueError: bad arguments, existing output without resume/overwrite, a resume mismatch, a
        damaged trials or metadata file, or ``backend="ray"`` without Ray installed.
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, (int, np.integer)) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; backends are {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError("address is for backend='ray' only")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    ray_workers = workers  # None on a cluster: all its CPUs
    workers = (os.cpu_count() or 1) if workers is None else workers
    n_trials, seed = int(n_trials), int(seed)
    out_path = Path(out_path)
    meta = {
        "format": run_folder.FORMAT,
        "seed": seed,
        "n_trials": n_trials,
        "config": json.loads(
            json.dumps(config if config is not None else {}, default=json_default)
        ),
        "trial_fn": _describe(trial_fn),
        "environment": environment(),
    }
    if backend == "ray":
        try:
            ray_backend.require()  # before any file is touched
        except ImportError as exc:
            raise ValueError(str(exc)) from None
    if (
        backend == "ray" or workers > 1
    ):  # sent to other processes: checked before any file is touched
        _check_picklable(trial_fn)
        _check_picklable(warmup, "warmup")
    own = lock is None
    if own:
        lock = run_folder.acquire(out_path)
    try:
        return _run_locked(
            _Run(
                trial_fn=trial_fn,
                n_trials=n_trials,
                seed=seed,
                out_path=out_path,
                workers=workers,
                ray_workers=ray_workers,
                resume=resume,
                progress=progress,
                chunk=chunk,
                overwrite=overwrite,
                meta=meta,
                retry_errors=retry_errors,
                backend=backend,
                address=address,
                warmup=warmup,
                required=tuple(required),
                on_start=on_start,
            )
        )
    finally:
        if own:
            lock.release()


@dataclasses.dataclass(frozen=True)
class _Run:
    """`run_trials`'s arguments once checked (``workers`` resolved, ``ray_workers`` as given,
    ``meta`` the metadata a resume must match)."""

    trial_fn: Callable[[int, np.random.SeedSequence], dict]
    n_trials: int
    seed: int
    out_path: Path
    workers: int
    ray_workers: int | None
    resume: bool
    progress: bool
    chunk: int | None
    overwrite: bool
    meta: dict
    retry_errors: bool
    backend: str
    address: str | None
    warmup: Callable[[], object] | None
    required: tuple[str, ...]
    on_start: Callable[[], object] | None


def _run_locked(run: _Run) -> list[dict]:
    trial_fn, n_trials, out_path, workers = run.trial_fn, run.n_trials, run.out_path, run.workers
    try:
        records = run_folder.prepare(out_path, run.meta, run.resume, run.overwrite, run.required)
    except OSError as exc:
        if not is_storage_error(exc):
            raise
        raise RunStopped(
            f"cannot write {exc.filename or out_path}: {exc.strerror}; no trial ran; "
            f"free space in '{out_path.parent}' and rerun"
        ) from None
    if run.on_start is not None:
        run.on_start()
    warm = RunWarmup(run.warmup, os.urandom(8).hex()) if run.warmup is not None else None
    children = Children(run.seed)
    todo = [
        i
        for i in range(n_trials)
        if i not in records or (run.retry_errors and "error" in records[i])
    ]
    total_done = n_trials - len(todo)
    bar = tqdm(
        total=n_trials, initial=total_done, file=sys.stderr, disable=not run.progress, unit="trial"
    )

    def saved() -> int:  # from the file itself, which is what a resume will see
        return sum(1 for i in read_trials(out_path) if i < n_trials)

    try:
        with open(out_path, "ab") as out:

            def save(index: int, line: bytes) -> None:
                append_line(out, line)
                records[index] = json.loads(line)
                bar.update(1)

            if run.backend == "ray":
                if todo:
                    ray_backend.run_ray(
                        trial_fn,
                        todo,
                        children,
                        run.ray_workers,
                        run.chunk,
                        save,
                        run.address,
                        warm,
                    )
            elif workers == 1 or len(todo) <= 1:
                for i in todo:
                    try:
                        result = trial_fn(i, children[i])
                    except Exception as exc:  # noqa: BLE001 - recorded, the caller decides
                        save(i, encode_error(i, exc))
                    else:
                        save(i, encode_record(i, result))
            else:
                run_local(trial_fn, todo, children, workers, run.chunk or 2 * workers, save, warm)
    except KeyboardInterrupt:
        raise RunInterrupted(saved(), n_trials) from None
    except BrokenProcessPool as exc:
        raise RunStopped(
            f"a worker process died ({' '.join(str(exc).split()).rstrip('.')}: killed, e.g. by "
            f"the out-of-memory killer?); {saved()} of {n_trials} trials saved in "
            f"'{out_path.parent}'; rerun with --resume"
        ) from None
    except ClusterError as exc:
        raise RunStopped(
            f"{exc}; {saved()} of {n_trials} trials saved in '{out_path.parent}'; "
            "rerun with --resume"
        ) from None
    except OSError as exc:
        if not is_storage_error(exc):
            raise
        raise RunStopped(
            f"cannot write {exc.filename or out_path}: {exc.strerror}; {saved()} of {n_trials} "
            f"trials saved in '{out_path.parent}'; free space there and rerun with --resume"
        ) from None
    finally:
        bar.close()
    return [records[i] for i in range(n_trials)]


def _check_picklable(fn, name: str = "trial_fn") -> None:
    try:
        pickle.dumps(fn)
    except Exception as exc:  # noqa: BLE001 - pickling raises many types
        raise ValueError(
            f"{name} cannot be sent to worker processes ({error_text(exc)}); use a module-level "
            "function or a functools.partial of one, or workers=1"
        ) from None


def _describe(fn) -> str:
    inner = getattr(fn, "func", fn)  # functools.partial
    return f"{getattr(inner, '__module__', '?')}.{getattr(inner, '__qualname__', repr(inner))}"
