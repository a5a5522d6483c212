"""The validation CLI end to end: numbers and files, resume after a kill, worker-count determinism,
video (its options and table without simulation: tests/test_run_cli.py).

The estimator's coverage of known delta and sigma on synthetic residuals is tested in
tests/test_estimation.py (not repeated here).
"""

import csv
import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.certified_cells import main
from testbed.runner.pool import run_trials
from testbed.runner.run_folder import read_trials
from testbed.sim.render import read_video
from testbed.study.trial import TrialConfig, trial_fn
from testbed.study.trial_audit import AUDIT_STATES
from testbed.video import render_trial

ROOT = Path(__file__).resolve().parents[1]
SHORT = [
    "--dmax",
    "0.1",
    "--trials",
    "3",
    "--steps",
    "6",
    "--seed",
    "4",
    "--audit-pushes",
    "5",
    "--quiet",
]
KEYS = (
    "dmax",
    "alpha",
    "K",
    "trials",
    "falls",
    "diverged",
    "unsafe",
    "failure_rate",
    "failure_ci",
    "bias_hat",
    "delta_hat",
    "sigma_hat",
    "bound_plugin",
    "bound_analytic",
    "bound_certified",
    "reduced_failure_rate",
    "verdict",
    "verdicts",
    "trials_to_test",
    "confidence",
    "schema_version",
    "seed",
)
_TIMING = ("wall_seconds", "trial_seconds")


def _cli(args, env=None, **kw):
    return subprocess.run(
        [sys.executable, "-m", "testbed.run", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        **kw,
    )


def _strip(records):
    return [{k: v for k, v in r.items() if k not in _TIMING} for r in records]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "short"
    res = _cli([*SHORT, "--workers", "2", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


@pytest.mark.slow
def test_end_to_end_numbers_files_and_video(short_run):
    out, res = short_run
    results = json.loads((out / "results.json").read_text())
    for key in KEYS:
        assert key in results, key
    assert (
        results["trials"] == 3
        and results["K"] == 6
        and results["dmax"] == 0.1
        and results["seed"] == 4
    )
    assert (
        len(results["failure_ci"]) == 2
        and 0 <= results["failure_ci"][0] <= results["failure_ci"][1] <= 1
    )
    for key in (
        "bound_plugin",
        "bound_analytic",
        "bound_certified",
        "reduced_failure_rate",
        "bias_hat",
        "sigma_hat",
    ):
        assert math.isfinite(results[key]), key
    assert 0 <= results["bound_analytic"] <= 1 and results["schema_version"] == 2
    # 3 trials cannot certify anything: the certified bound is 1 and says so.
    assert results["bound_certified"] == 1.0 and results["verdict"] == "vacuous"
    assert {v["verdict"] for v in results["verdicts"].values()} <= {
        "violated",
        "vacuous",
        "untestable",
        "holds",
    }
    assert not [k for k in results if k.endswith("_note") or k == "ville"]  # prose lives in docs/
    for name in ("summary.png", "paths.png", "video.mp4", "trials.jsonl", "curves.npz"):
        assert (out / name).stat().st_size > 0, name
    assert res.stdout.splitlines()[1].lstrip().startswith("VERDICT") and "--resume" in res.stdout

    frames = read_video(out / "video.mp4")
    assert frames.shape[0] > 10 and frames.std() > 5  # frames, and not blank


@pytest.mark.slow
def test_same_records_for_one_and_two_workers(short_run, tmp_path):
    out, _ = short_run

    cfg = TrialConfig(dmax=0.1, steps=6, audit_pushes=5, audit_states=AUDIT_STATES)
    one = run_trials(
        functools.partial(trial_fn, cfg.to_dict()),
        3,
        4,
        tmp_path / "one.jsonl",
        workers=1,
        progress=False,
    )
    two = read_trials(out / "trials.jsonl")
    assert _strip(one) == _strip([two[i] for i in range(3)])


@pytest.mark.slow
def test_resume_after_a_killed_run(short_run, tmp_path):
    out, _ = short_run
    run_dir = tmp_path / "killed"
    args = [*SHORT, "--workers", "1", "--no-video", "--out", str(run_dir)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbed.run", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    trials = run_dir / "trials.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (trials.exists() and read_trials(trials)):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = read_trials(trials)
    assert 1 <= len(saved) < 3, "kill the run between its first and last trial"
    res = _cli([*args, "--resume"])
    assert res.returncode == 0, res.stderr[-2000:]
    lines = [json.loads(x) for x in trials.read_text().splitlines() if x.strip()]
    assert sorted(r["trial"] for r in lines) == [0, 1, 2]  # nothing lost, nothing twice
    ref = read_trials(out / "trials.jsonl")
    assert _strip([r for r in sorted(lines, key=lambda r: r["trial"])]) == _strip(
        [ref[i] for i in range(3)]
    )
    assert json.loads((run_dir / "results.json").read_text())["trials"] == 3


@pytest.mark.slow
def test_video_cli_resimulates_a_recorded_trial(short_run, tmp_path):
    out, _ = short_run
    info = render_trial(out, 1, tmp_path / "t1.mp4", width=320, height=240, fps=10)
    assert info["matches_record"] is True and info["frames"] > 5
    assert (tmp_path / "t1.mp4").stat().st_size > 0


@pytest.mark.slow
def test_missing_gl_backend_warns_and_still_writes_numbers(tmp_path):
    env = dict(
        os.environ,
        MUJOCO_GL="egl",
        PYOPENGL_PLATFORM="egl",
        __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json",
    )
    res = _cli(
        [
            "--dmax",
            "0.1",
            "--trials",
            "1",
            "--steps",
            "2",
            "--audit-states",
            "0",
            "--quiet",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "nogl"),
        ],
        env=env,
    )
    results = json.loads((tmp_path / "nogl" / "results.json").read_text())
    assert results["trials"] == 1 and "failure_rate" in results
    if "video_error" in results:  # EGL broken and no OSMesa: a warning and exit code 2
        assert res.returncode == 2
        warning = [ln for ln in res.stderr.splitlines() if ln.startswith("warning: no video")]
        assert len(warning) == 1
    else:  # some other GL path still works here
        assert res.returncode == 0 and (tmp_path / "nogl" / "video.mp4").exists()


@pytest.mark.slow
def test_timing_flags_reach_the_trials_and_the_resume_hint(tmp_path):
    out = tmp_path / "robust"
    res = _cli(
        [
            "--dmax",
            "0.2",
            "--trials",
            "2",
            "--steps",
            "4",
            "--audit-states",
            "0",
            "--quiet",
            "--workers",
            "1",
            "--no-video",
            "--robust-timing",
            "--safe-timing",
            "--out",
            str(out),
        ]
    )
    assert res.returncode == 0, res.stderr[-2000:]
    meta = json.loads((out / "trials.run.json").read_text())
    assert (
        meta["config"]["trial"]["robust_timing"] is True
        and meta["config"]["trial"]["safe_timing"] is True
    )
    hint = json.loads((out / "results.json").read_text())["more_trials"]
    assert "--robust-timing" in hint and "--safe-timing" in hint and "--audit-states 0" in hint
    again = _cli(
        [*hint.split()[3:], "--quiet", "--workers", "1", "--no-video"]
    )  # the hint resumes this run
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(read_trials(out / "trials.jsonl")) == 8


@pytest.mark.slow
def test_certified_cells_table_from_a_run(short_run, tmp_path):
    out, _ = short_run
    assert main([str(out), "--out", str(tmp_path / "cert")]) == 0
    with open(tmp_path / "cert" / "certified.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    res = json.loads((out / "results.json").read_text())
    assert len(rows) == 1 and float(rows[0]["bound_certified"]) == res["bound_certified"]
    assert rows[0]["verdict_certified"] == res["verdict"] and int(rows[0]["trials"]) == 3
    assert "What dominates" in (tmp_path / "cert" / "report.md").read_text()
    # --first N: the run re-aggregated on its first N trials, beside it
    assert main([str(out), "--out", str(tmp_path / "first"), "--first", "2"]) == 0
    with open(tmp_path / "first" / "certified.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["trials"]) for r in rows] == [3, 2] and rows[1]["run"].endswith("(first 2)")


def test_certified_cells_names_the_arm_of_a_stored_config():
    from experiments.certified_cells import arm_of  # noqa: PLC0415
    from experiments.timing_arms import ARMS  # noqa: PLC0415
    from testbed.study.trial import TrialConfig  # noqa: PLC0415

    assert arm_of(TrialConfig(hold_cop=False).to_dict()) == "fixed"
    for name, arm in ARMS.items():
        assert arm_of(TrialConfig(**arm.changes).to_dict()) == name
    assert arm_of(TrialConfig(timing_aware=True, timing_phase=0.1).to_dict()) == "other"
