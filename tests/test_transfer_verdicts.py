"""Verdict columns of the transfer study, and the upgrade of a CSV written before they existed."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

from experiments.transfer_verdicts import counts_table, read_rows, upgrade, verdict_columns

ROOT = Path(__file__).resolve().parents[1]


def _row(**kw):
    base = {
        "variant": "nominal",
        "dmax": 0.1,
        "alpha": 0.99,
        "trials": 500,
        "unsafe": 0,
        "falls": 0,
        "diverged": 0,
        "core_seconds_per_trial": 2.0,
        "bound_certified": math.nan,
        "bound_plugin": 0.05,
        "bound_analytic": 1e-5,
    }
    base.update(kw)
    return base


def test_verdict_columns_follow_classify_bound():
    v = verdict_columns(_row())
    assert v["verdict_plugin"] == "holds" and v["verdict_analytic"] == "untestable"
    assert v["verdict_certified"] == "not computed" and v["verdict"] == "not computed"
    assert (
        v["trials_to_test_analytic"] > 1e5
        and v["core_hours_analytic"] == v["trials_to_test_analytic"] * 2 / 3600
    )
    assert (
        math.isinf(v["tightness_plugin"]) and v["tightness_low_plugin"] > 1
    )  # 0 failures: only a lower end
    v = verdict_columns(_row(unsafe=30, trials=100, bound_plugin=0.1, falls=40, bound_analytic=0.6))
    assert v["verdict_plugin"] == "violated" and v["verdict_analytic"] == "vacuous"
    # falls as failures: 70/100 against 0.6 is not violated (lower limit 0.60), 30/100 against 0.1
    # is
    assert v["verdict_plugin_falls_as_failures"] == "violated"


def test_a_legacy_csv_is_upgraded_and_reported(tmp_path):
    """A row of the stored study written the old way (bound_estimated, bound_holds, no verdicts)."""
    with open(ROOT / "results" / "transfer" / "transfer.csv", newline="") as f:
        stored = next(csv.DictReader(f))
    legacy = {k: v for k, v in stored.items() if "certified" not in k and "verdict" not in k}
    legacy = {k: v for k, v in legacy.items() if not k.startswith(("trials_to_test", "core_hours"))}
    legacy = {k: v for k, v in legacy.items() if not k.startswith("tightness")}
    legacy.update(unsafe="0", falls="0", diverged="0", bound_analytic="1e-05")
    legacy["bound_estimated"] = "0.05"
    legacy["bound_estimated_point"] = legacy.pop("bound_plugin_point")
    del legacy["bound_plugin"]
    legacy.update(bound_holds="True", bound_holds_analytic="True", bound_minus_failure="0.05")
    with open(tmp_path / "transfer.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(legacy))
        w.writeheader()
        w.writerow(legacy)
    (tmp_path / "study.json").write_text(
        json.dumps({"trials": 500, "steps": 75, "audit_states": 1})
    )
    res = subprocess.run(
        [sys.executable, "-m", "experiments.transfer_verdicts", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    rows = read_rows(tmp_path / "transfer.csv")
    assert "bound_holds" not in rows[0] and "bound_estimated" not in rows[0]
    assert rows[0]["bound_plugin"] == 0.05 and rows[0]["verdict_plugin"] == "holds"
    assert upgrade(rows[0], 1, 75)["verdict_plugin"] == "holds"  # idempotent
    # 500 trials with 1 audited state each cannot certify below 1 (certified_floor): vacuous
    assert rows[0]["bound_certified"] == 1.0 and rows[0]["certified_from"] == "design floor"
    assert rows[0]["verdict_certified"] == "vacuous"
    bigger = upgrade({**rows[0], "bound_certified": math.nan}, 10, 75)
    assert bigger["certified_floor"] < 0.5 and bigger["verdict_certified"] == "not computed"
    assert "| nominal | plugin | 1 | 0 | 1 | 0 | 0 | 0 |" in (tmp_path / "verdicts.md").read_text()
    assert (tmp_path / "verdicts.png").stat().st_size > 0
    assert counts_table(rows).count("\n") == 4


def test_missing_folder_is_a_one_line_error(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "experiments.transfer_verdicts", str(tmp_path / "none")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "OUT" in res.stderr
