"""The figure scripts run end to end and write what they promise (small sample sizes)."""

import csv
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_all_figures_write_csv_and_png(tmp_path):
    out = tmp_path / "figs"
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.figures", "--out", str(out), "--trials", "200"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    for name in (
        "fig1.csv",
        "fig1.png",
        "legacy/fig1.csv",
        "fig2.csv",
        "fig2.png",
        "fig3.csv",
        "fig3.png",
    ):
        assert (out / name).stat().st_size > 0, name
    with open(out / "fig1.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12
    assert list(rows[0]) == [
        "alpha",
        "dmax",
        "K",
        "trials",
        "failures",
        "failure_rate",
        "ci_low",
        "ci_high",
        "bound",
    ]
    for row in rows:
        assert int(row["trials"]) == 200 and int(row["K"]) == 75
        assert float(row["ci_low"]) <= float(row["failure_rate"]) <= float(row["ci_high"])
        assert float(row["ci_low"]) <= float(row["bound"]) + 1e-12  # the bound is never beaten


def test_fig1_rejects_bad_input():
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.fig1_hlip", "--out", "/tmp/x", "--trials", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]  # argparse: usage, then the one-line error
    assert "error" in last and "--trials" in last and "Traceback" not in proc.stderr
