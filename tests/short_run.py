"""A short validation run through the CLI, shared by the fault tests (tests/test_faults.py,
tests/test_damaged_runs.py; the fixture ``reference`` is in tests/conftest.py)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from testbed.run import main
from testbed.runner.cli import cli_main

ROOT = Path(__file__).resolve().parents[1]
RUN = [
    "--steps",
    "2",
    "--trials",
    "3",
    "--seed",
    "3",
    "--audit-states",
    "0",
    "--workers",
    "1",
    "--quiet",
]


def run_cli(args, env=None, module="testbed.run"):
    """``python -m module args`` from the repository root, its environment plus ``env``."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, **(env or {})),
    )


def stderr_errors(stderr):
    """The lines that are not the run's banner or rendering diagnostics."""
    return [ln for ln in stderr.splitlines() if not ln.startswith(("[run]", "[render]"))]


def strip_timing(records):
    """The records without their timing fields (the only ones a rerun changes)."""
    return {
        i: {k: v for k, v in r.items() if k not in ("wall_seconds", "trial_seconds")}
        for i, r in records.items()
    }


def copy_run(reference, tmp_path, name="run"):
    """A copy of the reference run's folder to damage."""
    dst = tmp_path / name
    shutil.copytree(reference[0], dst)
    return dst


def run_main(argv, capsys):
    """``testbed.run`` in-process: (exit code, stderr)."""
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv)
    return exc.value.code, capsys.readouterr().err
