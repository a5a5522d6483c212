"""experiments.touchdown_timing: the re-walk reproduces the stored residuals (a changed record is
refused), and the table's counts are the steps'."""

from __future__ import annotations

import csv
import json
import shutil

import pytest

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
