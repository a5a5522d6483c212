"""Atomic file output: a file is either its old version or its complete new one, never a fragment.

Every output file of a run (``results.json``, ``curves.npz``, the PNGs, the videos,
``trials.run.json``) is written to a temporary file in the same folder (same filesystem), flushed
and fsync'd, then renamed over the target with ``os.replace`` (atomic on POSIX), and the folder is
fsync'd so that the rename survives a crash. When anything fails (a full disk, a killed process) the
temporary file is removed and the target is left as it was. ``trials.jsonl`` is not rewritten but
appended to (testbed.runner.pool): :func:`append_line`.

    write_text_atomic(path, text)
    write_bytes_atomic(path, data)
    # for writers that want a file name (numpy, matplotlib, ffmpeg); tmp keeps the suffix, so
    # formats chosen by extension still work
    with replacing(path) as tmp:
        np.savez_compressed(tmp, ...)

Fault injection for tests (where a tiny filesystem cannot be mounted): with
``TESTBED_TEST_DISK_BYTES=N`` in the environment, the writes made through this module in one process
behave as if the disk held only ``N`` bytes: the write that would pass it raises ``OSError(ENOSPC)``
(an append writes what fits first, as a real disk does). Without the variable nothing is counted.
``disk_used`` holds the bytes counted so far; a test sets it to 0 to start a fresh budget.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

_DISK_ENV = "TESTBED_TEST_DISK_BYTES"
disk_used = 0  # bytes written through this module in this process (counted only under _DISK_ENV)

STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})


def _room(path: os.PathLike | str, n: int) -> int:
    """How many of ``n`` bytes fit under the test disk budget (``n`` without one)."""
    global disk_used
    budget = os.environ.get(_DISK_ENV)
    if budget is None:
        return n
    fit = max(0, min(n, int(budget) - disk_used))
    disk_used += fit
    return fit


def _disk_full(path) -> OSError:
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(path))


def _temp_name(path: Path) -> Path:
    """``DIR/.NAME.tmp<pid>SUFFIX``: hidden, unique per process, same folder, same suffix."""
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def fsync_dir(folder: os.PathLike | str) -> None:
    """Make a rename or a new file in ``folder`` durable (a no-op where folders cannot be
    opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _commit(tmp: Path, path: Path) -> None:
    """fsync ``tmp`` and rename it over ``path``."""
    if _room(tmp, tmp.stat().st_size) < tmp.stat().st_size:
        raise _disk_full(path)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


@contextlib.contextmanager
def replacing(path: os.PathLike | str) -> Iterator[Path]:
    """A temporary name beside ``path``; on a clean exit the file written there replaces ``path``.

    On an exception the temporary file is removed and ``path`` is untouched. An OSError names
    ``path``.
    """
    path = Path(path)
    tmp = _temp_name(path)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(errno.ENOENT, "the writer left no file", os.fspath(path))
        _commit(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if exc.filename is None or Path(exc.filename) == tmp:
            exc.filename = os.fspath(path)
        raise
    except BaseException:
        _remove(tmp)
        raise


def write_bytes_atomic(path: os.PathLike | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    with replacing(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()


def save_figure_atomic(fig, path: os.PathLike | str, dpi: int) -> Path:
    """A matplotlib figure as a PNG at ``path``, atomically (`replacing`), then closed."""
    import matplotlib.pyplot as plt  # noqa: PLC0415 (its callers load it; the runner need not)

    with replacing(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    plt.close(fig)
    return Path(path)


def write_text_atomic(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode())


def append_line(f, data: bytes) -> None:
    """Append ``data`` to the open binary file ``f`` and make it durable (flush and fsync)."""
    fit = _room(f.name, len(data))
    if fit < len(data):
        f.write(data[:fit])
        f.flush()
        raise _disk_full(f.name)
    f.write(data)
    f.flush()
    os.fsync(f.fileno())


def is_storage_error(exc: BaseException) -> bool:
    """A full disk, a quota, a read-only or failing filesystem: the environment's fault, not the
    code's."""
    return isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        path.unlink()
