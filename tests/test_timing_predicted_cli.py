"""The predicted-end variant through the CLI: its options, its resume hint, and the pilot table's
re-decision columns from a tiny run."""

from __future__ import annotations

import csv
import dataclasses
import shlex
from pathlib import Path

import numpy as np
import pytest

from experiments import timing_aware_pilot
from experiments.timing_arms import ARMS
from testbed.run import main
from testbed.runner.cli import cli_main
from testbed.runner.run_folder import read_trials
from testbed.study.run_options import parse_args, resume_command
from testbed.study.trial import TrialConfig


@pytest.mark.parametrize(
    "argv",
    [["--timing-predicted"], ["--timing-aware", "--timing-phase", "0.2", "--timing-predicted"]],
)
def test_predicted_needs_the_push_ended_timing_aware_arm(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv + ["--no-video"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert "--timing-predicted goes with --timing-aware and no --timing-phase" in err


def test_the_resume_hint_keeps_the_variant():
    config = TrialConfig(timing_aware=True, timing_predicted=True)
    args = parse_args(shlex.split(resume_command(config, 5, Path("runs/x"), 40))[3:])
    assert args.timing_aware and args.timing_predicted
    assert "timing_predicted" not in TrialConfig(timing_aware=True).to_dict()
    assert config.to_dict()["timing_predicted"] is True


def test_the_pilot_table_reports_the_re_decisions(tmp_path):
    common = ["--dmax", "0.2", "--model", "light", "--steps", "4", "--trials", "2", "--seed", "1"]
    common += ["--audit-states", "0", "--no-video", "--workers", "1", "--quiet"]
    assert main(common + ["--out", str(tmp_path / "fixed")]) == 0
    assert main(common + ["--out", str(tmp_path / "aware"), "--timing-aware"]) == 0
    predicted = ["--out", str(tmp_path / "predicted"), "--timing-aware", "--timing-predicted"]
    assert main(common + predicted) == 0
    out = tmp_path / "pilot"
    argv = ["--fixed", str(tmp_path / "fixed"), "--arm", f"aware={tmp_path / 'aware'}"]
    argv += ["--arm", f"predicted={tmp_path / 'predicted'}", "--out", str(out)]
    assert timing_aware_pilot.main(argv) == 0
    with open(out / "pilot.csv", newline="") as f:
        rows = {r["arm"]: r for r in csv.DictReader(f)}
    recs = read_trials(tmp_path / "predicted" / "trials.jsonl").values()
    moved = np.concatenate(
        [np.linalg.norm(np.subtract(r["timed_u_final"], r["timed_u_cmd"]), axis=1) for r in recs]
    )
    assert float(rows["predicted"]["redecided_footstep_share"]) == np.mean(moved > 1e-9)
    assert rows["aware"]["redecided_footstep_share"] == "0.0"  # the once-per-step arm never moves
    assert rows["fixed"]["redecided_footstep_share"] == ""


def test_the_paired_study_runs_the_variant_as_an_arm():
    config = dataclasses.replace(TrialConfig(), **ARMS["aware_predicted"].changes)
    assert config.timing_aware and config.timing_predicted and config.timing_phase == 0
