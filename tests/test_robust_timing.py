"""The timing-robust filter study in its --quick setting: both filters' trials, the paired table,
resume."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _cli(args):
    return subprocess.run(
        [sys.executable, "-m", "experiments.robust_timing", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.slow
def test_quick_study_pairs_the_two_filters_and_resumes(tmp_path):
    out = tmp_path / "robust"
    res = _cli(["--quick", "--workers", "1", "--quiet", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-3000:]
    cell = out / "nominal" / "dmax_0.3_alpha_0.99"
    for name in ("fixed", "robust"):
        assert len((cell / name / "trials.jsonl").read_text().splitlines()) == 4
    assert '"robust_timing": true' in (cell / "robust" / "trials.run.json").read_text()
    assert "robust_timing" not in (cell / "fixed" / "trials.run.json").read_text()
    with open(out / "robust_timing.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert int(row["trials"]) == 4
    for name in ("fixed", "robust"):
        assert int(row[f"unsafe_{name}"]) + int(row[f"falls_{name}"]) <= 4
    assert (
        int(row["unsafe_only_fixed"]) <= int(row["unsafe_fixed"])
        and 0 <= float(row["unsafe_p"]) <= 1
    )
    assert (out / "robust_timing.png").stat().st_size > 0 and "paired" in (
        out / "robust_report.md"
    ).read_text()
    again = _cli(["--quick", "--workers", "1", "--quiet", "--out", str(out)])
    assert again.returncode == 0 and "filter" not in again.stderr  # nothing simulated again
    with open(out / "robust_timing.csv", newline="") as f:
        assert list(csv.DictReader(f)) == [row]

    # The safety-aware timing arm: only its own trials run; the fixed filter's are reused.
    safe = _cli(["--quick", "--arm", "safe", "--workers", "1", "--quiet", "--out", str(out)])
    assert safe.returncode == 0, safe.stderr[-3000:]
    assert "safe filter" in safe.stderr and "fixed filter" not in safe.stderr
    assert '"safe_timing": true' in (cell / "safe" / "trials.run.json").read_text()
    with open(out / "safe_timing.csv", newline="") as f:
        (srow,) = list(csv.DictReader(f))
    assert srow["unsafe_fixed"] == row["unsafe_fixed"] and int(srow["unsafe_safe"]) <= 4


@pytest.mark.parametrize(
    "args, message",
    [
        (["--cells", "bogus:0.1:0.9"], "unknown variant"),
        (["--arm", "magic"], "unknown arm"),
        (["--trials", "0"], "trials"),
        (["--baseline", "nowhere", "--quick"], "does not hold this cell"),
    ],
)
def test_bad_input_is_a_one_line_error(tmp_path, args, message):
    res = _cli([*args, "--out", str(tmp_path / "o")])
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr
