"""The files of a run on disk: the trials file, its metadata sidecar, and the lock that keeps runs
apart.

* ``trials.jsonl``: one JSON object per finished trial (see testbed.runner.pool); appended to, never
  rewritten.
* ``trials.run.json`` (:func:`metadata_path`): seed, n_trials, config, the trial function's name
  and the software it ran with (testbed.runner.environment), written atomically
  (testbed.runner.atomic).
* ``trials.lock`` (:func:`lock_path`): held (``fcntl.flock`` through the ``filelock`` package) by
  the run that writes the folder, from before it reads anything until its last trial is saved. A
  second run into the same folder is refused at once (:class:`RunLocked`). The kernel drops the lock
  when its process dies, so a lock left by a killed run (kill -9, the OOM killer, a lost node) never
  blocks the resume.

Every refusal names the file (and the line) and says how to repair it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import filelock
import numpy as np

from testbed.runner.atomic import write_text_atomic
from testbed.runner.cli import UsageError, at_cli_exit
from testbed.runner.environment import software_change

FORMAT = 1  # version of the metadata sidecar
_REPAIR = "delete that line (its trial is rerun by --resume) or restore the file"


class RunLocked(ValueError):
    """Another process is writing the run in this folder."""


def metadata_path(out_path) -> Path:
    """The metadata sidecar of a trials file: ``trials.jsonl`` -> ``trials.run.json``."""
    out_path = Path(out_path)
    return out_path.with_name(out_path.stem + ".run.json")


def lock_path(out_path) -> Path:
    """The lock file of a trials file: ``trials.jsonl`` -> ``trials.lock``."""
    out_path = Path(out_path)
    return out_path.with_name(out_path.stem + ".lock")


def acquire(out_path) -> filelock.BaseFileLock:
    """Take the run's lock, or raise :class:`RunLocked` at once if another process holds it."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(lock_path(out_path))
    try:
        lock.acquire(timeout=0)
    except filelock.Timeout:
        raise RunLocked(
            f"'{out_path.parent}' is in use by another run (it holds {lock_path(out_path).name}); "
            "wait for that run to finish, or choose another --out"
        ) from None
    return lock


def claim(folder) -> filelock.BaseFileLock:
    """A CLI's :func:`acquire` of the run in ``folder``, released when the CLI ends (``cli_main``;
    else when the process ends); a folder in use is a one-line UsageError."""
    try:
        lock = acquire(Path(folder) / "trials.jsonl")
    except RunLocked as err:
        raise UsageError(str(err)) from None
    at_cli_exit(lambda: lock.release(force=True))
    return lock


def check_resumable(folder) -> None:
    """``--resume``: ``folder`` holds a run (a readable metadata file), so a mistyped ``--out`` is
    no new run."""
    folder = Path(folder)
    meta = metadata_path(folder / "trials.jsonl")
    if not folder.is_dir():
        raise UsageError(
            f"--resume: there is no run folder '{folder}' (check --out, or drop --resume to start "
            "one)"
        )
    if not meta.exists():
        raise UsageError(
            f"--resume: '{folder}' holds no run (no {meta.name}; check --out, or drop --resume to "
            "start one)"
        )
    try:
        read_metadata(meta)
    except ValueError as err:
        raise UsageError(f"--resume: {err}") from None


def error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def json_default(obj):
    """``json.dumps(default=...)`` for numpy scalars and arrays and paths."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"Object of type {type(obj).__name__} is not JSON serializable")


def encode_record(index: int, result) -> bytes:
    """One line for the trials file; a result that is not a JSON-able dict becomes an error
    record."""
    try:
        if not isinstance(result, dict):
            raise TypeError(f"trial_fn must return a dict, got {type(result).__name__}")
        if "trial" in result:
            raise ValueError("trial_fn's result must not contain the key 'trial'")
        line = json.dumps({"trial": index, **result}, default=json_default)
    except (TypeError, ValueError) as exc:
        line = json.dumps({"trial": index, "error": error_text(exc)})
    return (line + "\n").encode()


def encode_error(index: int, exc: BaseException) -> bytes:
    """The error line of a trial that raised ``exc``."""
    return (json.dumps({"trial": index, "error": error_text(exc)}) + "\n").encode()


def read_trials(out_path, repair: bool = False, required: Iterable[str] = ()) -> dict[int, dict]:
    """Records of a trials file by trial index (the last line for an index wins).

    A truncated last line (a crash mid-write) is ignored; with ``repair=True`` it is also cut from
    the file so that later appends start on a fresh line. Any other unreadable line is an error, as
    is a record (other than an error record) that lacks one of the ``required`` fields.

    Args:
      out_path: the trials file; a missing file reads as empty.
      repair: truncate the file after its last complete line.
      required: fields every finished (non-error) record must have.

    Returns:
      ``{trial index: record}``.

    Raises:
      ValueError: ``FILE:LINE: ...`` with what is wrong and how to repair it.
    """
    out_path = Path(out_path)
    if not out_path.exists():
        return {}
    data = out_path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    required = tuple(required)
    records: dict[int, dict] = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            index = record["trial"]
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(
                f"{out_path}:{number}: unreadable trial record ({error_text(exc)}); {_REPAIR}"
            ) from None
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise ValueError(f"{out_path}:{number}: bad trial index {index!r}; {_REPAIR}")
        missing = [k for k in required if k not in record] if "error" not in record else []
        if missing:
            raise ValueError(
                f"{out_path}:{number}: the record of trial {index} lacks the field"
                f"{'s' if len(missing) > 1 else ''} {', '.join(missing)}; {_REPAIR}"
            )
        records[index] = record
    if tail and repair:
        with open(out_path, "r+b") as f:
            f.truncate(len(data) - len(tail))
            f.flush()
            os.fsync(f.fileno())
    return records


def read_metadata(meta_path) -> dict:
    """The metadata sidecar as a dict, or ValueError naming the file and what to do."""
    meta_path = Path(meta_path)
    fix = (
        "restore it, or start the run afresh "
        "(python -m testbed.run ... --overwrite: deletes its trials)"
    )
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise ValueError(f"no metadata file {meta_path}") from None
    except (OSError, ValueError) as exc:
        raise ValueError(f"{meta_path} is unreadable ({error_text(exc)}); {fix}") from None
    missing = [
        k for k in ("seed", "n_trials", "config") if not isinstance(meta, dict) or k not in meta
    ]
    if missing:
        raise ValueError(f"{meta_path} is incomplete (no {', '.join(missing)}); {fix}")
    if (
        isinstance(meta["n_trials"], bool)
        or not isinstance(meta["n_trials"], int)
        or meta["n_trials"] < 1
        or isinstance(meta["seed"], bool)
        or not isinstance(meta["seed"], int)
        or meta["seed"] < 0
        or not isinstance(meta["config"], dict)
    ):
        raise ValueError(
            f"{meta_path} is damaged (seed, n_trials or config of the wrong type); {fix}"
        )
    return meta


def prepare(
    out_path: Path, meta: dict, resume: bool, overwrite: bool, required=()
) -> dict[int, dict]:
    """Check the output against the requested mode, write the metadata, return the finished records.

    Call with the run's lock held.
    """
    meta_path = metadata_path(out_path)
    has_trials = out_path.exists() and out_path.stat().st_size > 0
    if resume and has_trials:
        if not meta_path.exists():
            raise ValueError(
                f"cannot resume: {out_path} has trials but no metadata file {meta_path}"
            )
        try:
            stored = read_metadata(meta_path)
        except ValueError as exc:
            raise ValueError(f"cannot resume: {exc}") from None
        for key in ("seed", "config"):
            if stored.get(key) != meta[key]:
                raise ValueError(
                    f"cannot resume: {key} differs from the stored run ({meta_path}): "
                    f"stored {json.dumps(stored.get(key))}, requested {json.dumps(meta[key])}"
                )
        change = software_change(stored.get("environment"), meta["environment"])
        if change:
            raise ValueError(
                f"cannot resume: its trials were made with other software ({change}; "
                f"{meta_path}), and the same seed need not give the same walk; install the stored "
                "versions, or start afresh with --overwrite"
            )
        done = read_trials(out_path, repair=True, required=required)
        beyond = [i for i in done if i >= meta["n_trials"]]
        if beyond:
            least = max(stored["n_trials"], max(beyond) + 1)
            raise ValueError(
                f"cannot resume with {meta['n_trials']} trials: {out_path} holds {len(beyond)} "
                f"trials beyond them (of a {stored['n_trials']}-trial run), and a resume keeps "
                f"every stored trial (give --trials {least} or more)"
            )
    elif has_trials and not resume and not overwrite:
        raise ValueError(
            f"{out_path} already holds trials; continue them with --resume, or start afresh "
            "with --overwrite (deletes them)"
        )
    else:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        with open(out_path, "wb") as f:  # empty, durable, before the metadata says a run is here
            os.fsync(f.fileno())
        done = {}
    write_text_atomic(meta_path, json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return done
