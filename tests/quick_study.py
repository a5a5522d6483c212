"""Helpers of the study-script tests: a quick paired study on disk and its records."""

from __future__ import annotations

import json

import pytest

from experiments import robust_timing
from testbed.runner.cli import cli_main


def quick_study(out, *arms):
    """``experiments.robust_timing --quick`` (one cell, 4 trials of 10 steps, one worker) for each
    arm beside the fixed filter into ``out``; ``out``."""
    for arm in arms:
        argv = ["--quick", "--arm", arm, "--workers", "1", "--quiet", "--out", str(out)]
        with pytest.raises(SystemExit) as exc:
            cli_main(lambda argv=argv: robust_timing.main(argv))
        assert exc.value.code == 0
    return out


def records(folder) -> list[dict]:
    """A run folder's ``trials.jsonl`` records in trial order."""
    recs = [json.loads(line) for line in (folder / "trials.jsonl").read_text().splitlines()]
    return sorted(recs, key=lambda r: r["trial"])
