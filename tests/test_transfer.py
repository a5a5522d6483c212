"""The transfer study end to end in its --quick setting: cells on disk, resume, CSV, figures,
report."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.transfer_figures import curve_cells

ROOT = Path(__file__).resolve().parents[1]


def _cli(args):
    return subprocess.run(
        [sys.executable, "-m", "experiments.transfer", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.slow
def test_quick_study_writes_cells_csv_figures_and_report(tmp_path):
    out = tmp_path / "transfer"
    res = _cli(["--quick", "--workers", "1", "--quiet", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-3000:]
    for variant in ("nominal", "ankle"):
        for d in ("0.1", "0.3"):
            for a in ("0.9", "0.999"):
                cell = out / variant / f"dmax_{d}_alpha_{a}"
                assert len((cell / "trials.jsonl").read_text().splitlines()) == 3
                assert json.loads((cell / "trials.run.json").read_text())["config"]["trial"][
                    "hold_cop"
                ] == (variant == "nominal")
    with open(out / "transfer.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["variant"] for r in rows} == {"nominal", "ankle"}
    for r in rows:
        assert int(r["trials"]) == 3 and int(r["K"]) == 10
        assert int(r["falls"]) + int(r["unsafe"]) + int(r["safe"]) + int(r["diverged"]) <= 3
        assert 0.0 <= float(r["bound_analytic"]) <= 1.0 and "bound_holds" not in r
        assert r["verdict_analytic"] in ("violated", "vacuous", "untestable", "holds")
        assert r["verdict"] == r["verdict_certified"] and 0.0 <= float(r["bound_certified"]) <= 1.0
        assert float(r["delta_analytic"]) > 0 and float(r["sigma_analytic"]) > 0
        assert 0.0 <= float(r["retimed_share"]) <= 1.0 and float(r["residual_sd_fixed"]) > 0
    for name in ("heatmap.png", "failure_vs_k.png", "delta_sigma.png", "retiming.png", "report.md"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert (
        "**nominal**" in report
        and "**ankle**" in report
        and "fell" in report
        and "core-seconds" in report
    )
    assert "re-timed" in report

    # Rerun: every cell is complete, nothing is simulated again; the report is rebuilt from disk.
    again = _cli(["--quick", "--workers", "1", "--quiet", "--out", str(out)])
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("3/3 on disk") == 8
    assert (
        len((out / "nominal" / "dmax_0.1_alpha_0.9" / "trials.jsonl").read_text().splitlines()) == 3
    )

    # --cells extends only the named cell; the report and the CSV still cover the whole grid.
    more = _cli(
        [
            "--quick",
            "--workers",
            "1",
            "--quiet",
            "--out",
            str(out),
            "--trials",
            "4",
            "--cells",
            "ankle:0.3:0.999",
        ]
    )
    assert more.returncode == 0, more.stderr[-3000:]
    assert "cell 1/1: ankle, dmax 0.3, alpha 0.999: 3/4 on disk" in more.stderr
    with open(out / "transfer.csv", newline="") as f:
        trials = {
            (r["variant"], r["dmax"], r["alpha"]): int(r["trials"]) for r in csv.DictReader(f)
        }
    assert (
        len(trials) == 8
        and trials.pop(("ankle", "0.3", "0.999")) == 4
        and set(trials.values()) == {3}
    )


@pytest.mark.parametrize(
    "cells",
    ["nominal:0.2", "bogus:0.1:0.9", "nominal:0.1:1.5", "nominal:-0.1:0.9", "nominal:x:0.9", ","],
)
def test_bad_cells_are_one_line_errors(tmp_path, cells):
    res = _cli(["--cells", cells, "--out", str(tmp_path / "t")])
    err = res.stderr.strip()
    assert res.returncode == 2 and err.startswith("error: ") and "\n" not in err, err
    assert not (tmp_path / "t").exists()


def _row(variant, dmax, alpha, trials, failure, bound):
    return dict(
        variant=variant,
        dmax=dmax,
        alpha=alpha,
        trials=trials,
        failure_rate=failure,
        failure_rate_falls_as_failures=failure,
        bound_analytic=bound,
    )


def test_failure_curve_panels_prefer_extended_cells_with_an_informative_bound():
    rows = [
        _row("nominal", 0.2, 0.9, 500, 0.6, 1.0),  # worst, but its bound says nothing
        _row("nominal", 0.2, 0.99, 500, 0.01, 0.34),
        _row("nominal", 0.1, 0.999, 500, 0.0, 5e-6),
        _row("heavy", 0.3, 0.9, 500, 0.4, 1.0),  # heavy has no informative extended cell
        _row("heavy", 0.1, 0.9, 16, 0.9, 0.2),
    ]  # not extended
    picks = [(r["variant"], r["dmax"], r["alpha"]) for r in curve_cells(rows, ["nominal", "heavy"])]
    assert picks[:2] == [("nominal", 0.2, 0.99), ("heavy", 0.3, 0.9)]
    assert ("heavy", 0.1, 0.9) not in picks  # only extended cells when some are
    assert len(picks) == len(set(picks)) <= 6
    # Every cell with the same count (the full grid): the same rule over all cells.
    rows[-1]["trials"] = 500
    picks = [(r["variant"], r["dmax"], r["alpha"]) for r in curve_cells(rows, ["nominal", "heavy"])]
    assert picks[:2] == [("nominal", 0.2, 0.99), ("heavy", 0.1, 0.9)]
