"""The walking controller's step-to-step record: one `StepEvent` per touchdown."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class StepEvent(NamedTuple):
    """Step-to-step data recorded at touchdown k (the pre-impact instant)."""

    k: int
    time: float  # s
    stance: str  # side that was in stance before this impact
    x_pre: np.ndarray  # (6,) measured [p, c, v] relative to the old stance foot
    stance_xy: np.ndarray  # (2,) old stance sole centre
    landed_xy: np.ndarray  # (2,) new stance sole centre
    u_nom: np.ndarray  # (2,) last nominal footstep before the freeze
    u_cmd: np.ndarray  # (2,) commanded (filtered) footstep
    filter_active: bool
    filter_slack: float
    x_pre_planned: np.ndarray  # (6,) pre-impact state predicted when the footstep froze
    step_duration: float  # s
    planned_duration: float  # s, the step time the planner held at touchdown (T_SSP unless adapted)
    retimed: bool  # timing adaptation shortened this step (it left the fixed-T HLIP)
