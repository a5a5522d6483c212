"""``--trials auto``: batches until the anytime-valid verdict is decided, resumable, with a
history."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from testbed.run import sequential_step

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "testbed.run", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_sequential_step_decides_on_the_confidence_sequence():
    res = {"bound_analytic": 0.1, "unsafe": 0, "trials": 200, "level": 0.95}
    step = sequential_step(res, "analytic")  # CS upper end ~0.02 < 2 x 0.1: holds
    assert step["verdict"] == "holds" and step["cs"][0] == 0.0 and step["cs"][1] < 0.2
    assert sequential_step({**res, "unsafe": 60}, "analytic")["verdict"] == "violated"
    assert sequential_step({**res, "trials": 5}, "analytic")["verdict"] == "undecided"
    assert (
        sequential_step({**res, "bound_analytic": float("nan")}, "analytic")["verdict"]
        == "undecided"
    )


@pytest.mark.slow
def test_auto_run_stops_at_its_budget_and_records_its_history(tmp_path):
    out = tmp_path / "auto"
    res = _cli(
        "--dmax",
        "0.1",
        "--trials",
        "auto",
        "--max-trials",
        "4",
        "--steps",
        "3",
        "--no-video",
        "--workers",
        "1",
        "--audit-states",
        "1",
        "--audit-pushes",
        "5",
        "--decide",
        "analytic",
        "--quiet",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr[-2000:]
    seq = json.loads((out / "results.json").read_text())["sequential"]
    assert seq["decide"] == "analytic" and [h["trials"] for h in seq["history"]] == [4]
    assert seq["verdict"] in ("undecided", "holds", "violated", "vacuous")
    assert "--trials auto: 4 trials" in res.stderr
    # resumed with a larger budget: it keeps the 4 trials it has and adds the rest
    before = (out / "trials.jsonl").read_text().splitlines()
    res = _cli(
        "--dmax",
        "0.1",
        "--trials",
        "auto",
        "--max-trials",
        "8",
        "--steps",
        "3",
        "--no-video",
        "--workers",
        "1",
        "--audit-states",
        "1",
        "--audit-pushes",
        "5",
        "--decide",
        "analytic",
        "--quiet",
        "--resume",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr[-2000:]
    seq = json.loads((out / "results.json").read_text())["sequential"]
    assert [h["trials"] for h in seq["history"]] == [8]
    assert (out / "trials.jsonl").read_text().splitlines()[:4] == before


def test_max_trials_needs_auto_and_decide_is_checked():
    res = _cli("--dmax", "0.1", "--trials", "3", "--max-trials", "5")
    assert res.returncode == 2 and "--max-trials goes with --trials auto" in res.stderr
    res = _cli("--dmax", "0.1", "--trials", "auto", "--decide", "best")
    assert (
        res.returncode == 2 and "decide" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    )


@pytest.mark.slow
def test_auto_resume_starts_from_the_trials_on_disk(tmp_path):
    out = tmp_path / "more"
    base = [
        "--dmax",
        "0.1",
        "--steps",
        "2",
        "--no-video",
        "--workers",
        "2",
        "--audit-states",
        "0",
        "--quiet",
        "--out",
        str(out),
    ]
    assert _cli(*base, "--trials", "24").returncode == 0  # more than auto's first batch of 20
    res = _cli(*base, "--trials", "auto", "--max-trials", "30", "--decide", "analytic", "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    seq = json.loads((out / "results.json").read_text())["sequential"]
    assert seq["history"][0]["trials"] == 24
