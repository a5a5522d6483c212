"""Ray backend of the Monte-Carlo runner: the same trials, the same seeds, the same trials file, on
a cluster.

``testbed.runner.pool.run_trials(..., backend="ray")`` hands its missing trials to `run_ray`: each
trial is one Ray task (``num_cpus=1``) that calls ``trial_fn(index, child_seed)`` with the runner's
SeedSequence child and returns the encoded JSON line (an error line if the trial raised, exactly as
the local backend writes it). The driver collects tasks with ``ray.wait`` as they finish and appends
the lines to ``trials.jsonl`` itself, so the file format, the resume and the results are those of
the local backend; a run started on a cluster can be resumed locally and vice versa.

Cluster: ``address=None`` starts a local Ray instance with ``num_cpus=workers`` and shuts it down
after the run; ``address="auto"`` (a node where ``ray start`` ran) or ``"ray://host:10001"`` /
``"host:6379"`` connects to an existing cluster and leaves it running. If Ray is already initialized
in this process (e.g. `session` around several runs), that instance is used and left alone. Workers
must be able to import this package: on a local instance and on clusters with a shared filesystem
(e.g. Slurm) the repository root is put on the workers' ``PYTHONPATH``; otherwise install the
package on every node.

A lost worker or node: Ray re-runs the task (``max_retries``; a trial is a pure function of its
seed, so a re-run gives the same record). If it still fails, `ClusterError` is raised with the
finished trials saved (``--resume`` continues). ``import ray`` happens only here, only when this
backend is used.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from pathlib import Path

from testbed.runner.run_folder import encode_error, encode_record

_ROOT = str(Path(__file__).resolve().parents[2])  # repository root: what workers must import from
_MAX_RETRIES = 3  # re-runs of a task whose worker or node died
INSTALL_HINT = "pip install -e '.[ray]'  (or: pip install 'ray[default]>=2.40')"


class ClusterError(RuntimeError):
    """A Ray task failed for a reason other than its trial raising (worker or node lost, object
    lost)."""


def require():
    """Import Ray, or raise ``ImportError`` with a one-line message that says how to install it."""
    try:
        # optional: the [ray] extra
        import ray  # noqa: PLC0415
    except ImportError as exc:
        raise ImportError(
            f"the ray backend needs Ray, which is not installed ({exc}); {INSTALL_HINT}"
        ) from None
    return ray


def encoded_trial(trial_fn, index: int, seed_seq, warmup=None) -> bytes:
    """One trial, run where the task runs, as the line the trials file gets (an error line if it
    raised).

    ``warmup`` (a `testbed.runner.worker.RunWarmup`) runs first, once per Ray worker process and
    run.
    """
    try:
        if warmup is not None:
            warmup.once()
        result = trial_fn(index, seed_seq)
    except Exception as exc:  # noqa: BLE001 - recorded, as the local backend does
        return encode_error(index, exc)
    return encode_record(index, result)


def _runtime_env() -> dict:
    path = os.environ.get("PYTHONPATH", "")
    return {"env_vars": {"PYTHONPATH": _ROOT + (os.pathsep + path if path else "")}}


@contextlib.contextmanager
def session(address: str | None = None, workers: int | None = None):
    """Ray for the duration of the block: connect to ``address`` or start a local instance.

    Yields the number of CPUs Ray offers. Shuts down only what it started (an instance already
    initialized in this process is reused and left running).
    """
    ray = require()
    started = not ray.is_initialized()
    if started:
        kwargs = dict(runtime_env=_runtime_env(), logging_level="ERROR", log_to_driver=True)
        main = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGTERM) if main else None
        if address is None:
            ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, **kwargs)
        else:
            ray.init(address=address, **kwargs)
        if main and previous is not None:
            # ray.init turns SIGTERM into sys.exit; keep the caller's handler (the CLI's: SIGTERM is
            # a Ctrl-C, so a scheduler's SIGTERM saves the finished trials and exits 130). Ray is
            # shut down on the way out of this block either way.
            signal.signal(signal.SIGTERM, previous)
    try:
        yield max(1, int(ray.cluster_resources().get("CPU", 1)))
    finally:
        if started:
            ray.shutdown()


def run_ray(
    trial_fn,
    todo: list[int],
    children,
    workers: int | None,
    in_flight: int | None,
    save,
    address: str | None = None,
    warmup=None,
) -> None:
    """Run trials ``todo`` as Ray tasks, at most ``in_flight`` submitted at a time; ``save`` each
    line.

    Args:
      trial_fn: ``trial_fn(index, seed_seq) -> dict`` (sent once to the object store).
      todo: trial indices to run.
      children: the run's SeedSequence children (trial i gets ``children[i]``).
      workers: CPUs of a local instance started here (None: all cores); on an existing cluster, the
        most trials running at once (None: all its CPUs).
      in_flight: most tasks submitted and not yet finished (None: twice the CPUs used).
      save: ``save(index, line)``, called in the driver as each trial finishes.
      address: an existing cluster's address, or None for a local instance.
      warmup: a `testbed.runner.worker.RunWarmup`, called once per worker process before its first
        trial.

    Raises:
      ClusterError: a task failed for a reason other than its trial raising; finished trials are
        saved.
    """
    ray = require()
    with session(address, workers) as cpus:
        used = min(workers, cpus) if workers else cpus
        limit = in_flight or 2 * used
        task = ray.remote(num_cpus=1, max_retries=_MAX_RETRIES)(encoded_trial)
        fn_ref, warm_ref = ray.put(trial_fn), ray.put(warmup)
        pending: dict = {}
        queue = iter(todo)
        # On an interrupt or a ClusterError the tasks still pending are not cancelled: leaving
        # `session` disconnects this driver, and Ray then kills the job's workers (on a local
        # instance and on a cluster alike; in a session the caller keeps open, they run to the end
        # and are discarded). ray.cancel is avoided on purpose: in Ray 2.61 a cancel racing with the
        # task's reply aborts the driver ("Check failed: it != submissible_tasks_.end() Tried to
        # complete task that was not pending", task_manager.cc), exit 1 instead of the CLI's 130;
        # reproduced in 1 of 12 interrupted runs on a loaded 2-core machine (ray-project/ray PR
        # #54798 fixes the retry path of the same race, not this one).
        for i in queue:
            pending[task.remote(fn_ref, i, children[i], warm_ref)] = i
            if len(pending) >= limit:
                break
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                i = pending.pop(ref)
                try:
                    line = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise ClusterError(
                        f"Ray task of trial {i} failed: {' '.join(str(exc).split())[:500]}"
                    ) from None
                save(i, line)
                nxt = next(queue, None)
                if nxt is not None:
                    pending[task.remote(fn_ref, nxt, children[nxt], warm_ref)] = nxt
