"""experiments.touchdown_timing: the re-walk reproduces the stored residuals (a changed record is
refused), and the table's counts are the steps'."""

from __future__ import annotations

import csv
import json
import shutil

import pytest

from controllers.timing.touchdown import DECAY
from experiments import timing_aware_study, touchdown_timing
from testbed.runner.cli import cli_main
from tests.quick_study import quick_study, records


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    out = quick_study(tmp_path_factory.mktemp("touchdown"), "aware_landing")
    (folder,) = timing_aware_study.cells(out, "aware_landing")
    return folder


@pytest.mark.slow
def test_the_rewalk_is_the_records(cell, tmp_path):
    res = tmp_path / "res"
    argv = ["--cells", str(cell), "--trials", "2", "--out", str(res)]
    assert touchdown_timing.main(argv) == 0
    (row,) = list(csv.DictReader(open(res / "touchdown.csv")))
    assert int(row["trials"]) == 2
    assert int(row["short_steps"]) + int(row["nominal_steps"]) <= int(row["all_steps"])
    assert int(row["all_steps"]) > 0
    assert (res / "touchdown.png").stat().st_size > 0


@pytest.mark.slow
def test_a_changed_record_is_refused(cell, tmp_path, capsys):
    copy = tmp_path / "cell"
    shutil.copytree(cell, copy)
    path = copy / "aware_landing" / "trials.jsonl"
    recs = records(copy / "aware_landing")
    recs[0]["residual"][1] += 1e-6
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    argv = ["--cells", str(copy), "--trials", "1", "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: touchdown_timing.main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not this code's walk" in err


@pytest.mark.slow
def test_calibration_at_the_models_decay_is_the_reports_model_error(cell, tmp_path):
    """``--decays`` with the model's own rate gives the report's model error (two computations of
    one prediction), and another rate a different one."""
    res = tmp_path / "res"
    assert touchdown_timing.main(["--cells", str(cell), "--trials", "2", "--out", str(res)]) == 0
    (row,) = list(csv.DictReader(open(res / "touchdown.csv")))
    argv = ["--cells", str(cell), "--trials", "2", "--decays", f"{DECAY:g},25", "--out", str(res)]
    assert touchdown_timing.main(argv) == 0
    own, other = list(csv.DictReader(open(res / "calibration.csv")))
    assert float(own["decay"]) == DECAY and float(other["decay"]) == 25
    for g in ("short", "all"):
        assert int(own[f"{g}_steps"]) == int(row[f"{g}_steps"])
        if int(own[f"{g}_steps"]):
            assert float(own[f"{g}_error_ms"]) == pytest.approx(float(row[f"{g}_model_error_ms"]))
            assert float(own[f"{g}_rms_ms"]) == pytest.approx(float(row[f"{g}_model_rms_ms"]))
    assert float(own["all_error_ms"]) != float(other["all_error_ms"])
    assert (res / "calibration.md").read_text().startswith("# The touchdown-time model's decay")
