"""Argument checks for the command-line tools: one clear line per mistake, exit code 2, no
traceback.

Call the checks after argparse has parsed the arguments (not as argparse ``type=`` callables:
argparse replaces a ValueError's message with its own). Each check returns the normalized value.
Every range is bounded on both sides (a huge ``--trials`` would otherwise hang allocating memory, a
huge ``--dmax`` overflow the analytic bounds), and the message names the option and the allowed
range.

:class:`ArgumentParser` is argparse's parser with one-line errors
(``error: argument --seed: invalid int value: 'x'``, exit 2) instead of the usage block;
:func:`cli_main` turns the CLI's own errors into one line.

Exit codes of every CLI: 0 ok; 2 bad usage (one line on stderr); 75 stopped by the environment (a
full disk, a killed worker process, a lost Ray node: finished trials are saved, fix the cause and
rerun with ``--resume``); 130 interrupted (Ctrl-C or SIGTERM; finished trials are saved).
"""

from __future__ import annotations

import argparse
import errno
import math
import numbers
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

from testbed.runner.atomic import is_storage_error

_EXIT_USAGE = 2  # argparse's exit code for bad usage
EXIT_STOPPED = 75  # EX_TEMPFAIL (sysexits.h): the environment stopped the run; rerun with --resume
_EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell convention

MAX_TRIALS = 1_000_000  # trials of one run (a run stores and aggregates every record in memory)
MAX_STEPS = 10_000  # horizon K (0.33 s steps: 55 simulated minutes per trial)
MAX_DMAX = 10.0  # m/s of COM velocity change per push (the walker falls well below 1 m/s)
MAX_SEED = 2**64 - 1
WORKERS_PER_CPU = (
    4  # local processes per CPU at most (more only costs memory: trials are CPU-bound)
)
MAX_WORKERS = 100_000  # any backend (a Ray cluster's concurrent trials included)


class UsageError(ValueError):
    """A bad command-line value; its message is one line meant for the user."""


class RunStopped(RuntimeError):
    """The environment stopped a run (a full disk, a killed worker, a lost node); finished trials
    are saved.

    ``str(exc)`` is one line for the user, with what to do (typically: fix the cause, rerun with
    --resume).
    """


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (``error: <message>``, exit 2) instead of the usage block."""

    def error(self, message):  # noqa: D401 - argparse's hook
        print(f"error: {_one_line(message)} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(_EXIT_USAGE)


def _number(name: str, x) -> float:
    if isinstance(x, bool):
        raise UsageError(f"{name} must be a number, got {x!r}")
    if isinstance(x, str):
        try:
            x = float(x)
        except ValueError:
            raise UsageError(f"{name} must be a number, got {x!r}") from None
    if not isinstance(x, numbers.Real):
        raise UsageError(f"{name} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise UsageError(f"{name} must be finite, got {x}")
    return x


def check_integer(name: str, n, minimum: int, maximum: int | None = None) -> int:
    """An integer option in [minimum, maximum] (no upper limit if ``maximum`` is None).

    Args:
      name: the option's name in the error message.
      n: the value (an integer, or a string that parses as one; bools are refused).
      minimum: smallest allowed value.
      maximum: largest allowed value, or None.

    Raises:
      UsageError: ``n`` is not an integer in the allowed range.
    """
    if isinstance(n, str):
        try:
            n = int(n)
        except ValueError:
            raise UsageError(f"{name} must be an integer, got {n!r}") from None
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise UsageError(f"{name} must be an integer, got {n!r}")
    n = int(n)
    allowed = (
        f"integers from {minimum} to {maximum}" if maximum is not None else f"integers >= {minimum}"
    )
    if n < minimum:
        raise UsageError(f"{name} must be >= {minimum}, got {n} (allowed: {allowed})")
    if maximum is not None and n > maximum:
        raise UsageError(f"{name} must be <= {maximum}, got {n} (allowed: {allowed})")
    return n


def check_number(name: str, x, low: float, high: float) -> float:
    """A finite number in [low, high]."""
    x = _number(name, x)
    if not low <= x <= high:
        raise UsageError(f"{name} must be in [{low:g}, {high:g}], got {x:g}")
    return x


def check_seed(seed) -> int:
    """Seed of a run's SeedSequence: an integer in [0, 2**64 - 1]."""
    return check_integer("seed", seed, 0, MAX_SEED)


def check_dmax(x, allow_zero: bool = False) -> float:
    """Push magnitude bound: finite and > 0 (>= 0 with ``allow_zero``, for "no pushes")."""
    x = _number("dmax", x)
    interval = f"{'[0' if allow_zero else '(0'}, {MAX_DMAX:g}] m/s"
    if x < 0 or (x == 0 and not allow_zero):
        raise UsageError(f"dmax must be {'>= 0' if allow_zero else '> 0'}, got {x:g}")
    if x > MAX_DMAX:
        raise UsageError(f"dmax must be <= {MAX_DMAX:g} m/s, got {x:g} (allowed: {interval})")
    return x


def check_alpha(a) -> float:
    """DTCBF rate alpha in (0, 1]."""
    a = _number("alpha", a)
    if not 0.0 < a <= 1.0:
        raise UsageError(f"alpha must be in (0, 1], got {a:g}")
    return a


def check_risk(eps) -> float:
    """Risk level (a probability) in (0, 1)."""
    eps = _number("risk", eps)
    if not 0.0 < eps < 1.0:
        raise UsageError(f"risk must be in (0, 1), got {eps:g}")
    return eps


def check_trials(n) -> int:
    """Number of Monte-Carlo trials, an integer in [1, MAX_TRIALS]."""
    return check_integer("trials", n, 1, MAX_TRIALS)


def check_steps(k) -> int:
    """Steps per trial K, an integer in [1, MAX_STEPS]."""
    return check_integer("steps", k, 1, MAX_STEPS)


def max_workers() -> int:
    """The most local worker processes a CLI accepts: ``WORKERS_PER_CPU`` per CPU."""
    return WORKERS_PER_CPU * (os.cpu_count() or 1)


def check_workers(w, maximum: int | None = None) -> int | None:
    """Worker processes, an integer in [1, maximum], or None for one per CPU.

    ``maximum`` defaults to ``MAX_WORKERS``, a bound for any machine; the CLIs that start local
    processes pass :func:`max_workers` (this machine's CPUs).
    """
    return (
        None
        if w is None
        else check_integer("workers", w, 1, MAX_WORKERS if maximum is None else maximum)
    )


def check_choice(name: str, value, choices: Iterable):
    """``value`` must be one of ``choices``; the message lists them."""
    choices = list(choices)
    if value not in choices:
        listed = ", ".join(str(c) for c in choices)
        raise UsageError(f"unknown {name} {str(value)!r}; choices are {listed}")
    return value


def check_out_dir(path, option: str = "--out") -> Path:
    """Output folder: created if missing and proven writable by writing (and removing) a temporary
    file."""
    folder = Path(path)
    if str(path) == "":
        raise UsageError(f"{option} is empty; give an output folder")
    try:
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "it is a file, not a folder")
        folder.mkdir(parents=True, exist_ok=True)
        if not folder.is_dir():
            raise NotADirectoryError("not a folder")
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-") as f:
            f.write(b"ok")
            f.flush()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise UsageError(f"cannot write to output folder '{folder}': {reason} ({option})") from None
    return folder


def check_out_file(path, option: str, suffix: str = ".mp4") -> Path:
    """Output file: ends in ``suffix``, is not a folder, and its folder is writable (created if
    missing)."""
    out = Path(path)
    if out.suffix.lower() != suffix:
        raise UsageError(f"{option} must be a {suffix} file, got '{out}'")
    if out.is_dir():
        raise UsageError(f"{option} '{out}' is a folder; give a {suffix} file name")
    check_out_dir(out.parent, option)
    return out


_at_exit: list[
    Callable[[], object]
] = []  # run when the CLI's main returns or raises (see cli_main)


def at_cli_exit(fn: Callable[[], object]) -> None:
    """Have :func:`cli_main` call ``fn()`` when the CLI's main ends, however it ends (e.g. release a
    run lock)."""
    _at_exit.append(fn)


def cli_main(main_fn: Callable[..., int | None], *args, **kwargs) -> None:
    """Run a CLI's ``main_fn(*args, **kwargs)`` and exit with its return code (None means 0).

    A :class:`UsageError` prints ``error: <message>`` (one line) on stderr and exits 2; a
    :class:`RunStopped`, or an OSError of the storage (full disk, quota, read-only or failing
    filesystem), prints one line and exits 75; a KeyboardInterrupt prints its message (or
    ``interrupted``) and exits 130. None of them shows a traceback; any other exception propagates.
    SIGTERM (what batch schedulers send) is treated as Ctrl-C, so a run stopped that way also saves
    its finished trials and exits 130.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        code = main_fn(*args, **kwargs)
    except UsageError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(_EXIT_USAGE)
    except RunStopped as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(EXIT_STOPPED)
    except OSError as exc:
        if not is_storage_error(exc):
            raise
        where = f"'{exc.filename}'" if exc.filename else "the output"
        print(
            f"error: cannot write {where}: {exc.strerror}; files written before are intact",
            file=sys.stderr,
        )
        sys.exit(EXIT_STOPPED)
    except KeyboardInterrupt as exc:
        print(_one_line(exc) or "interrupted", file=sys.stderr)
        sys.exit(_EXIT_INTERRUPTED)
    finally:
        while _at_exit:
            _at_exit.pop()()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    sys.exit(0 if code is None else code)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
