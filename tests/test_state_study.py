"""The ALIP-against-COM-state comparison (experiments.state_study) on the paired study's --quick
cell: its counts are the records', McNemar's p between the two arms is scipy's, the targets follow
their definitions, and bad input is a one-line error."""

from __future__ import annotations

import csv

import pytest
from scipy.stats import binomtest

from experiments import state_study
from experiments.transfer_verdicts import read_rows
from testbed.runner.cli import cli_main
from tests.quick_study import quick_study, records


@pytest.mark.slow
def test_the_comparison_counts_what_the_records_hold(tmp_path):
    study = quick_study(tmp_path / "study", "aware_ontime", "aware_alip")
    res = tmp_path / "res"
    assert state_study.main(["--study", str(study), "--out", str(res)]) == 0
    (row,) = list(csv.DictReader(open(res / "state_study.csv")))
    (cell,) = [p.parent for p in study.glob("**/aware_alip")]
    com, alip = records(cell / "aware_ontime"), records(cell / "aware_alip")
    for state, recs in (("com", com), ("alip", alip)):
        assert int(row[f"{state}_unsafe_arm"]) == sum(r["outcome"] == "unsafe" for r in recs)
        assert int(row[f"{state}_falls_arm"]) == sum(r["outcome"] == "fall" for r in recs)
        mean = float(row[f"{state}_residual_mean_mm"])
        assert row[f"{state}_mean_met"] == str(abs(mean) <= 1.5)
        sd, sigma = float(row[f"{state}_residual_sd_mm"]), float(row["analytic_sigma_mm"])
        assert row[f"{state}_sd_met"] == str(sd <= 1.2 * sigma)
    assert any(
        a["residual"] != c["residual"] for a, c in zip(alip, com)
    )  # two walks, not one walk relabelled
    f0 = [r["outcome"] == "fall" for r in com]
    f1 = [r["outcome"] == "fall" for r in alip]
    only1 = sum(a and not b for a, b in zip(f1, f0))
    only0 = sum(b and not a for a, b in zip(f1, f0))
    p = binomtest(only1, only1 + only0, 0.5).pvalue if only1 + only0 else 1.0
    assert float(row["falls_p"]) == pytest.approx(p)
    text = (res / "report.md").read_text()
    assert state_study.table(read_rows(res / "state_study.csv")) in text  # docs/results.md's
    assert text.startswith("# The timing-aware arm on the ALIP state") and "| targets met" in text
    assert (res / "state_study.png").stat().st_size > 0


def test_a_folder_without_both_arms_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "x" / "dmax_0.2_alpha_0.99" / "aware_alip").mkdir(parents=True)
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: state_study.main(["--study", str(tmp_path / "x"), "--out", "o"]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "aware_ontime/ and aware_alip/" in err
