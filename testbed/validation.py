"""Argument checks for the command-line tools: one clear line per mistake, exit code 2, no traceback.

Call the checks after argparse has parsed the arguments (not as argparse ``type=`` callables: argparse
replaces a ValueError's message with its own). Each check returns the normalized value.
"""

from __future__ import annotations

import math
import numbers
import signal
import sys
import threading
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

_EXIT_USAGE = 2  # argparse's exit code for bad usage
_EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell convention


class UsageError(ValueError):
    """A bad command-line value; its message is one line meant for the user."""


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


def _integer(name: str, n, minimum: int) -> int:
    if isinstance(n, str):
        try:
            n = int(n)
        except ValueError:
            raise UsageError(f"{name} must be an integer, got {n!r}") from None
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise UsageError(f"{name} must be an integer, got {n!r}")
    n = int(n)
    if n < minimum:
        raise UsageError(f"{name} must be >= {minimum}, got {n}")
    return n


def check_dmax(x, allow_zero: bool = False) -> float:
    """Push magnitude bound: finite and > 0 (>= 0 with ``allow_zero``, for "no pushes")."""
    x = _number("dmax", x)
    if x < 0 or (x == 0 and not allow_zero):
        raise UsageError(f"dmax must be {'>= 0' if allow_zero else '> 0'}, got {x:g}")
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
    """Number of Monte-Carlo trials, an integer >= 1."""
    return _integer("trials", n, 1)


def check_steps(k) -> int:
    """Steps per trial K, an integer >= 1."""
    return _integer("steps", k, 1)


def check_workers(w) -> int | None:
    """Worker processes, an integer >= 1, or None for one per CPU."""
    return None if w is None else _integer("workers", w, 1)


def check_choice(name: str, value, choices: Iterable):
    """``value`` must be one of ``choices``; the message lists them."""
    choices = list(choices)
    if value not in choices:
        listed = ", ".join(str(c) for c in choices)
        raise UsageError(f"unknown {name} {str(value)!r}; choices are {listed}")
    return value


def check_out_dir(path) -> Path:
    """Output folder: created if missing and proven writable by writing (and removing) a temporary file."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not folder.is_dir():
            raise NotADirectoryError("not a folder")
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-") as f:
            f.write(b"ok")
            f.flush()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise UsageError(f"cannot write to output folder '{folder}': {reason}") from None
    return folder


def cli_main(main_fn: Callable[..., int | None], *args, **kwargs) -> None:
    """Run a CLI's ``main_fn(*args, **kwargs)`` and exit with its return code (None means 0).

    A :class:`UsageError` prints ``error: <message>`` (one line) on stderr and exits 2; a KeyboardInterrupt
    prints its message (or ``interrupted``) and exits 130. Neither shows a traceback; any other exception
    propagates. SIGTERM (what batch schedulers send) is treated as Ctrl-C, so a run stopped that way also
    saves its finished trials and exits 130.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        code = main_fn(*args, **kwargs)
    except UsageError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(_EXIT_USAGE)
    except KeyboardInterrupt as exc:
        print(_one_line(exc) or "interrupted", file=sys.stderr)
        sys.exit(_EXIT_INTERRUPTED)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    sys.exit(0 if code is None else code)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
