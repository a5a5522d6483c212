"""The timing-aware options' checks of `testbed.run` (`testbed.study.run_options`): which
``--timing-*`` and ``--swing-reach`` values are allowed and which options they go with."""

from __future__ import annotations

from controllers.timing.alip import STATES
from controllers.timing.commit import LAG_MODES
from testbed.runner.cli import UsageError, check_choice, check_number
from testbed.study.resume_hint import DEFAULT_TIMING_WEIGHT

MAX_TIMING_PHASE = 0.28  # s, the latest push start (T_SSP - the push duration)

FILTRATIONS = ("commit", "final", "touchdown")  # TrialConfig.timing_filtration
MAX_SWING_REACH = 1000.0  # m/s^2 (a limit beyond it never binds on a footstep within the limits)
MAX_TIMING_WEIGHT = 1e9  # m^2 (beyond it the time part of the cost swamps double precision)


def check_timing_options(args) -> dict:
    """The checked timing-aware options (`TrialConfig`'s ``timing_*`` fields and
    ``swing_reach``) of parsed ``args``, or a one-line `UsageError`."""
    if args.timing_aware and (args.robust_timing or args.safe_timing):
        raise UsageError(
            "--timing-aware replaces the timing arms: not with --robust-timing or --safe-timing"
        )
    timing_phase = check_number("timing-phase", args.timing_phase, 0.0, MAX_TIMING_PHASE)
    if timing_phase != 0 and not args.timing_aware:
        raise UsageError("--timing-phase goes with --timing-aware")
    if args.timing_predicted and (not args.timing_aware or timing_phase != 0):
        raise UsageError("--timing-predicted goes with --timing-aware and no --timing-phase")
    timing_cap = check_number("timing-cap", args.timing_cap, 0.0, MAX_TIMING_PHASE)
    if timing_cap != 0 and not args.timing_predicted:
        raise UsageError("--timing-cap goes with --timing-predicted")
    if args.timing_swing not in ("tmax", "rescue"):
        raise UsageError(f"--timing-swing must be tmax or rescue, got {args.timing_swing!r}")
    if args.timing_swing == "rescue" and not args.timing_predicted:
        raise UsageError("--timing-swing rescue goes with --timing-predicted")
    if args.timing_redecide not in ("commit", "through", "moving", "innovation", "compensate"):
        raise UsageError(
            "--timing-redecide must be commit, through, moving, innovation or compensate, got "
            f"{args.timing_redecide!r}"
        )
    if args.timing_redecide != "commit" and not args.timing_predicted:
        raise UsageError(f"--timing-redecide {args.timing_redecide} goes with --timing-predicted")
    if args.timing_preview and not args.timing_predicted:
        raise UsageError("--timing-preview goes with --timing-predicted")
    timing_weight = check_number("timing-weight", args.timing_weight, 0.0, MAX_TIMING_WEIGHT)
    if timing_weight != DEFAULT_TIMING_WEIGHT and not args.timing_aware:
        raise UsageError("--timing-weight goes with --timing-aware")
    timing_filtration = check_choice("timing-filtration", args.timing_filtration, FILTRATIONS)
    if timing_filtration != "commit" and not args.timing_aware:
        raise UsageError(f"--timing-filtration {timing_filtration} goes with --timing-aware")
    swing_reach = check_number("swing-reach", args.swing_reach, 0.0, MAX_SWING_REACH)
    if swing_reach != 0 and not (args.timing_aware and args.swing_replan):
        raise UsageError("--swing-reach goes with --timing-aware and --swing-replan")
    timing_lag = check_choice("timing-lag", args.timing_lag, LAG_MODES)
    if timing_lag != "off" and (not args.timing_aware or args.swing_replan):
        raise UsageError(
            f"--timing-lag {timing_lag} goes with --timing-aware and not with --swing-replan"
        )
    timing_state = check_choice("timing-state", args.timing_state, STATES)
    if timing_state != "com" and not args.timing_aware:
        raise UsageError(f"--timing-state {timing_state} goes with --timing-aware")
    return dict(
        timing_aware=args.timing_aware,
        timing_phase=timing_phase,
        timing_predicted=args.timing_predicted,
        timing_cap=timing_cap,
        timing_swing=args.timing_swing,
        timing_redecide=args.timing_redecide,
        timing_preview=args.timing_preview,
        timing_weight=timing_weight,
        timing_filtration=timing_filtration,
        swing_reach=swing_reach,
        timing_lag=timing_lag,
        timing_state=timing_state,
    )
