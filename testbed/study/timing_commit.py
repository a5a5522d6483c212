"""The timing-aware arm's decision (`controllers.timing.commit.TimingCommit`) from a trial's
options (`testbed.study.trial.TrialConfig`: ``timing_*``, ``swing_reach``)."""

from __future__ import annotations

from controllers.timing.commit import TimingCommit
from controllers.timing.reach import SwingReach

REDECIDE_THROUGH = ("through", "moving", "innovation", "compensate")  # re-decided to the freeze


def timing_commit(config, spec, obstacle) -> TimingCommit:
    """The decision of ``config`` (a `TrialConfig` with ``timing_aware``) for the walk ``spec``
    (`testbed.sim.walk.WalkSpec`: its gait and swing gains) and the (shifted) disk."""
    return TimingCommit(
        obstacle, config.alpha, spec.walk.gait, config.dmax, phase=config.timing_phase,
        predicted=config.timing_predicted, cap=config.timing_cap,
        swing_rescue=config.timing_swing == "rescue",
        through=config.timing_redecide in REDECIDE_THROUGH,
        preview=config.timing_preview, moving=config.timing_redecide == "moving",
        from_model=config.timing_redecide == "innovation",
        compensate=config.timing_redecide == "compensate",
        w_t=config.timing_weight, reach=swing_reach(config, spec), lag=lag_model(config),
        state=config.timing_state,
    )  # fmt: skip


def swing_reach(config, spec) -> SwingReach | None:
    """The timing-aware decisions' reach limit (`controllers.timing.reach`; None: off): the
    re-planned swing's shortest segment is the walk's (`controllers.walking.WalkingController`)."""
    if config.swing_reach == 0:
        return None
    if not (config.timing_aware and config.swing_replan):
        raise ValueError("swing_reach goes with timing_aware and swing_replan")
    return SwingReach(config.swing_reach, min_segment=2.0 / spec.walk.gains.wn_swing)


def lag_model(config) -> str:
    """How the timing-aware decisions take the swing's tracking lag (`TimingCommit.lag`,
    `controllers.timing.placement`): a model of the moved swing path only."""
    if config.timing_lag != "off" and config.swing_replan:
        raise ValueError("timing_lag models the moved swing path: not with swing_replan")
    return config.timing_lag
