"""The timing-aware pilot's paired table from two tiny runs of the CLI (same seed and cell)."""

from __future__ import annotations

import csv

import numpy as np

from experiments import timing_aware_pilot
from testbed.run import main
from testbed.runner.run_folder import read_trials


def test_pilot_table_pairs_the_runs_and_counts_from_their_records(tmp_path):
    common = ["--dmax", "0.2", "--model", "light", "--steps", "4", "--trials", "2", "--seed", "1"]
    common += ["--audit-states", "0", "--no-video", "--workers", "1", "--quiet"]
    assert main(common + ["--out", str(tmp_path / "fixed")]) == 0
    assert main(common + ["--out", str(tmp_path / "aware"), "--timing-aware"]) == 0
    out = tmp_path / "pilot"
    argv = ["--fixed", str(tmp_path / "fixed"), "--arm", f"aware={tmp_path / 'aware'}"]
    assert timing_aware_pilot.main(argv + ["--out", str(out)]) == 0
    with open(out / "pilot.csv", newline="") as f:
        rows = {r["arm"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"fixed", "aware"}
    recs = read_trials(tmp_path / "aware" / "trials.jsonl")
    res = np.concatenate([np.asarray(r["residual"], dtype=float) for r in recs.values()])
    assert int(rows["aware"]["steps"]) == res.size
    assert float(rows["aware"]["residual_mean_mm"]) == np.float64(1e3 * res.mean())
    assert int(rows["aware"]["trials"]) == 2 and (out / "h_steps.png").stat().st_size > 0
    assert (
        "r_p05_p25_p50_p75_p95_s" in rows["aware"]
        and rows["fixed"]["r_p05_p25_p50_p75_p95_s"] == ""
    )
