"""The command line that resumes a run (``python -m testbed.run ... --resume``) from its trial
config: every option that shapes the trials, so a resumed run walks the same trials."""

from __future__ import annotations

from pathlib import Path

from testbed.study.trial_audit import AUDIT_PUSHES, AUDIT_STATES  # (no mujoco import)

DEFAULT_TIMING_WEIGHT = 0.01  # m^2, TimingCommit.w_t's default


def resume_command(config, seed: int, out: Path, trials: int) -> str:
    """The command line that resumes this run with ``trials`` trials: every option that shapes the
    trials (`testbed.study.trial.TrialConfig`'s fields the CLI sets; the audit options only when not
    their defaults), the seed and the folder. tests/test_run_cli.py parses it back."""
    return (
        f"python -m testbed.run --dmax {config.dmax:g} --alpha {config.alpha:.10g} --steps "
        f"{config.steps} --seed {seed} --model {config.model} --out {out} --resume --trials "
        f"{trials}"
        + ("" if config.hold_cop else " --ankle")
        + (" --swing-replan" if config.swing_replan else "")
        + (f" --swing-reach {config.swing_reach:g}" if config.swing_reach else "")
        + (f" --timing-lag {config.timing_lag}" if config.timing_lag != "off" else "")
        + (f" --timing-state {config.timing_state}" if config.timing_state != "com" else "")
        + (f" --audit-states {config.audit_states}" if config.audit_states != AUDIT_STATES else "")
        + (f" --audit-pushes {config.audit_pushes}" if config.audit_pushes != AUDIT_PUSHES else "")
        + (" --robust-timing" if config.robust_timing else "")
        + (" --safe-timing" if config.safe_timing else "")
        + (" --timing-aware" if config.timing_aware else "")
        + (f" --timing-phase {config.timing_phase:.10g}" if config.timing_phase else "")
        + (" --timing-predicted" if config.timing_predicted else "")
        + (f" --timing-cap {config.timing_cap:.10g}" if config.timing_cap else "")
        + (f" --timing-swing {config.timing_swing}" if config.timing_swing != "tmax" else "")
        + (
            f" --timing-redecide {config.timing_redecide}"
            if config.timing_redecide != "commit"
            else ""
        )
        + (" --timing-preview" if config.timing_preview else "")
        + (
            f" --timing-filtration {config.timing_filtration}"
            if config.timing_filtration != "commit"
            else ""
        )
        + (
            f" --timing-weight {config.timing_weight:.10g}"
            if config.timing_weight != DEFAULT_TIMING_WEIGHT
            else ""
        )
    )
