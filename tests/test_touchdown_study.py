"""experiments.touchdown_study: the two versions are one walk, the comparison's numbers are the
records', the touchdown-time model changes h_hat and nothing else, and a changed walk is refused."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from controllers.timing.commit import CONTROL_PERIOD
from experiments import timing_aware_study, touchdown_study
from testbed.runner.cli import cli_main
from tests.quick_study import quick_study, records


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return quick_study(tmp_path_factory.mktemp("ontime"), "aware_landing", "aware_ontime")


@pytest.mark.slow
def test_the_comparison_is_the_records(study, tmp_path):
    res = tmp_path / "res"
    assert touchdown_study.main(["--study", str(study), "--out", str(res)]) == 0
    (row,) = list(csv.DictReader(open(res / "touchdown_study.csv")))
    (cell,) = timing_aware_study.cells(study, "aware_ontime")
    planned, modelled = records(cell / "aware_landing"), records(cell / "aware_ontime")
    changed = 0
    for a, b in zip(planned, modelled):  # one walk: the same h, decisions and landings
        assert a["h"] == b["h"] and a["timed_r"] == b["timed_r"]
        assert a["timed_u_final"] == b["timed_u_final"]
        contact = np.asarray(b["timed_contact"], float)
        ticks = contact / CONTROL_PERIOD
        assert np.all(contact >= CONTROL_PERIOD - 1e-12)
        np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9)
        changed += int(np.any(np.asarray(a["h_hat"], float) != np.asarray(b["h_hat"], float)))
    assert changed >= 1  # the model moved h_hat in some trial
    for key, recs in (("planned", planned), ("modelled", modelled)):
        resid = np.concatenate([np.asarray(r["residual"], float) for r in recs])
        resid = resid[np.isfinite(resid)]
        assert float(row[f"{key}_residual_mean_mm"]) == pytest.approx(1e3 * resid.mean())
        assert float(row[f"{key}_residual_sd_mm"]) == pytest.approx(1e3 * resid.std(ddof=1))
    assert int(row["unsafe"]) == sum(r["outcome"] == "unsafe" for r in planned)
    assert (res / "report.md").read_text().startswith("# The certificate with the touchdown")
    assert (res / "touchdown_study.png").stat().st_size > 0


@pytest.mark.slow
def test_a_changed_walk_is_refused(study, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(study, broken)
    (cell,) = timing_aware_study.cells(broken, "aware_ontime")
    path = cell / "aware_ontime" / "trials.jsonl"
    recs = records(cell / "aware_ontime")
    recs[0]["h"][1] += 1e-6
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    argv = ["--study", str(broken), "--out", str(tmp_path / "res")]
    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: touchdown_study.main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "walk differs" in err
