"""CLI argument checks: clear one-line messages, exit code 2 for usage errors, 130 for Ctrl-C."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed.runner.cli import (
    UsageError,
    check_alpha,
    check_choice,
    check_dmax,
    check_out_dir,
    check_risk,
    check_steps,
    check_trials,
    check_workers,
    cli_main,
)

_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("bad", [-0.1, 0.0, math.nan, math.inf, "abc", None, True])
def test_dmax_rejects(bad):
    with pytest.raises(UsageError, match="dmax"):
        check_dmax(bad)


def test_dmax_accepts():
    assert (
        check_dmax(0.05) == 0.05 and check_dmax("0.1") == 0.1 and check_dmax(np.float32(0.5)) == 0.5
    )
    assert check_dmax(0, allow_zero=True) == 0.0
    with pytest.raises(UsageError, match=">= 0"):
        check_dmax(-1, allow_zero=True)


@pytest.mark.parametrize(
    "check,good,bad",
    [
        (check_alpha, [1.0, 0.9, 1e-9], [0.0, 1.0001, -0.5, math.nan]),
        (check_risk, [0.5, 1e-6], [0.0, 1.0, math.nan, 2]),
    ],
)
def test_unit_interval_checks(check, good, bad):
    for value in good:
        assert check(value) == value
    for value in bad:
        with pytest.raises(UsageError):
            check(value)


@pytest.mark.parametrize(
    "check,name", [(check_trials, "trials"), (check_steps, "steps"), (check_workers, "workers")]
)
def test_integer_checks(check, name):
    assert check(1) == 1 and check(np.int64(75)) == 75 and check("12") == 12
    for bad in (0, -3, 2.5, 3.0, "x", True):
        with pytest.raises(UsageError, match=name):
            check(bad)


def test_workers_none_means_all_cpus():
    assert check_workers(None) is None


def test_choice_lists_the_choices():
    assert check_choice("controller", "dtcbf", ["nominal", "dtcbf"]) == "dtcbf"
    with pytest.raises(UsageError, match="unknown controller 'foo'; choices are nominal, dtcbf"):
        check_choice("controller", "foo", ["nominal", "dtcbf"])


def test_out_dir_created_and_checked(tmp_path):
    made = check_out_dir(tmp_path / "a" / "b")
    assert made.is_dir() and list(made.iterdir()) == []  # the probe file is removed
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(UsageError, match=f"cannot write to output folder '{blocker / 'sub'}': "):
        check_out_dir(blocker / "sub")
    with pytest.raises(UsageError, match="cannot write to output folder"):
        check_out_dir(blocker)


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write to read-only folders")
def test_out_dir_read_only(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(UsageError, match="Permission denied"):
            check_out_dir(folder)
    finally:
        folder.chmod(0o700)


_CLI = """
import sys
sys.path.insert(0, {root!r})
import time
from testbed.runner.cli import check_dmax, cli_main

def main(mode):
    if mode == "usage":
        check_dmax(-1.0)
    if mode == "interrupt":
        raise KeyboardInterrupt
    if mode == "wait":
        print("ready", flush=True)
        time.sleep(30)
    if mode == "crash":
        raise RuntimeError("a real bug")
    return 3 if mode == "three" else None

cli_main(main, sys.argv[1])
"""


def _run_cli(mode):
    return subprocess.run(
        [sys.executable, "-c", _CLI.format(root=str(_ROOT)), mode],
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_cli_usage_error_is_one_line_exit_2():
    done = _run_cli("usage")
    assert done.returncode == 2
    assert done.stderr.splitlines() == ["error: dmax must be > 0, got -1"]


def test_cli_interrupt_exit_130_and_other_codes():
    done = _run_cli("interrupt")
    assert done.returncode == 130 and done.stderr.splitlines() == ["interrupted"]
    assert _run_cli("ok").returncode == 0
    assert _run_cli("three").returncode == 3
    crash = _run_cli("crash")
    assert crash.returncode == 1 and "Traceback" in crash.stderr  # real bugs are not hidden


def test_cli_sigterm_is_an_interrupt():
    proc = subprocess.Popen(
        [sys.executable, "-c", _CLI.format(root=str(_ROOT)), "wait"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline() == "ready\n"
    proc.terminate()
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130 and stderr.splitlines() == ["interrupted"]


def test_cli_main_in_process(capsys):
    def main():
        raise UsageError("bad\nvalue")

    with pytest.raises(SystemExit) as exit_info:
        cli_main(main)
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: bad value\n"
