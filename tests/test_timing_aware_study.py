"""The paired study summary of a timing-aware arm (experiments.timing_aware_study) on the paired
study's --quick cell: its counts are the records', McNemar's p is scipy's, the targets follow
their definitions, and bad input is a one-line error."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.stats import binomtest

from experiments import robust_timing, timing_aware_study, timing_fall_steps, timing_noise_budget
from testbed.runner.cli import cli_main
from testbed.stats.floors import certified_floor
from tests.quick_study import quick_study


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return quick_study(tmp_path_factory.mktemp("study"), "aware_through")


def _records(folder):
    return [json.loads(line) for line in (folder / "trials.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_the_summary_counts_what_the_records_hold(study, tmp_path):
    res = tmp_path / "res"
    assert timing_aware_study.main(["--study", str(study), "--out", str(res)]) == 0
    rows = list(csv.DictReader(open(res / "study.csv")))
    assert len(rows) == 1
    row = rows[0]
    (cell,) = timing_aware_study.cells(study, "aware_through")
    fixed, arm = _records(cell / "fixed"), _records(cell / "aware_through")
    f_fall = [r["outcome"] == "fall" for r in sorted(fixed, key=lambda r: r["trial"])]
    a_fall = [r["outcome"] == "fall" for r in sorted(arm, key=lambda r: r["trial"])]
    assert int(row["falls_fixed"]) == sum(f_fall) and int(row["falls_arm"]) == sum(a_fall)
    assert int(row["unsafe_arm"]) == sum(r["outcome"] == "unsafe" for r in arm)
    only_a = sum(a and not f for a, f in zip(a_fall, f_fall))
    only_f = sum(f and not a for a, f in zip(a_fall, f_fall))
    p = binomtest(only_a, only_a + only_f, 0.5).pvalue if only_a + only_f else 1.0
    assert float(row["falls_p"]) == pytest.approx(p)
    tot = timing_aware_study.pooled(rows)  # one cell: the pooled test is the cell's
    assert (tot["falls_only_arm"], tot["falls_only_fixed"]) == (only_a, only_f)
    assert tot["falls_p"] == pytest.approx(p)
    met = not (sum(a_fall) > sum(f_fall) and p < 0.05)
    assert row["falls_target_met"] == str(met)
    rate, high = float(row["unsafe_arm_rate"]), float(row["twin_rate_high"])
    assert row["unsafe_target_met"] == str(rate <= high) and 0 < high <= 1
    assert row["verdict_arm"] in ("holds", "violated", "vacuous", "untestable")
    text = (res / "report.md").read_text()
    for title in ("Unsafe and falls (paired)", "The step model's fit", "Bounds and verdicts"):
        assert f"## {title}" in text
    assert (res / "study.png").stat().st_size > 0


def test_a_folder_without_cells_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: timing_aware_study.main(["--study", str(tmp_path), "--out", "x"]))
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "--study" in err


@pytest.mark.slow
def test_the_noise_budget_is_the_records_residuals(study, tmp_path):
    """experiments.timing_noise_budget: the commit's and the last decision's residual sd are the
    records', the placement fit removes at most what is there, and the floors are reported."""
    res = tmp_path / "nb"
    assert timing_noise_budget.main(["--study", str(study), "--out", str(res)]) == 0
    (row,) = list(csv.DictReader(open(res / "budget.csv")))
    (cell,) = timing_aware_study.cells(study, "aware_through")
    arm = sorted(_records(cell / "aware_through"), key=lambda r: r["trial"])
    final = np.concatenate([np.asarray(r["timed_residual_final"], float) for r in arm])
    commit = np.concatenate(
        [np.asarray(r["residual"], float)[1 : len(r["timed_residual_final"]) + 1] for r in arm]
    )
    ok = np.isfinite(final) & np.isfinite(commit)
    assert float(row["final_sd_mm"]) == pytest.approx(1e3 * final[ok].std(), rel=1e-6)
    assert float(row["commit_sd_mm"]) == pytest.approx(1e3 * commit[ok].std(), rel=1e-6)
    assert 0.0 <= float(row["r2_placement"]) <= 1.0
    assert float(row["final_less_placement_sd_mm"]) <= float(row["final_sd_mm"]) + 1e-9
    assert (res / "budget.png").stat().st_size > 0
    summary = tmp_path / "res"
    assert timing_aware_study.main(["--study", str(study), "--out", str(summary)]) == 0
    (srow,) = list(csv.DictReader(open(summary / "study.csv")))
    n = int(srow["trials"])
    steps = robust_timing.QUICK["steps"]  # the study audit: 1 state per trial
    assert float(srow["certified_floor"]) == pytest.approx(certified_floor(n, 1, steps))
    assert float(srow["any_audit_arm"]) <= float(srow["bound_certified_arm"])


def test_the_noise_budget_without_cells_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: timing_noise_budget.main(["--study", str(tmp_path), "--out", "x"]))
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "--study" in err


def test_the_fall_step_groups_are_medians_of_their_steps():
    """experiments.timing_fall_steps._row: medians, shares and counts over the pooled steps."""
    parts = [
        {"duration": np.array([0.33, 0.19]), "lateral": np.array([0.2, 0.4]),
         "active": np.array([1.0, 0.0])},
        {"duration": np.array([0.18, np.nan]), "lateral": np.array([0.45, 0.5]),
         "active": np.array([0.0, 0.0])},
    ]  # fmt: skip
    row = timing_fall_steps._row("g", 2, parts)
    assert row["steps"] == 3 and row["trials"] == 2
    assert row["duration_median_s"] == pytest.approx(0.19)
    assert row["short_share"] == pytest.approx(2 / 3)
    assert row["lateral_median_m"] == pytest.approx(0.425)
    assert row["active_share"] == pytest.approx(0.25)
