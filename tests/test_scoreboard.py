"""experiments.scoreboard: each target's count of cells met, from hand-made study rows whose
answers are known, and its refusal of a folder without studies."""

import csv

import pytest

from experiments.scoreboard import cell_rows, fixed_rows, main, stored_studies, study_rows
from testbed.runner.cli import cli_main

BASE = dict(  # a cell meeting every target
    variant="nominal", dmax=0.2, alpha=0.99, trials=200, unsafe_fixed=3, unsafe_arm=0,
    falls_fixed=10, falls_arm=9, falls_only_fixed=3, falls_only_arm=2, unsafe_target_met=True,
    falls_target_met=True, residual_mean_mm=-1.0, residual_sd_mm=8.0, analytic_sigma_mm=7.5,
    delta_upper_mm=20.0, analytic_delta_mm=15.0, gap_mean_mm=4.0, gap_neg_p99_mm=10.0,
    audit_below_c_share=0.02, verdict_arm="holds",
)  # fmt: skip


def _write(root, folder, rows):
    path = root / "results" / "timing_aware" / folder / "study.csv"
    path.parent.mkdir(parents=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_counts_each_target_per_cell_group(tmp_path):
    misses = [  # each misses one target (the first two, their boundaries' wrong side)
        dict(residual_mean_mm=1.51),
        dict(residual_sd_mm=9.01),  # 1.2 x 7.5 = 9.0
        dict(delta_upper_mm=30.1),
        dict(gap_mean_mm=-0.1),
        dict(gap_neg_p99_mm=15.1),
        dict(audit_below_c_share=0.051),
        dict(verdict_arm="vacuous"),
        dict(unsafe_target_met=False),
        dict(falls_target_met=False, falls_arm=20, falls_only_arm=13),
    ]
    rows = [BASE | m | dict(alpha=0.99 + i / 1e4) for i, m in enumerate(misses)]
    rows += [BASE | dict(dmax=0.05), BASE | dict(dmax=0.05, residual_mean_mm=-1.5)]
    _write(tmp_path, "study_ontime", rows)
    out = study_rows(stored_studies(tmp_path))
    assert [(r["study"], r["cells"], r["n_cells"]) for r in out] == [
        ("study_ontime", "dmax 0.2/0.3", 9),
        ("study_ontime", "dmax 0.05", 2),
    ]
    high, low = out
    expected = dict(unsafe=8, falls=8, mean=8, sd=8, delta=8, realized=7, audit=8, certified=8)
    assert {k: high[f"{k}_met"] for k in expected} == expected
    assert all(low[f"{k}_met"] == 2 for k in expected)  # -1.5 mm is within 1.5 mm
    assert high["falls_fixed"] == 90 and high["falls_arm"] == 8 * 9 + 20
    assert high["unsafe_fixed"] == 27 and high["unsafe_arm"] == 0


def test_a_root_without_studies_is_refused_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, ["--root", str(tmp_path), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--root" in err


def test_the_fixed_filters_counts_are_compared_across_studies_sharing_a_cell(tmp_path):
    _write(tmp_path, "study_ontime", [BASE, BASE | dict(alpha=0.999), BASE | dict(dmax=0.3)])
    _write(tmp_path, "study_alip", [BASE, BASE | dict(alpha=0.999, falls_fixed=11)])
    rows = fixed_rows(stored_studies(tmp_path))  # dmax 0.3 is in one study only: left out
    assert [(r["alpha"], r["studies"], r["agree"]) for r in rows] == [
        (0.99, 2, True),
        (0.999, 2, False),
    ]
    assert rows[1]["counts"] == (
        "200 trials: 3 unsafe, 10 falls (study_ontime); 200 trials: 3 unsafe, 11 falls (study_alip)"
    )


def test_each_arms_targets_per_cell_and_those_no_arm_meets(tmp_path):
    _write(tmp_path, "study_ontime", [BASE | dict(audit_below_c_share=0.2), BASE | dict(dmax=0.3)])
    _write(tmp_path, "study_alip", [BASE | dict(audit_below_c_share=0.3, verdict_arm="vacuous")])
    rows = cell_rows(stored_studies(tmp_path))
    assert [(r["dmax"], r["aware_ontime"], r["aware_alip"]) for r in rows] == [
        (0.2, 7, 6),
        (0.3, 8, ""),
    ]
    assert [r["met_by_none"] for r in rows] == ["audit", ""]
