"""The transfer study's grid: robot variants x push sizes x DTCBF rates, each cell's trial set-up
and folder.

A cell (variant, dmax, alpha) is one run of the validation machinery (testbed.study.trial through
testbed.runner.pool) in ``OUT/<variant>/dmax_<d>_alpha_<a>/``; every stage of experiments.transfer
finds a cell's files here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from testbed.study.compare import REDUCED_TRIALS  # fresh-push reduced-order trials per cell
from testbed.study.trial import TrialConfig
from testbed.study.trial_audit import AUDIT_PUSHES

VARIANTS = {  # name: (leg-mass variant, centre of pressure held at the sole centre)
    "light": ("light", True),
    "nominal": ("nominal", True),
    "heavy": ("heavy", True),
    "ankle": ("nominal", False),
}
DMAX = (0.05, 0.1, 0.2, 0.3)  # push sizes, m/s
ALPHA = (0.9, 0.95, 0.99, 0.999)  # DTCBF rates
TRIALS = 500  # per cell
STEPS = 75  # horizon K, steps
QUICK = dict(
    variants=("nominal", "ankle"),
    dmax=(0.1, 0.3),
    alpha=(0.9, 0.999),
    trials=3,
    steps=10,
    audit_pushes=5,
    reduced_trials=500,
)


@dataclasses.dataclass(frozen=True)
class Study:
    variants: tuple[str, ...] = ("nominal", "ankle", "light", "heavy")
    dmax: tuple[float, ...] = DMAX  # m/s
    alpha: tuple[float, ...] = ALPHA
    trials: int = TRIALS  # per cell
    steps: int = STEPS  # horizon K
    seed: int = 0
    audit_states: int = 1  # re-simulated states per trial
    audit_pushes: int = AUDIT_PUSHES  # fresh pushes per audited state
    reduced_trials: int = REDUCED_TRIALS

    def cells(self):
        return [(v, d, a) for v in self.variants for d in self.dmax for a in self.alpha]

    def trial_config(self, variant: str, dmax: float, alpha: float):
        model, hold_cop = VARIANTS[variant]
        return TrialConfig(
            dmax=dmax,
            alpha=alpha,
            steps=self.steps,
            model=model,
            hold_cop=hold_cop,
            audit_states=self.audit_states,
            audit_pushes=self.audit_pushes,
        )


def cell_dir(out: Path, variant: str, dmax: float, alpha: float) -> Path:
    return Path(out) / variant / f"dmax_{dmax:g}_alpha_{alpha:g}"
