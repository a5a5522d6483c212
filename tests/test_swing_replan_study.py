"""experiments.swing_replan: the lag fit recovers a known slope, the comparison's numbers are the
records', and bad input is a one-line error."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from experiments import swing_replan, timing_aware_study
from experiments.timing_noise_budget import lag_fit
from testbed.runner.cli import cli_main
from tests.quick_study import quick_study, records


def test_the_lag_fit_recovers_a_known_slope():
    rng = np.random.default_rng(3)
    move = rng.normal(0.0, 0.04, size=(4000, 2))
    place = -0.27 * move + [0.004, -0.002] + rng.normal(0.0, 0.005, size=move.shape)
    place[::50] = np.nan  # unplaced steps are left out
    k, r2 = lag_fit(move, place)
    # the slope's standard error is about 0.005 / (0.04 sqrt(2 * 3920)) = 0.0014
    assert k == pytest.approx(-0.27, abs=0.006)
    expected_r2 = 0.27**2 * 0.04**2 / (0.27**2 * 0.04**2 + 0.005**2)
    assert r2 == pytest.approx(expected_r2, abs=0.02)


def test_a_folder_without_cells_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: swing_replan.main(["--study", str(tmp_path), "--out", str(tmp_path)]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--study" in err and "aware_replan" in err
    assert not (tmp_path / "swing.csv").exists()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("swing")
    return quick_study(out, "aware_compensate", "aware_replan", "fixed_replan")


@pytest.mark.slow
def test_the_comparison_is_therecords(study, tmp_path):
    res = tmp_path / "res"
    assert swing_replan.main(["--study", str(study), "--out", str(res)]) == 0
    (row,) = list(csv.DictReader(open(res / "swing.csv")))
    (cell,) = timing_aware_study.cells(study, "aware_replan")
    for key, arm in (("moved", "aware_compensate"), ("replan", "aware_replan")):
        recs = records(cell / arm)
        assert int(row[f"{key}_falls"]) == sum(r["outcome"] == "fall" for r in recs)
        err = np.concatenate(
            [np.asarray(r["timed_placement_error"], float).reshape(-1, 2) for r in recs]
        )
        dist = np.linalg.norm(err, axis=1)
        dist = dist[np.isfinite(dist)]
        assert float(row[f"{key}_placement_median_mm"]) == pytest.approx(1e3 * np.median(dist))
        # F_k at the touchdown from the records' own expectations
        h_hat = [np.r_[r["h_hat"][:1], r["timed_h_hat_touchdown"]] for r in recs]
        resid = np.concatenate(
            [np.asarray(r["h"][1 : 1 + h.size]) - h for r, h in zip(recs, h_hat)]
        )
        resid = resid[np.isfinite(resid)]
        assert float(row[f"{key}_touchdown_residual_mean_mm"]) == pytest.approx(1e3 * resid.mean())
    # aware_replan's own filtration is the touchdown's: its recorded residuals are those
    recs = records(cell / "aware_replan")
    own = np.concatenate([np.asarray(r["residual"], float) for r in recs])
    own = own[np.isfinite(own)]
    assert float(row["replan_touchdown_residual_sd_mm"]) == pytest.approx(1e3 * own.std(ddof=1))
    fixed = records(cell / "fixed_replan")
    assert row["fixed_walked"] == "True"
    assert int(row["fixed_replan_unsafe"]) == sum(r["outcome"] == "unsafe" for r in fixed)
    text = (res / "report.md").read_text()
    assert text.startswith("# Swing path moved") and "## The fixed-timing filter" in text
    assert (res / "swing.png").stat().st_size > 10_000
