"""Monte-Carlo runner: determinism across workers, resume after crashes and kills, error records."""

import functools
import json
import os
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from testbed.runner.pool import RunInterrupted, run_trials
from testbed.runner.run_folder import metadata_path, read_trials

_ROOT = Path(__file__).resolve().parents[1]
_SLOW_S = 0.05  # seconds per slow trial


def draws(index, seed_seq):
    """A cheap trial: a few normals from the trial's own stream; trials 3, 8, 13, ... fail."""
    if index % 5 == 3:
        raise RuntimeError(f"trial {index} fell")
    x = np.random.default_rng(seed_seq).normal(size=3)
    return {"x": x, "min": x.min(), "n": np.int64(3)}  # numpy values are converted


def ok_draws(index, seed_seq):
    return {"x": np.random.default_rng(seed_seq).normal(size=2).tolist()}


def slow_draws(index, seed_seq):
    time.sleep(_SLOW_S)
    return ok_draws(index, seed_seq)


def expected(fn, n, seed):
    """What an uninterrupted run must return, computed directly from the seed tree."""
    out = []
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        try:
            out.append(
                json.loads(json.dumps({"trial": i, **fn(i, child)}, default=lambda a: a.tolist()))
            )
        except RuntimeError as exc:
            out.append({"trial": i, "error": f"RuntimeError: {exc}"})
    return out


def lines(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def test_same_results_for_any_worker_count_and_errors_recorded(tmp_path):
    one = run_trials(draws, 12, 5, tmp_path / "one.jsonl", workers=1, progress=False)
    two = run_trials(draws, 12, 5, tmp_path / "two.jsonl", workers=2, progress=False, chunk=3)
    assert one == two == expected(draws, 12, 5)
    assert [r["trial"] for r in one] == list(range(12))
    assert one[3] == {"trial": 3, "error": "RuntimeError: trial 3 fell"} and "error" in one[8]
    assert sorted(lines(tmp_path / "two.jsonl"), key=lambda r: r["trial"]) == two
    meta = json.loads(metadata_path(tmp_path / "two.jsonl").read_text())
    assert meta["seed"] == 5 and meta["n_trials"] == 12 and meta["trial_fn"].endswith("draws")


def test_a_run_stored_under_an_old_module_name_resumes(tmp_path):
    # trials.run.json stores the trial function's dotted name, which moves with its module (issue
    # 16: testbed.trial.trial_fn -> testbed.study.trial.trial_fn); a resume compares seed and config
    # only.
    out = tmp_path / "trials.jsonl"
    short = run_trials(ok_draws, 4, 9, out, workers=1, progress=False)
    meta = json.loads(metadata_path(out).read_text())
    metadata_path(out).write_text(json.dumps({**meta, "trial_fn": "testbed.trial.trial_fn"}))
    extended = run_trials(ok_draws, 6, 9, out, workers=1, progress=False, resume=True)
    assert extended[:4] == short and len(extended) == 6
    assert json.loads(metadata_path(out).read_text())["trial_fn"].endswith("ok_draws")


def test_a_resume_under_other_packages_is_refused_and_an_unrecorded_one_goes_on(tmp_path):
    # the same seed gives the same walk only with the same software: a run records its packages,
    # and a resume that would add trials made with other versions is refused, naming them
    out = tmp_path / "trials.jsonl"
    short = run_trials(ok_draws, 3, 4, out, workers=1, progress=False)
    meta = json.loads(metadata_path(out).read_text())
    env = meta["environment"]
    assert env["packages"]["numpy"] == metadata.version("numpy") == np.__version__
    assert env["packages"]["mujoco"] == metadata.version("mujoco") and env["python"]
    old = {**env, "packages": {**env["packages"], "numpy": "1.0.0"}}
    metadata_path(out).write_text(json.dumps({**meta, "environment": old}))
    with pytest.raises(ValueError, match=r"other software \(numpy .* \(stored 1\.0\.0\)"):
        run_trials(ok_draws, 5, 4, out, workers=1, progress=False, resume=True)
    assert lines(out) == short  # nothing was added
    other_cpu = {**env, "cpu": "another processor"}  # recorded, not compared
    metadata_path(out).write_text(json.dumps({**meta, "environment": other_cpu}))
    assert run_trials(ok_draws, 4, 4, out, workers=1, progress=False, resume=True)[:3] == short
    del meta["environment"]  # a run stored before the record: nothing to compare
    metadata_path(out).write_text(json.dumps(meta))
    extended = run_trials(ok_draws, 5, 4, out, workers=1, progress=False, resume=True)
    assert extended[:3] == short and len(extended) == 5
    assert json.loads(metadata_path(out).read_text())["environment"] == env


def test_trial_i_gets_child_i_whatever_n_trials(tmp_path):
    short = run_trials(ok_draws, 4, 9, tmp_path / "a.jsonl", workers=1, progress=False)
    long = run_trials(ok_draws, 9, 9, tmp_path / "b.jsonl", workers=1, progress=False)
    assert long[:4] == short
    extended = run_trials(
        ok_draws, 9, 9, tmp_path / "a.jsonl", workers=1, progress=False, resume=True
    )
    assert extended == long


def test_resume_after_crash_with_truncated_last_line(tmp_path):
    ref = run_trials(
        ok_draws, 10, 2, tmp_path / "ref.jsonl", workers=1, progress=False, config={"dmax": 0.1}
    )
    crashed = tmp_path / "trials.jsonl"
    text = (tmp_path / "ref.jsonl").read_text().splitlines(keepends=True)
    crashed.write_text("".join(text[:4]) + text[4][: len(text[4]) // 2])  # died mid-write of line 5
    metadata_path(crashed).write_text(metadata_path(tmp_path / "ref.jsonl").read_text())
    assert sorted(read_trials(crashed)) == [0, 1, 2, 3]
    resumed = run_trials(
        ok_draws, 10, 2, crashed, workers=1, progress=False, resume=True, config={"dmax": 0.1}
    )
    assert resumed == ref
    on_disk = lines(crashed)  # every line parses: the fragment was cut before appending
    assert sorted(r["trial"] for r in on_disk) == list(range(10))


def test_duplicates_are_counted_once(tmp_path):
    out = tmp_path / "trials.jsonl"
    ref = run_trials(ok_draws, 5, 0, out, workers=1, progress=False)
    with open(out, "a") as f:
        f.write(json.dumps(ref[2]) + "\n")
    again = run_trials(ok_draws, 5, 0, out, workers=1, progress=False, resume=True)
    assert again == ref


def test_existing_output_and_mismatched_resume_are_refused(tmp_path):
    out = tmp_path / "trials.jsonl"
    run_trials(ok_draws, 3, 1, out, workers=1, progress=False, config={"alpha": 0.9})
    with pytest.raises(ValueError, match="already holds trials"):
        run_trials(ok_draws, 3, 1, out, workers=1, progress=False, config={"alpha": 0.9})
    with pytest.raises(ValueError, match="config differs"):
        run_trials(
            ok_draws, 3, 1, out, workers=1, progress=False, resume=True, config={"alpha": 0.95}
        )
    with pytest.raises(ValueError, match="seed differs"):
        run_trials(
            ok_draws, 3, 2, out, workers=1, progress=False, resume=True, config={"alpha": 0.9}
        )
    fresh = run_trials(ok_draws, 2, 2, out, workers=1, progress=False, overwrite=True)
    assert fresh == expected(ok_draws, 2, 2) and len(lines(out)) == 2
    metadata_path(out).unlink()
    with pytest.raises(ValueError, match="no metadata"):
        run_trials(ok_draws, 2, 2, out, workers=1, progress=False, resume=True)


def test_bad_results_and_arguments(tmp_path):
    def not_picklable(i, s):
        return {}

    with pytest.raises(ValueError, match="module-level"):
        run_trials(not_picklable, 3, 0, tmp_path / "a.jsonl", workers=2, progress=False)
    records = run_trials(_bad_result, 3, 0, tmp_path / "b.jsonl", workers=1, progress=False)
    assert records[0]["error"].startswith("TypeError: trial_fn must return a dict")
    assert records[1]["error"].startswith("ValueError: trial_fn's result must not contain")
    assert records[2]["error"].startswith("TypeError: Object of type object")
    for bad in (dict(n_trials=0), dict(seed=-1), dict(seed=None), dict(workers=0)):
        kwargs = dict(n_trials=2, seed=0, workers=1) | bad
        with pytest.raises(ValueError):
            run_trials(ok_draws, out_path=tmp_path / "c.jsonl", progress=False, **kwargs)


def _bad_result(index, seed_seq):
    return [[1], {"trial": 7}, {"x": object()}][index]


def test_retry_errors(tmp_path):
    out = tmp_path / "t.jsonl"
    first = run_trials(draws, 5, 0, out, workers=1, progress=False)
    assert "error" in first[3]
    again = run_trials(ok_draws, 5, 0, out, workers=1, progress=False, resume=True)
    assert again == first  # errors count as finished by default
    retried = run_trials(
        ok_draws, 5, 0, out, workers=1, progress=False, resume=True, retry_errors=True
    )
    assert retried[3] == expected(ok_draws, 5, 0)[3] and retried[:3] == first[:3]


def mark_warm(folder):
    """A warm-up that leaves one line per call in a file named after its process."""
    with open(Path(folder) / str(os.getpid()), "a") as f:
        f.write("warm\n")


def warm_draws(folder, index, seed_seq):
    """ok_draws, plus whether this process had warmed up before the trial."""
    return {**ok_draws(index, seed_seq), "warm": (Path(folder) / str(os.getpid())).exists()}


def _no_kernels():
    raise RuntimeError("no kernels")


def test_warmup_once_per_worker_before_its_first_trial_and_results_unchanged(tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    fn = functools.partial(warm_draws, marks)
    two = run_trials(
        fn,
        9,
        4,
        tmp_path / "two.jsonl",
        workers=2,
        progress=False,
        chunk=3,
        warmup=functools.partial(mark_warm, marks),
    )
    assert all(r["warm"] for r in two)  # every trial, the first of each worker included, ran warm
    calls = [p.read_text().count("warm") for p in marks.iterdir()]
    assert calls and all(c == 1 for c in calls) and len(calls) <= 2  # once per worker process
    one = run_trials(
        fn,
        9,
        4,
        tmp_path / "one.jsonl",
        workers=1,
        progress=False,
        warmup=functools.partial(mark_warm, marks),
    )
    assert not any(r["warm"] for r in one)  # in this process: no warm-up
    assert (
        [{**r, "warm": None} for r in one]
        == [{**r, "warm": None} for r in two]
        == [{**r, "warm": None} for r in expected(ok_draws, 9, 4)]
    )


def test_a_failing_or_unpicklable_warmup(tmp_path):
    records = run_trials(
        ok_draws, 4, 0, tmp_path / "a.jsonl", workers=2, progress=False, warmup=_no_kernels
    )
    assert records == [{"trial": i, "error": "RuntimeError: no kernels"} for i in range(4)]
    with pytest.raises(ValueError, match="warmup cannot be sent"):
        run_trials(
            ok_draws, 4, 0, tmp_path / "b.jsonl", workers=2, progress=False, warmup=lambda: None
        )
    assert not (tmp_path / "b.jsonl").exists()  # refused before any file is touched


def _interrupt_at_3(index, seed_seq):
    if index == 3:
        raise KeyboardInterrupt
    return ok_draws(index, seed_seq)


def test_keyboard_interrupt_in_process_keeps_finished(tmp_path):
    out = tmp_path / "t.jsonl"
    with pytest.raises(
        RunInterrupted, match="interrupted: 3 of 6 trials saved; rerun with --resume"
    ):
        run_trials(_interrupt_at_3, 6, 0, out, workers=1, progress=False)
    assert [r["trial"] for r in lines(out)] == [0, 1, 2]


# The child stands for a run started from a terminal: Ctrl-C raises KeyboardInterrupt. Set
# explicitly, since a process started in the background by a non-interactive shell (``cmd &``, e.g.
# CI launched that way) inherits SIGINT ignored, and Python then keeps it ignored: the run would
# finish instead of stopping.
_CHILD = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path[:0] = [{root!r}, {tests!r}]
from test_runner import slow_draws
from testbed.runner.pool import run_trials
from testbed.runner.cli import cli_main
cli_main(run_trials, slow_draws, {n}, 4, {out!r}, workers={workers}, progress=False,
         config={{"k": 1}})
"""


def _children(pid):
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _alive(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] not in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return False


def _start_and_kill(tmp_path, workers, sig, group=False, n=30, min_lines=4):
    out = tmp_path / "trials.jsonl"
    code = _CHILD.format(
        root=str(_ROOT), tests=str(_ROOT / "tests"), n=n, out=str(out), workers=workers
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and proc.poll() is None:
        if out.exists() and out.read_bytes().count(b"\n") >= min_lines:
            break
        time.sleep(0.01)
    assert proc.poll() is None, proc.communicate()[1]
    children = _children(proc.pid)
    if group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    _, stderr = proc.communicate(
        timeout=60
    )  # no hang (workers inherit the pipe; slow on a loaded machine)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(c) for c in children):
        time.sleep(0.05)
    assert not any(_alive(c) for c in children), "worker processes outlived the run"
    return out, proc.returncode, stderr


def _resume_and_check(out, n=30):
    before = read_trials(out)
    assert 0 < len(before) < n
    resumed = run_trials(
        slow_draws, n, 4, out, workers=1, progress=False, resume=True, config={"k": 1}
    )
    assert resumed == expected(ok_draws, n, 4)
    assert sorted(r["trial"] for r in lines(out)) == list(range(n))  # each trial once


@pytest.mark.parametrize("workers", [1, 2])
def test_sigkill_then_resume(tmp_path, workers):
    out, code, _ = _start_and_kill(tmp_path, workers=workers, sig=signal.SIGKILL)
    assert code == -signal.SIGKILL
    _resume_and_check(out)


@pytest.mark.parametrize("sig,group", [(signal.SIGINT, False), (signal.SIGTERM, True)])
def test_interrupt_stops_pool_cleanly_then_resume(tmp_path, sig, group):
    """Ctrl-C to the parent, or a scheduler's SIGTERM to the whole process group."""
    out, code, stderr = _start_and_kill(tmp_path, workers=2, sig=sig, group=group)
    assert code == 130, stderr
    saved = len(read_trials(out))
    assert stderr.strip().splitlines() == [
        f"interrupted: {saved} of 30 trials saved; rerun with --resume"
    ]
    _resume_and_check(out)


def test_workers_exit_when_the_parent_dies_while_they_start(tmp_path):
    """A parent killed before its workers have run their setup: none of them may outlive it."""
    out = tmp_path / "trials.jsonl"
    code = _CHILD.format(root=str(_ROOT), tests=str(_ROOT / "tests"), n=30, out=str(out), workers=2)
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 30
    while (
        time.monotonic() < deadline and len(_children(proc.pid)) < 3
    ):  # 2 workers + resource tracker
        time.sleep(0.002)
    children = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)  # the workers are still importing: their setup has not run
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(c) for c in children):
        time.sleep(0.05)
    assert len(children) >= 3 and not any(_alive(c) for c in children), "a worker outlived its run"
