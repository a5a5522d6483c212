"""The options of ``python -m testbed.run``: parsed, checked before any file is touched, normalized.

``parse_args`` (argparse with one-line errors) and ``check_options`` (every value in its range, the
run folder claimed) give testbed.run its settings; ``check_backend`` is shared with
experiments.transfer.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
from pathlib import Path

from testbed.runner.cli import (
    MAX_TRIALS,
    ArgumentParser,
    UsageError,
    check_alpha,
    check_choice,
    check_dmax,
    check_integer,
    check_out_dir,
    check_risk,
    check_seed,
    check_steps,
    check_trials,
    check_workers,
    max_workers,
)
from testbed.runner.pool import BACKENDS
from testbed.runner.ray_backend import INSTALL_HINT
from testbed.runner.run_folder import check_resumable, claim
from testbed.study.resume_hint import (  # resume_command: the CLI's, re-exported
    DEFAULT_TIMING_WEIGHT,
    resume_command,  # noqa: F401
)
from testbed.study.scenario import SCENARIO
from testbed.study.timing_options import (
    MAX_SWING_REACH,
    MAX_TIMING_PHASE,
    check_timing_options,
)
from testbed.study.trial_audit import AUDIT_PUSHES, AUDIT_STATES  # (no mujoco import)

DESCRIPTION = (
    "Validation run: the Freedman bound against full-body failure rates in the paper's obstacle "
    "scenario."
)
# fits the 5-minute budget on 2 cores at the walker's current speed (~2x real time)
DEFAULT_TRIALS = 20
DEFAULT_ALPHA = 0.999  # the paper's least conservative Figure 1 rate
AUTO_START, AUTO_MAX = 20, 2000  # --trials auto: first batch and default budget
# models.MODEL_VARIANTS (not imported here: it imports mujoco)
MODELS = ("light", "nominal", "heavy")
# per trial; each audited push re-simulates one step
MAX_AUDIT_STATES, MAX_AUDIT_PUSHES = 1000, 10_000
# Fields of a finished trial record that testbed.study.compare.aggregate reads: a stored record
# without one of them (a file edited by hand or by another program) is refused with its file and
# line.
RECORD_FIELDS = (
    "outcome",
    "walk_outcome",
    "first_unsafe",
    "steps_completed",
    "h0",
    "h",
    "residual",
    "filter_gap",
    "filter_active",
    "filter_slack",
    "push_image",
    "h_hat",
    "wall_seconds",
)


def parse_args(argv):
    p = ArgumentParser(
        prog="python -m testbed.run",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example: python -m testbed.run --dmax 0.1 --trials 200 --out runs/big",
    )
    p.add_argument(
        "--dmax",
        default=0.1,
        help="push size: each step's push changes the COM velocity by a vector uniform in the disk "
        "of this radius, m/s (> 0; default 0.1)",
    )
    p.add_argument(
        "--alpha",
        default=None,
        help="DTCBF rate alpha in (0, 1] of the footstep filter (dimensionless; default "
        f"{DEFAULT_ALPHA})",
    )
    p.add_argument(
        "--risk",
        default=None,
        metavar="EPS",
        help="instead of --alpha: use the least conservative alpha whose Freedman bound at K, with "
        "the push distribution's analytic delta and sigma, is <= EPS (a probability in (0, 1))",
    )
    p.add_argument(
        "--trials",
        default=DEFAULT_TRIALS,
        help=f"number of full-body trials (default {DEFAULT_TRIALS}), or 'auto': add trials in "
        f"doubling batches from {AUTO_START} until the --decide bound's verdict is decided by "
        "an anytime-valid confidence sequence (testbed.stats.sequential), or --max-trials is spent",
    )
    p.add_argument(
        "--max-trials",
        default=None,
        help=f"with --trials auto: the budget of trials (default {AUTO_MAX})",
    )
    p.add_argument(
        "--decide",
        default="certified",
        help="with --trials auto: the bound whose verdict ends the run: certified (default), "
        "analytic or plugin",
    )
    p.add_argument(
        "--steps", default=None, help="horizon K, steps of 0.33 s (default 75 = 25 s, the paper's)"
    )
    p.add_argument("--seed", default=0, help="integer seed of the run (default 0)")
    p.add_argument(
        "--workers",
        default=None,
        help="worker processes (default: all cores); results do not depend on it",
    )
    p.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out: skip finished trials (same seed and settings required; a "
        "larger --trials extends the run; trials stored as errors are retried)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start afresh in --out even if it holds a run (deletes its trials)",
    )
    p.add_argument("--no-video", action="store_true", help="do not render video.mp4")
    p.add_argument(
        "--video-failures",
        action="store_true",
        help="also render the first unsafe trial (video_unsafe.mp4)",
    )
    p.add_argument(
        "--model", default="nominal", help="leg-mass variant: light (x0.5), nominal, heavy (x2)"
    )
    p.add_argument(
        "--ankle",
        action="store_true",
        help="release the centre of pressure over the sole (ankle strategy; the transfer "
        "study's ankle variant); default: held at the sole centre (point foot)",
    )
    p.add_argument(
        "--swing-replan",
        action="store_true",
        help="re-plan the swing foot's horizontal path from its reference's current state at each "
        "new target or step time (controllers/swing.py); default: the whole path moves to the "
        "new target at once",
    )
    p.add_argument(
        "--swing-reach",
        default=0.0,
        help="with --timing-aware and --swing-replan: the largest acceleration, m/s^2 per "
        "heading-frame axis, that a footstep decision made during the swing may add to the swing "
        "foot's reference (controllers/timing/reach.py; 0, default: no limit; else in "
        f"(0, {MAX_SWING_REACH:g}])",
    )
    p.add_argument(
        "--timing-lag",
        default="off",
        help="with --timing-aware (not --swing-replan): the placement model, from the swing foot's "
        "measured tracking state and its PD's lag (controllers/timing/placement.py): off "
        "(default), predict (h_hat takes where the foot is predicted to land), touchdown (also "
        "when it lands, controllers/timing/touchdown.py) or filter (also each decision's DTCBF "
        "row is imposed on that landing)",
    )
    p.add_argument(
        "--timing-state",
        default="com",
        help="with --timing-aware: the velocity of the state every decision and sample takes: com "
        "(the COM's, default), alip (the whole body's angular momentum about the stance sole "
        "centre over m z0, controllers/timing/alip.py; the HLIP law and the rescue timing take "
        "it too), alip_model (the step model's only; the law and the timing keep the COM's) or "
        "centroidal (the step model's only: the COM's plus the angular momentum about the COM "
        "over m z0)",
    )
    p.add_argument(
        "--audit-states",
        default=AUDIT_STATES,
        help="saved states per trial re-simulated under fresh pushes for the assumption audit "
        f"(default {AUDIT_STATES}; 0: no audit)",
    )
    p.add_argument(
        "--audit-pushes",
        default=AUDIT_PUSHES,
        help=f"fresh pushes per audited state (>= 5; default {AUDIT_PUSHES})",
    )
    p.add_argument(
        "--robust-timing",
        action="store_true",
        help="DTCBF filter robust to step re-timing: its row holds for every duration timing "
        "adaptation may give the next step (experiments.robust_timing: fewer unsafe, more falls)",
    )
    p.add_argument(
        "--safe-timing",
        action="store_true",
        help="safety-aware timing adaptation: a re-timed step chooses among the durations whose "
        "predicted pre-impact COM keeps h >= alpha h(x_k) (experiments.robust_timing --arm safe)",
    )
    p.add_argument(
        "--timing-aware",
        action="store_true",
        help="experimental (issue 17; its study: docs/timing-aware-pilots.md): "
        "timing-aware DTCBF (docs/timing-aware.md), footstep and step time decided together once "
        "per step at the sampling instant; h, h_hat, residuals and unsafe at those instants",
    )
    p.add_argument(
        "--timing-phase",
        default=0.0,
        help="with --timing-aware: the sampling instant, s into single support (0, default: when "
        f"this step's push has ended; > 0 up to {MAX_TIMING_PHASE:g}: that fixed time)",
    )
    p.add_argument(
        "--timing-predicted",
        action="store_true",
        help="with --timing-aware: h sampled at the LIP's predicted nominal end of single support "
        "(push-ended commit), the decision re-made every re-plan tick (docs/timing-aware.md)",
    )
    p.add_argument(
        "--timing-cap",
        default=0.0,
        help="with --timing-predicted: the latest commit, s into single support (0, default: none; "
        f"else up to {MAX_TIMING_PHASE:g}); a commit with the push pending or acting is final",
    )
    p.add_argument(
        "--timing-swing",
        default="tmax",
        help="with --timing-predicted: the swing clock before the commit, tmax (default: the "
        "longest step) or rescue (the nominal remaining time of today's rescue timing)",
    )
    p.add_argument(
        "--timing-redecide",
        default="commit",
        help="with --timing-predicted: after the commit, re-decide over the commit's touchdown "
        "times until the earliest (commit, default), or until the footstep freezes, also after a "
        "commit whose push was pending, against the commit's row plus the push's innovation "
        "(through), or against the row at each tick's predicted end, at ticks with no push acting "
        "(moving), or as through from the model's state (the commit's, carried by the LIP under "
        "the pushes seen) instead of the measured one (innovation), or as through against the "
        "commit's row unshifted, so that the footstep compensates a push seen after the commit "
        "(compensate)",
    )
    p.add_argument(
        "--timing-weight",
        type=float,
        default=DEFAULT_TIMING_WEIGHT,
        help="with --timing-aware: the filter's price of the step time, m^2 per unit "
        f"(lam (r - r_nom))^2 (default {DEFAULT_TIMING_WEIGHT:g}; large: the time changes only "
        "where no footstep meets the row)",
    )
    p.add_argument(
        "--timing-filtration",
        default="commit",
        help="with --timing-aware: the information F_k the certificate conditions on: commit "
        "(default: the commit's; h_hat is the commit's decision's) or final (the step's last "
        "decision; h_hat is that decision's and the audit re-simulates from it) or touchdown "
        "(the impact ending the step; h_hat from the measured state there and the placed "
        "footstep)",
    )
    p.add_argument(
        "--timing-preview",
        action="store_true",
        help="with --timing-predicted: before the commit, steer the swing to the decision a commit "
        "at that tick would make",
    )
    p.add_argument(
        "--backend",
        default="local",
        help="where trials run: local (process pool, default) or ray (Ray tasks; pip install -e "
        "'.[ray]'); results do not depend on it",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --backend ray: address of an existing Ray cluster (auto, HOST:6379, "
        "ray://HOST:10001); default: start a local Ray instance for the run",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def check_options(args):
    """Validate everything before any file is touched; returns the normalized settings."""
    dmax = check_dmax(args.dmax)
    if args.alpha is not None and args.risk is not None:
        raise UsageError("give --alpha or --risk, not both")
    alpha = check_alpha(args.alpha) if args.alpha is not None else DEFAULT_ALPHA
    risk = check_risk(args.risk) if args.risk is not None else None
    auto = str(args.trials).strip().lower() == "auto"
    trials = AUTO_START if auto else check_trials(args.trials)
    if args.max_trials is not None and not auto:
        raise UsageError("--max-trials goes with --trials auto")
    max_trials = (
        check_integer("max-trials", args.max_trials, 1, MAX_TRIALS)
        if args.max_trials is not None
        else AUTO_MAX
    )
    trials = min(trials, max_trials)
    decide = check_choice("decide", args.decide, ("certified", "analytic", "plugin"))
    steps = check_steps(args.steps) if args.steps is not None else SCENARIO.steps
    seed = check_seed(args.seed)
    model = check_choice("model", args.model, MODELS)
    audit_states = check_integer("audit-states", args.audit_states, 0, MAX_AUDIT_STATES)
    audit_pushes = check_integer("audit-pushes", args.audit_pushes, 5, MAX_AUDIT_PUSHES)
    timing = check_timing_options(args)
    backend = check_backend(args.backend, args.address)
    workers = check_workers(args.workers, None if backend == "ray" else max_workers())
    if args.resume and args.out is None:
        raise UsageError("--resume needs --out (the folder of the run to continue)")
    if args.resume and args.overwrite:
        raise UsageError("give --resume (continue the run) or --overwrite (start afresh), not both")
    out = (
        Path(args.out)
        if args.out is not None
        else Path("runs") / datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    )
    if args.resume:
        check_resumable(out)
    out = check_out_dir(out)
    lock = claim(
        out
    )  # held until main returns: the folder is this run's until its results are written
    return dict(
        lock=lock,
        auto=auto,
        max_trials=max_trials,
        decide=decide,
        dmax=dmax,
        alpha=alpha,
        risk=risk,
        trials=trials,
        steps=steps,
        seed=seed,
        workers=workers,
        model=model,
        hold_cop=not args.ankle,
        swing_replan=args.swing_replan,
        audit_states=audit_states,
        audit_pushes=audit_pushes,
        out=out,
        backend=backend,
        address=args.address,
        robust_timing=args.robust_timing,
        safe_timing=args.safe_timing,
        **timing,
    )


def check_backend(backend: str, address: str | None) -> str:
    """``--backend`` is a known one, ``--address`` goes with ray, and Ray is importable when asked
    for."""
    backend = check_choice("backend", backend, BACKENDS)
    if address is not None and backend != "ray":
        raise UsageError("--address is for --backend ray")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise UsageError(f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}")
    return backend
