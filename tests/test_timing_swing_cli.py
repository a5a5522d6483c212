"""The rescue-timed swing clock of the predicted-end arm (``--timing-swing rescue``): its option
checks, its resume hint, and the clock it gives the swing before the commit."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from testbed.run import main
from testbed.runner.cli import cli_main
from testbed.runner.run_folder import read_trials
from testbed.study.run_options import parse_args, resume_command
from testbed.study.trial import TrialConfig


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--timing-swing", "rescue"], "--timing-swing rescue goes with --timing-predicted"),
        (["--timing-aware", "--timing-swing", "rescue"], "goes with --timing-predicted"),
        (["--timing-swing", "x"], "--timing-swing must be tmax or rescue, got 'x'"),
    ],
)
def test_the_option_is_checked_in_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv + ["--no-video"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert message in err


def test_the_resume_hint_keeps_the_clock():
    config = TrialConfig(
        timing_aware=True, timing_predicted=True, timing_cap=0.23, timing_swing="rescue"
    )
    args = parse_args(shlex.split(resume_command(config, 5, Path("runs/x"), 40))[3:])
    assert args.timing_swing == "rescue" and args.timing_predicted
    assert "timing_swing" not in TrialConfig(timing_aware=True).to_dict()
    assert config.to_dict()["timing_swing"] == "rescue"


def test_the_rescue_clock_changes_the_run_and_tmax_is_the_default(tmp_path):
    common = ["--dmax", "0.2", "--model", "light", "--steps", "4", "--trials", "1", "--seed", "1"]
    common += ["--audit-states", "0", "--no-video", "--workers", "1", "--quiet"]
    common += ["--timing-aware", "--timing-predicted", "--timing-cap", "0.23"]
    for name, extra in (("default", []), ("tmax", ["--timing-swing", "tmax"])):
        assert main(common + extra + ["--out", str(tmp_path / name)]) == 0
    assert main(common + ["--timing-swing", "rescue", "--out", str(tmp_path / "rescue")]) == 0
    runs = {n: read_trials(tmp_path / n / "trials.jsonl")[0] for n in ("default", "tmax", "rescue")}
    assert runs["default"]["footsteps"] == runs["tmax"]["footsteps"]
    assert runs["rescue"]["footsteps"] != runs["tmax"]["footsteps"]
