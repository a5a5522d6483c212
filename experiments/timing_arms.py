"""The arms of the paired timing study (`experiments.robust_timing`): what each sets in
`testbed.study.trial.TrialConfig`, its label and what the report says it is."""

from __future__ import annotations

from typing import NamedTuple


class Arm(NamedTuple):
    changes: dict  # TrialConfig fields the arm sets
    label: str  # in the figure's legend and the report's title
    text: str  # what the report says the arm is


THROUGH = {  # aware_through's options, which the later timing-aware arms vary
    "timing_aware": True,
    "timing_predicted": True,
    "timing_cap": 0.12,
    "timing_swing": "rescue",
    "timing_redecide": "through",
    "timing_weight": 1e6,
}

ARMS = {
    "robust": Arm(
        {"robust_timing": True},
        "timing-robust filter",
        "the timing-robust filter (the row for every duration timing adaptation may give the "
        "next step)",
    ),
    "safe": Arm(
        {"safe_timing": True},
        "safety-aware timing adaptation",
        "the paper's filter with a safety-aware timing adaptation (re-timed steps choose among the "
        "durations whose predicted pre-impact COM keeps h >= alpha h(x_k))",
    ),
    "aware": Arm(
        {"timing_aware": True},
        "timing-aware filter (push-ended sample)",
        "the timing-aware filter (docs/timing-aware.md: footstep and step time decided together "
        "when the step's push has ended; its unsafe event is h at those samples)",
    ),
    "aware_phase": Arm(
        {"timing_aware": True, "timing_phase": 0.2},
        "timing-aware filter (sample at 0.2 s)",
        "the timing-aware filter sampled at a fixed 0.2 s into single support (the push pending, "
        "measured in progress, or over; its unsafe event is h at those samples)",
    ),
    "aware_predicted": Arm(
        {"timing_aware": True, "timing_predicted": True},
        "timing-aware filter (predicted-end sample)",
        "the timing-aware filter sampling h at the LIP's predicted end of single support from the "
        "push-ended commit, re-deciding after it (its unsafe event is h at those samples)",
    ),
    "aware_capped": Arm(
        {"timing_aware": True, "timing_predicted": True, "timing_cap": 0.23},
        "timing-aware filter (predicted-end sample, commit capped at 0.23 s)",
        "the predicted-end variant committing at the push's end or 0.23 s into single support, "
        "whichever is first (its unsafe event is h at those samples)",
    ),
    "aware_through": Arm(
        THROUGH,
        "timing-aware filter (commit by 0.12 s, re-decided through the step)",
        "the predicted-end variant committing at the push's end or 0.12 s into single support, "
        "re-deciding until the footstep freezes against the commit's row shifted by the push's "
        "innovation, its swing on the rescue-timed clock, the step time changed only where no "
        "footstep meets the row (its unsafe event is h at those samples)",
    ),
    "aware_final": Arm(
        {**THROUGH, "timing_filtration": "final"},
        "timing-aware filter (re-decided through the step, F_k at the last decision)",
        "aware_through with the certificate's information F_k at each step's last decision "
        "instead of the commit: h_hat, the residuals, the filter gap and the audit are the last "
        "decision's (the same walk as aware_through; its unsafe event is h at the samples)",
    ),
    "aware_compensate": Arm(
        {**THROUGH, "timing_redecide": "compensate", "timing_filtration": "final"},
        "timing-aware filter (re-decided through the step against the unshifted row, F_k at the "
        "last decision)",
        "aware_final re-deciding against the commit's row without the innovation shift, so that "
        "the footstep compensates a push seen after the commit and the last decision's own "
        "condition holds (its unsafe event is h at the samples)",
    ),
    "aware_touchdown": Arm(
        {**THROUGH, "timing_redecide": "compensate", "timing_filtration": "touchdown"},
        "timing-aware filter (compensating re-decisions, F_k at the touchdown)",
        "aware_compensate with the certificate's information F_k at each step's impact: h_hat, "
        "the residuals, the filter gap and the audit from the measured state there and the "
        "placed footstep (the same walk as aware_compensate; its unsafe event is h at the "
        "samples)",
    ),
    "fixed_replan": Arm(
        {"swing_replan": True},
        "fixed-timing filter, swing re-planned",
        "the paper's fixed-timing filter with the swing foot's horizontal path re-planned from its "
        "reference's current state at each new target (controllers/swing.py) instead of moved "
        "at once",
    ),
    "aware_replan": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "touchdown",
            "swing_replan": True,
        },
        "timing-aware filter (compensating re-decisions, F_k at the touchdown, swing re-planned)",
        "aware_touchdown with the swing foot's horizontal path re-planned from its reference's "
        "current state at each new target or step time, so a late re-decision is in the path's "
        "feed-forward instead of a jump the foot tracks only in part (its unsafe event is h at "
        "the samples)",
    ),
    "aware_reach": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "touchdown",
            "swing_replan": True,
            "swing_reach": 10.0,
        },
        "timing-aware filter (swing re-planned, decisions within the swing's reach)",
        "aware_replan with each decision's footstep within the box whose move adds at most "
        "10 m/s^2 to the re-planned swing reference (controllers/timing/reach.py; its unsafe event "
        "is h at the samples)",
    ),
    "aware_lag": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "filter",
        },
        "timing-aware filter (compensating re-decisions, rows on the predicted landing)",
        "aware_compensate with each decision's DTCBF row imposed on where the swing foot is "
        "predicted to land (its measured tracking state and the swing PD's lag, "
        "controllers/timing/placement.py), and h_hat from that landing (F_k at the last "
        "decision; its unsafe event is h at the samples)",
    ),
    "aware_landing": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "predict",
        },
        "timing-aware filter (compensating re-decisions, h_hat at the predicted landing)",
        "aware_compensate (the same walk) with h_hat of each decision taken at where the swing "
        "foot is predicted to land (its measured tracking state and the swing PD's lag, "
        "controllers/timing/placement.py) instead of the commanded footstep (F_k at the last "
        "decision; its unsafe event is h at the samples)",
    ),
    "aware_ontime": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "touchdown",
        },
        "timing-aware filter (h_hat at the predicted landing and touchdown time)",
        "aware_landing (the same walk) with h_hat of each decision also taken at when the swing "
        "foot is predicted to touch down (its measured height below the reference, decaying; "
        "controllers/timing/touchdown.py) instead of the planned touchdown (F_k at the last "
        "decision; its unsafe event is h at the samples)",
    ),
    "aware_alip": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "touchdown",
            "timing_state": "alip",
        },
        "timing-aware filter (aware_ontime on the ALIP state)",
        "aware_ontime with every decision, sample and touchdown state taking the ALIP's velocity "
        "(the whole body's angular momentum about the stance sole centre over m z0, "
        "controllers/timing/alip.py) for the COM's, so that the swing leg's angular momentum is "
        "in the state instead of the residual (F_k at the last decision; its unsafe event is h "
        "at the samples, predicted from that state)",
    ),
    "aware_alip_model": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "touchdown",
            "timing_state": "alip_model",
        },
        "timing-aware filter (aware_ontime, its step model on the ALIP state)",
        "aware_ontime with every decision's model state, sample and touchdown state taking the "
        "ALIP's velocity (controllers/timing/alip.py) for the COM's while the HLIP law's "
        "footstep and the rescue timing keep the COM's, so that the nominal gait is "
        "aware_ontime's (F_k at the last decision; its unsafe event is h at the samples, "
        "predicted from the ALIP state)",
    ),
    "aware_centroidal": Arm(
        {
            **THROUGH,
            "timing_redecide": "compensate",
            "timing_filtration": "final",
            "timing_lag": "touchdown",
            "timing_state": "centroidal",
        },
        "timing-aware filter (aware_ontime, its step model on the centroidal state)",
        "aware_ontime with every decision's model state, sample and touchdown state taking the "
        "COM velocity plus the angular momentum about the COM over m z0 "
        "(controllers/timing/alip.py) while the HLIP law's footstep and the rescue timing keep "
        "the COM's (F_k at the last decision; its unsafe event is h at the samples)",
    ),
    "aware_innovation": Arm(
        {**THROUGH, "timing_redecide": "innovation"},
        "timing-aware filter (commit by 0.12 s, re-decided from the model's state)",
        "aware_through with each re-decision made from the model's state (the commit's sample "
        "carried by the LIP under the pushes seen) instead of the measured one, so that the "
        "decisions after the commit respond to the pushes only (its unsafe event is h at those "
        "samples)",
    ),
}
