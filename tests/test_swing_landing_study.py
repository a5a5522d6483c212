"""experiments.swing_landing: the comparison's numbers are the records', the two versions are one
walk, and bad input is a one-line error."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from experiments import swing_landing, timing_aware_study
from testbed.runner.cli import cli_main
from tests.quick_study import quick_study, records


def test_a_folder_without_cells_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: swing_landing.main(["--study", str(tmp_path), "--out", str(tmp_path)]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--study" in err and "aware_landing" in err
    assert not (tmp_path / "landing.csv").exists()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("landing")
    return quick_study(out, "aware_compensate", "aware_landing", "aware_lag")


@pytest.mark.slow
def test_the_comparison_is_therecords(study, tmp_path):
    res = tmp_path / "res"
    argv = ["--study", str(study), "--pilot", str(study), "--out", str(res)]
    assert swing_landing.main(argv) == 0
    (row,) = list(csv.DictReader(open(res / "landing.csv")))
    (cell,) = timing_aware_study.cells(study, "aware_landing")
    moved, landed = records(cell / "aware_compensate"), records(cell / "aware_landing")
    for a, b in zip(moved, landed):  # one walk
        assert a["h"] == b["h"] and a["timed_u_final"] == b["timed_u_final"]
    for key, field in (("commanded", "timed_u_final"), ("landing", "timed_u_landing")):
        d = np.concatenate(
            [
                np.linalg.norm(
                    np.asarray(r["timed_u_placed"], float) - np.asarray(r[field], float), axis=1
                )
                for r in landed
            ]
        )
        d = d[np.isfinite(d)]
        assert float(row[f"{key}_distance_median_mm"]) == pytest.approx(1e3 * np.median(d))
    for key, recs in (("commanded", moved), ("landing", landed)):
        resid = np.concatenate([np.asarray(r["residual"], float) for r in recs])
        resid = resid[np.isfinite(resid)]
        assert float(row[f"{key}_residual_mean_mm"]) == pytest.approx(1e3 * resid.mean())
    # the residual on the re-timed steps: residual[k] crosses impact k-1
    pairs = [
        (x, f)
        for r in landed
        for x, f in zip(r["residual"][1:], r["retimed"])
        if x is not None and np.isfinite(x)
    ]
    fixed = [x for x, f in pairs if not f]
    assert float(row["landing_residual_mean_fixed_mm"]) == pytest.approx(1e3 * np.mean(fixed))
    # the pilot arm against the study's on the same trials
    (pilot,) = list(csv.DictReader(open(res / "landing_pilots.csv")))
    assert "aware_reach_falls" not in pilot  # no such arm walked
    lag = records(cell / "aware_lag")
    assert int(pilot["aware_lag_falls"]) == sum(r["outcome"] == "fall" for r in lag)
    assert int(pilot["aware_compensate_falls"]) == sum(r["outcome"] == "fall" for r in moved)
    assert float(pilot["aware_compensate_falls_p"]) == 1.0  # against itself


@pytest.mark.slow
def test_a_different_walk_is_refused(study, tmp_path, capsys):
    broken = tmp_path / "study"
    shutil.copytree(study, broken)
    (cell,) = timing_aware_study.cells(broken, "aware_landing")
    path = cell / "aware_landing" / "trials.jsonl"
    recs = records(cell / "aware_landing")
    recs[0]["h"][1] += 1e-3
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: swing_landing.main(["--study", str(broken), "--out", str(tmp_path / "o")]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "differs" in err
