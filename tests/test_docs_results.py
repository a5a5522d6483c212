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
