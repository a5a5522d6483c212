"""Re-walking stored timing-aware trials for the step-level studies (`experiments.touchdown_timing`,
`experiments.angular_momentum`): the walk re-run from a record's configuration and seed, every
residual after the last decision checked equal to the record's (1e-9 m), so that what a study
adds is computed on the walk that was recorded."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from controllers.timing.expectation import h_hat
from experiments.timing_aware_pilot import load_run
from testbed.runner.cli import UsageError
from testbed.study.trial import TrialConfig

TOLERANCE = 1e-9  # m: a re-walked residual this far from the record's is another walk


class Step(NamedTuple):
    """One step of a re-walked trial, at its last decision."""

    j: int  # the step (commit) index
    final: object  # its last `StepChoice`
    sample: object  # the `SampleState` of that decision
    y: float  # h at the next sample, m
    residual: float  # the record's residual after the last decision, m


def load_cell(folder: Path, arm: str, first: int, trials: int):
    """A cell's ``arm`` run: (stored configuration, `TrialConfig`, records, seed), with at least
    ``first + trials`` records, else a one-line error naming ``--cells``."""
    cfg, recs, seed = load_run(folder / arm)
    if len(recs) < first + trials:
        raise UsageError(
            f"--cells {folder}: {arm} holds {len(recs)} trials, fewer than {first + trials}"
        )
    return cfg, TrialConfig.from_stored(cfg), recs, seed


def rewalk(config: TrialConfig, seed: int, trial: int, stored: dict, on_tick=None):
    """Re-walk ``trial``: its controller, and its steps (`Step`) whose last decision came with no
    push acting or pending; every step's residual checked against ``stored``'s."""
    from testbed.study.trial import make_walker  # noqa: PLC0415 (imports mujoco)

    seq = np.random.SeedSequence(seed, spawn_key=(trial,))
    walker = make_walker(config, seq, on_tick=on_tick)
    walker.run_until(config.steps)
    c = walker.controller
    commit, obstacle = c.timing_commit, c.timing_commit.obstacle
    recorded = np.asarray(stored["residual"], dtype=float)
    out = []
    for j, (final, sample) in enumerate(zip(c.finals, c.final_samples)):
        if j + 1 >= min(len(c.commits), config.steps) or j >= len(c.touchdown_samples):
            break
        y = float(obstacle.signed_distance(np.asarray(c.commits[j + 1].point)[None, :])[0])
        residual = y - h_hat(sample, final.landing, final.lands, obstacle, commit.model)
        if abs(residual - recorded[j + 1]) > TOLERANCE:
            raise UsageError(
                f"trial {trial}: the re-walk's residual {residual} at step {j} is not the "
                f"record's {recorded[j + 1]} (not this code's walk)"
            )
        if sample.push_accel is None and not sample.push_pending:
            out.append(Step(j, final, sample, y, residual))
    return c, out
