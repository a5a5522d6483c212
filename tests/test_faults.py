"""Fault injection: a run folder that nothing corrupts. Each fault ends with the documented exit
code, one line on stderr, every finished trial still on disk, and a resume that reproduces the
uninterrupted run's records.

Faults: a second run into a folder in use (and a killed run's stale lock), a full disk (a real 84 KB
tmpfs where one can be mounted, else ENOSPC injected by testbed.runner.atomic's test hook) during
the trials and during the outputs, a pool worker killed (as by the OOM killer), a broken GL backend,
error records. Damaged files and mistaken resumes are in tests/test_damaged_runs.py; kill -9, SIGINT
and SIGTERM of the driver in tests/test_runner.py, of the Ray driver in tests/test_ray.py.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from short_run import ROOT, RUN, copy_run, run_cli, run_main, stderr_errors, strip_timing

from testbed.runner import atomic, run_folder
from testbed.runner.cli import EXIT_STOPPED, RunStopped
from testbed.runner.pool import run_trials
from testbed.runner.run_folder import read_trials

# --------------------------------------------------------------------------------------------------
# One run per folder.


def test_a_folder_in_use_is_refused_and_left_alone(reference, tmp_path, capsys):
    run = copy_run(reference, tmp_path)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    lock = run_folder.acquire(run / "trials.jsonl")  # another run holds the folder
    try:
        for extra in ([], ["--resume"], ["--overwrite"], ["--dmax", "0.3"]):
            code, err = run_main([*RUN, "--no-video", "--out", str(run), *extra], capsys)
            assert (
                code == 2
                and err.splitlines() == [err.strip()]
                and "is in use by another run" in err
            ), err
    finally:
        lock.release()
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def _hold(path, seconds):
    code = (
        f"import sys, time; sys.path.insert(0, {str(ROOT)!r}); from testbed.runner import "
        f"run_folder; lock = run_folder.acquire({str(path)!r}); print('held', flush=True); "
        f"time.sleep({seconds})"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "held\n"
    return proc


def _ok(i, seed_seq):
    return {"x": np.random.default_rng(seed_seq).normal(size=2).tolist()}


def test_two_processes_never_share_a_trials_file_and_a_killed_runs_lock_is_stale(tmp_path):
    out = tmp_path / "t.jsonl"
    holder = _hold(out, 60)
    with pytest.raises(run_folder.RunLocked, match="in use by another run"):
        run_trials(_ok, 4, 0, out, workers=1, progress=False)
    assert not out.exists()  # refused before anything was written
    holder.send_signal(signal.SIGKILL)  # killed: the kernel drops its lock
    holder.wait()
    assert run_trials(_ok, 4, 0, out, workers=1, progress=False) == run_trials(
        _ok, 4, 0, tmp_path / "ref.jsonl", workers=1, progress=False
    )


# --------------------------------------------------------------------------------------------------
# A full disk.


def _tiny_disk(path, size="84k"):
    """Mount a tmpfs of ``size`` at ``path``; False where this sandbox cannot mount."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    return res.returncode == 0


def test_atomic_write_on_a_full_disk_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "results.json"
    atomic.write_text_atomic(path, '{"v": 1}\n')
    monkeypatch.setenv("TESTBED_TEST_DISK_BYTES", "4")
    monkeypatch.setattr(atomic, "disk_used", 0)
    with pytest.raises(OSError) as exc:
        atomic.write_text_atomic(path, '{"v": 2, "much": "longer"}\n')
    assert exc.value.errno == errno.ENOSPC and exc.value.filename == str(path)
    assert path.read_text() == '{"v": 1}\n' and [p.name for p in tmp_path.iterdir()] == [
        "results.json"
    ]
    with pytest.raises(OSError), atomic.replacing(tmp_path / "curves.npz") as tmp:
        tmp.write_bytes(b"x" * 100)
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary file left


def test_a_full_disk_during_the_trials_then_resume(tmp_path, monkeypatch):
    out = tmp_path / "t.jsonl"
    ref = run_trials(_ok, 8, 1, tmp_path / "ref.jsonl", workers=1, progress=False)
    lines = [len(x) + 1 for x in (tmp_path / "ref.jsonl").read_bytes().splitlines()]
    meta = (
        run_folder.metadata_path(tmp_path / "ref.jsonl").stat().st_size
    )  # same settings: same size
    monkeypatch.setenv(
        "TESTBED_TEST_DISK_BYTES", str(meta + sum(lines[:3]) + lines[3] // 2)
    )  # 3.5 lines fit
    monkeypatch.setattr(atomic, "disk_used", 0)

    with pytest.raises(
        RunStopped, match=r"No space left on device; 3 of 8 trials saved in .*rerun with --resume"
    ):
        run_trials(_ok, 8, 1, out, workers=1, progress=False)
    monkeypatch.delenv("TESTBED_TEST_DISK_BYTES")
    assert sorted(read_trials(out)) == [0, 1, 2]  # the half line is not a record
    assert run_trials(_ok, 8, 1, out, workers=1, progress=False, resume=True) == ref


@pytest.mark.slow
@pytest.mark.parametrize("disk_kind", ["tmpfs", "injected"])
def test_a_full_disk_through_the_cli_then_resume(reference, tmp_path, disk_kind):
    """A real 84 KB tmpfs (where it can be mounted; else injected ENOSPC), then the outputs on a
    disk too small."""
    disk = tmp_path / "disk"
    mounted = disk_kind == "tmpfs" and _tiny_disk(disk)
    env = {} if mounted else {"TESTBED_TEST_DISK_BYTES": str(84 * 1024)}
    run = disk / "run"
    try:
        res = run_cli([*RUN[:2], "--trials", "30", *RUN[4:], "--no-video", "--out", str(run)], env)
        assert res.returncode == EXIT_STOPPED, res.stderr[-2000:]
        (err,) = stderr_errors(res.stderr)
        assert "No space left on device" in err and str(run) in err and "--resume" in err, err
        saved = read_trials(run / "trials.jsonl")
        assert 0 < len(saved) < 30
        if mounted:
            subprocess.run(["mount", "-o", "remount,size=4m", str(disk)], check=True)
        res = run_cli(
            [*RUN[:2], "--trials", "30", *RUN[4:], "--no-video", "--out", str(run), "--resume"]
        )
        assert res.returncode == 0, res.stderr[-2000:]
        resumed = strip_timing(read_trials(run / "trials.jsonl"))
        assert all(
            resumed[i] == v for i, v in strip_timing(saved).items()
        )  # nothing already written changed
        assert {i: resumed[i] for i in reference[1]} == reference[1]  # same seed: same first trials
        results = json.loads((run / "results.json").read_text())
        assert results["trials"] == 30
        if mounted:  # the outputs, rewritten on a disk too small for them: the old ones stay whole
            used = sum(p.stat().st_size for p in run.iterdir())
            subprocess.run(
                ["mount", "-o", f"remount,size={used // 1024 + 40}k", str(disk)], check=True
            )
            before = {p.name: p.read_bytes() for p in run.iterdir() if p.name != "results.json"}
            res = run_cli([*RUN[:2], "--trials", "30", *RUN[4:], "--out", str(run), "--resume"])
            assert res.returncode in (EXIT_STOPPED, 2), res.stderr[
                -2000:
            ]  # an image or the video did not fit
            assert (
                len(stderr_errors(res.stderr)) == 1
                and "No space left on device" in stderr_errors(res.stderr)[0]
            )
            after = {p.name: p.read_bytes() for p in run.iterdir() if p.name != "results.json"}
            assert all(
                after[k] == v
                for k, v in before.items()
                if k in after and k.endswith((".jsonl", ".json"))
            )
            assert not [
                p for p in run.iterdir() if ".tmp" in p.name
            ]  # no temporary or truncated file left
            assert set(after) <= set(before)  # no video written in part
            assert json.loads((run / "results.json").read_text())["trials"] == 30
    finally:
        if mounted:
            subprocess.run(["umount", str(disk)], check=False)


# --------------------------------------------------------------------------------------------------
# A killed worker.

_KILL_ONCE = """
import os, signal, sys
sys.path[:0] = [{root!r}, {tests!r}]
from test_faults import die_once
from testbed.runner.pool import run_trials
from testbed.runner.cli import cli_main
cli_main(run_trials, die_once, 6, 2, {out!r}, workers=2, progress=False, config={{"k": 1}})
"""


def die_once(index, seed_seq):
    """Trial 3 kills its worker (as the OOM killer would) the first time it runs."""
    mark = Path(os.environ["DIE_ONCE"])
    if index == 3 and not mark.exists():
        mark.write_text("x")
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.05)
    return _ok(index, seed_seq)


def test_a_killed_worker_is_one_line_then_resume(tmp_path, monkeypatch):
    out = tmp_path / "t.jsonl"
    code = _KILL_ONCE.format(root=str(ROOT), tests=str(ROOT / "tests"), out=str(out))
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, DIE_ONCE=str(tmp_path / "died")),
    )
    assert res.returncode == EXIT_STOPPED, res.stderr
    (line,) = res.stderr.splitlines()
    assert (
        line.startswith("error: a worker process died")
        and "trials saved" in line
        and "--resume" in line
    )
    saved = read_trials(out)
    assert 3 not in saved
    monkeypatch.setenv("DIE_ONCE", str(tmp_path / "died"))
    resumed = run_trials(
        die_once, 6, 2, out, workers=1, progress=False, resume=True, config={"k": 1}
    )
    assert resumed == run_trials(_ok, 6, 2, tmp_path / "ref.jsonl", workers=1, progress=False)
    assert all(resumed[i] == r for i, r in saved.items())


# --------------------------------------------------------------------------------------------------
# GL: trials never depend on it.


@pytest.mark.slow
def test_a_bogus_gl_backend_costs_only_the_video(reference, tmp_path):
    out = tmp_path / "gl"
    res = run_cli([*RUN, "--workers", "2", "--out", str(out)], env={"MUJOCO_GL": "bogus"})
    assert res.returncode == 2, res.stderr[
        -2000:
    ]  # documented: the numbers are written, the video failed
    (warning,) = [ln for ln in stderr_errors(res.stderr) if ln.startswith("warning")]
    assert "MUJOCO_GL='bogus'" in warning and "egl, osmesa, glfw" in warning
    assert (
        strip_timing(read_trials(out / "trials.jsonl")) == reference[1]
    )  # no error record, the same numbers
    assert json.loads((out / "results.json").read_text())["trials"] == 3


def test_error_records_are_retried_on_resume(reference, tmp_path):
    """Stored as errors by an earlier failure (e.g. before this fix, MUJOCO_GL=bogus): rerun by
    --resume."""
    run = copy_run(reference, tmp_path)
    lines = (run / "trials.jsonl").read_text().splitlines()
    lines[1] = json.dumps(
        {"trial": 1, "error": "RuntimeError: invalid value for environment variable MUJOCO_GL"}
    )
    (run / "trials.jsonl").write_text("\n".join(lines) + "\n")
    res = run_cli([*RUN, "--no-video", "--out", str(run), "--resume"])
    assert res.returncode == 0, res.stderr[-2000:]
    assert strip_timing(read_trials(run / "trials.jsonl")) == reference[1]
