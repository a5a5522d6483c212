"""docs/results.md and the README's results block are generated from results/, and CI checks
them."""

import shutil
import subprocess
import sys
from pathlib import Path

from experiments.docs_results import BEGIN, END, readme_block, results_md

ROOT = Path(__file__).resolve().parents[1]


def test_generated_from_the_stored_results(tmp_path):
    shutil.copytree(
        ROOT / "results" / "transfer",
        tmp_path / "results" / "transfer",
        ignore=shutil.ignore_patterns("*.png"),
    )
    text = results_md(tmp_path)
    assert (
        "## Transfer study: 64 cells, 32000 trials" in text
        and "| nominal | analytic | 16 |" in text
    )
    assert (
        "Coverage" not in text
    )  # no coverage results in this root: no section, no invented numbers
    block = readme_block(tmp_path)
    assert (
        block.count("\n") == 6
        and "nominal: 16 cells x 500 trials" in block
        and "tightness" in block
    )


def test_check_passes_on_the_repository_and_readme_has_the_block():
    readme = (ROOT / "README.md").read_text()
    assert readme.index(BEGIN) < readme.index(END)
    res = subprocess.run(
        [sys.executable, "-m", "experiments.docs_results", "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr


def test_timing_aware_pilots_are_tabled_from_their_csv(tmp_path):
    folder = tmp_path / "results" / "timing_aware" / "x"
    folder.mkdir(parents=True)
    cols = (
        "arm,trials,unsafe_pre_impact,falls,mcnemar_p_falls,residual_mean_mm,residual_sd_mm,"
        "analytic_sigma_mm,filter_gap_mean_mm,filter_gap_neg_p99_mm,footstep_change_p90_mm,"
        "r_p05_p25_p50_p75_p95_s"
    )
    (folder / "pilot.csv").write_text(
        cols + "\nfixed,50,3,4,1.0,-2.0,30.0,30.1,4.0,90,70,\n"
        "aware,50,0,9,0.031,-1.5,40.0,30.1,20.0,0,60,0.1 0.1 0.1 0.2 0.3\n"
    )
    (folder / "summary.md").write_text("# Timing-aware pilot: light, dmax 0.2, alpha 0.999\n")
    text = results_md(tmp_path)
    assert "### Timing-aware pilot: light, dmax 0.2, alpha 0.999" in text
    assert "| aware | 50 | 0 | 9 (0.031) | -1.5 / 40.0 (30.1) | 20.0 / 0 | 60 |" in text
    block = readme_block(tmp_path)
    assert "falls: fixed-timing filter 4; aware 9" in block


def test_the_arm_line_counts_the_cells_meeting_each_target():
    from experiments.docs_timing_tables import arm_line  # noqa: PLC0415

    def row(mean, sd, delta, gap_neg, share, falls):
        return {
            "trials": 200, "unsafe_fixed": 0, "unsafe_arm": 0, "falls_fixed": 5,
            "falls_arm": falls, "falls_only_fixed": 1, "falls_only_arm": falls - 4,
            "residual_mean_mm": mean, "residual_sd_mm": sd, "analytic_sigma_mm": 30.0,
            "delta_upper_mm": delta, "analytic_delta_mm": 100.0, "gap_mean_mm": 20.0,
            "gap_neg_p99_mm": gap_neg, "audit_below_c_share": share,
        }  # fmt: skip

    good, bad = row(0.5, 35.0, 190.0, 0.0, 0.04, 6), row(-2.0, 37.0, 210.0, 101.0, 0.06, 9)
    line = arm_line([good, bad], "aware_replan", "study_replan")
    for target in ("residual mean within 1.5 mm", "residual sd within 1.2x", "delta within 2x",
                   "realized condition", "audit <= 5%"):  # fmt: skip
        assert f"{target} in 1," in line or f"{target} in 1 of 2" in line, target
    assert "falls 10 -> 15" in line and "2 cells x 200" in line
    assert "`aware_replan`" in line and "timing_aware/study_replan/report.md" in line


def test_the_low_dmax_line_counts_the_realized_condition_and_the_audit():
    from experiments.docs_timing_tables import low_line  # noqa: PLC0415

    def row(gap_mean, gap_neg, share, verdict):
        return {
            "trials": 200, "unsafe_fixed": 1, "unsafe_arm": 2, "residual_mean_mm": 0.0,
            "residual_sd_mm": 7.0, "analytic_sigma_mm": 7.5, "delta_upper_mm": 20.0,
            "analytic_delta_mm": 25.5, "gap_mean_mm": gap_mean, "gap_neg_p99_mm": gap_neg,
            "audit_below_c_share": share, "verdict_analytic_arm": verdict,
        }  # fmt: skip

    rows = [row(5.0, 10.0, 0.04, "holds"), row(-1.0, 10.0, 0.3, "violated"),
            row(6.0, 30.0, 0.05, "untestable")]  # fmt: skip
    line = low_line(rows, "aware_ontime", "study_ontime_005")
    assert "3 cells x 200" in line and "unsafe 3 -> 6" in line and "violated in 1;" in line
    assert "gap mean -1 to 6 mm" in line and "at most 30.0 mm (met in 1)" in line
    assert "in 4.0-30.0% of states (<= 5% in 2)" in line
    assert "timing_aware/study_ontime_005/report.md" in line


def test_the_swing_table_divides_by_the_analytic_values_and_marks_missing_ones():
    from experiments.docs_timing_tables import swing_table  # noqa: PLC0415

    row = {
        "variant": "light", "dmax": 0.2, "alpha": 0.99, "analytic_sigma_mm": 30.0,
        "analytic_delta_mm": 100.0, "moved_trials": 200, "moved_unsafe": 1, "replan_unsafe": 0,
        "moved_falls": 7, "replan_falls": 10, "moved_falls_p": 0.5,
        "moved_placement_median_mm": 20.0, "replan_placement_median_mm": 5.0,
        "moved_lag_slope": -0.25, "replan_lag_slope": -0.05,
        "moved_final_residual_mean_mm": -3.0, "replan_final_residual_mean_mm": 0.5,
        "moved_final_residual_sd_mm": 36.0, "replan_final_residual_sd_mm": 33.0,
        "moved_touchdown_gap_neg_p99_mm": float("nan"), "replan_touchdown_gap_neg_p99_mm": 70.0,
    }  # fmt: skip
    line = swing_table([row]).splitlines()[2]
    assert "| 1 -> 0 | 7 -> 10 (0.5) | 20.0 -> 5.0 | -0.250 -> -0.050 |" in line
    assert "-3.0 -> +0.5 mm, 1.20 -> 1.10 | - -> 0.70 |" in line
