"""Validation run: the Freedman bound against full-body failure rates in the paper's obstacle
scenario.

    python -m testbed.run --dmax 0.1 [--alpha 0.999 | --risk EPS] [--trials 20] [--steps 75]
                          [--seed 0] [--workers N] [--out runs/NAME] [--resume] [--no-video]
                          [--video-failures] [--model nominal] [--ankle]
                          [--swing-replan [--swing-reach A]]
                          [--backend local|ray [--address ADDR]]

Each trial walks the full-body biped from its initial COM toward the disk (testbed.study.trial)
under one random push per step; trials run in parallel (spawn workers, one SeedSequence child per
trial, identical results for any number of workers) and each finished trial is appended to
``OUT/trials.jsonl`` at once (``--resume`` continues an interrupted run, or extends it to more
``--trials``). Then (testbed.study.compare) the run estimates bias, delta and sigma from the step
residuals with one-sided confidence bounds, evaluates Thm. 3's Freedman bound with them and with the
push distribution's analytic values, runs the reduced-order HLIP under the very same pushes, audits
the assumptions on re-simulated saved states, and writes ``results.json``, ``curves.npz``,
``summary.png``, ``paths.png`` and ``video.mp4`` (trial 0).

``--backend ray`` runs the same trials (same seeds, same ``trials.jsonl``, identical records) as Ray
tasks: on a local Ray instance with ``--workers`` CPUs, or on an existing cluster with ``--address``
(``auto`` on a node where ``ray start`` ran). It needs the ``ray`` extra; a run can be resumed on
either backend.

Exit codes: 0 ok; 1 no trial finished (every one raised: one line with the first error); 2 bad usage
(one line on stderr), or the numbers are written but the video failed (a warning); 75 stopped by the
environment: a full disk, a killed worker process, a lost Ray node (one line; finished trials are
saved, fix the cause and rerun with --resume); 130 interrupted (finished trials are saved: rerun
with --resume).

The folder: one run at a time (a second run into a folder in use is refused; a killed run's lock
does not block its resume); every output file is written atomically (testbed.runner.atomic), so a
crash or a full disk leaves each file either as it was or complete. ``--resume`` retries the trials
stored as errors (a trial is a pure function of its seed: a trial that failed for a reason outside
it, e.g. a broken GL library, reruns; one that raised by itself raises again). ``--resume`` refuses
a folder without a run, and fewer ``--trials`` than the stored run (a resume never drops trials).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import sys
import time
from pathlib import Path

from testbed.runner.atomic import is_storage_error, replacing
from testbed.runner.cli import (
    RunStopped,
    UsageError,
    cli_main,
)
from testbed.runner.pool import run_trials
from testbed.runner.run_folder import read_trials
from testbed.sim import gl_backend
from testbed.sim.pushes import analytic_delta_sigma
from testbed.stats import bounds
from testbed.stats.sequential import beta_binomial_cs, sequential_verdict
from testbed.study.compare import aggregate, reduced_scenario
from testbed.study.results_files import write_curves, write_results
from testbed.study.run_options import (
    RECORD_FIELDS,
    check_options,
    parse_args,
    resume_command,
)
from testbed.study.table import fmt, table
from testbed.study.trial import TrialConfig, trial_fn, warm_up
from testbed.video import render_trial


def alpha_for_risk(eps: float, dmax: float, steps: int) -> float:
    """Least conservative alpha whose Thm. 3 bound with the analytic delta, sigma (c = 0) is <=
    eps."""
    scen = reduced_scenario(steps)
    h0 = float(scen.obstacle.signed_distance(scen.initial_state()[:2]))
    an = analytic_delta_sigma(dmax, scen.hlip.lam, scen.hlip.t_ssp)
    try:
        return bounds.least_conservative_alpha(h0, steps, an.delta, an.sigma, eps)
    except ValueError as err:
        raise UsageError(
            f"--risk {eps:g} cannot be met at dmax {dmax:g}, K {steps}: {err}"
        ) from None


def main(argv=None) -> int:
    args = parse_args(argv)
    s = check_options(args)
    want_video = not args.no_video
    gl_backend.configure_gl(probe=want_video)  # before anything imports mujoco
    alpha = (
        alpha_for_risk(s["risk"], s["dmax"], s["steps"]) if s["risk"] is not None else s["alpha"]
    )

    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    from testbed.study import plots  # noqa: PLC0415

    fields = {f.name for f in dataclasses.fields(TrialConfig)} - {"alpha"}  # alpha: maybe from risk
    config = TrialConfig(**{k: v for k, v in s.items() if k in fields}, alpha=alpha)
    out = s["out"]
    workers = s["workers"] or os.cpu_count() or 1
    where = (
        f"{workers} workers"
        if s["backend"] == "local"
        else (f"Ray cluster {s['address']}" if s["address"] else f"local Ray, {workers} CPUs")
    )
    from_risk = f" (from --risk {s['risk']:g})" if s["risk"] is not None else ""
    banner = (
        f"[run] {out}: {s['trials']} trials x {config.steps} steps, dmax {config.dmax:g} m/s, "
        f"alpha {alpha:.6g}{from_risk}, {config.model} legs"
        f"{'' if config.hold_cop else ', ankle strategy'}"
        f"{', swing re-planned' if config.swing_replan else ''}"
        f"{f', swing reach {config.swing_reach:g} m/s^2' if config.swing_reach else ''}, {where}"
    )
    t0 = time.perf_counter()
    run = functools.partial(
        run_trials,
        functools.partial(trial_fn, config.to_dict()),
        seed=s["seed"],
        out_path=out / "trials.jsonl",
        workers=s["workers"] if s["address"] else workers,
        progress=not args.quiet,
        config={"trial": config.to_dict()},
        backend=s["backend"],
        address=s["address"],
        warmup=functools.partial(warm_up, config.to_dict()),
        required=RECORD_FIELDS,
        lock=s["lock"],
    )
    if (
        args.overwrite
    ):  # the old run's derived files go with its trials: nothing stale beside the new run
        for name in (
            "results.json",
            "curves.npz",
            "summary.png",
            "paths.png",
            "video.mp4",
            "video_unsafe.mp4",
        ):
            (out / name).unlink(missing_ok=True)
    n, resume, history = s["trials"], args.resume, []
    if (
        s["auto"] and args.resume
    ):  # continue an auto run from the trials it has (a resume never drops one)
        n = min(max(n, len(read_trials(out / "trials.jsonl"))), s["max_trials"])
    while True:
        try:
            first = not history
            records = run(
                n_trials=n,
                resume=resume,
                overwrite=args.overwrite and first,
                retry_errors=resume and first,
                on_start=(lambda: print(banner, file=sys.stderr)) if first else None,
            )
        except (
            ValueError
        ) as err:  # resume mismatch, an existing run, a folder in use, a damaged file
            raise UsageError(str(err)) from None
        resume = True
        errors = [r for r in records if "error" in r]
        if len(errors) == len(records):
            print(
                f"error: no finished trials: all {len(records)} raised (first: trial "
                f"{errors[0]['trial']}: {' '.join(errors[0]['error'].split())[:300]}); fix the "
                "cause, then rerun with --resume (trials stored as errors are retried)",
                file=sys.stderr,
            )
            return 1
        if errors:
            print(
                f"warning: {len(errors)} trials raised; first: trial {errors[0]['trial']}: "
                f"{errors[0]['error']}",
                file=sys.stderr,
            )
        t1 = time.perf_counter()
        agg = aggregate(records, config, s["seed"])
        if not s["auto"]:
            break
        step = sequential_step(agg["results"], s["decide"])
        history.append(step)
        print(
            f"[run] --trials auto: {step['trials']} trials, {s['decide']} bound "
            f"{fmt(step['bound'])}, confidence sequence [{fmt(step['cs'][0])}, "
            f"{fmt(step['cs'][1])}]: {step['verdict']}",
            file=sys.stderr,
        )
        if step["verdict"] in ("violated", "holds") or n >= s["max_trials"]:
            break
        n = min(2 * n, s["max_trials"])
    t_trials = t1 - t0
    res, curves = agg["results"], agg["curves"]
    if s["auto"]:
        res["sequential"] = {
            "decide": s["decide"],
            "max_trials": s["max_trials"],
            "history": history,
            "verdict": history[-1]["verdict"],
            "method": "Robbins beta-binomial mixture confidence sequence "
            "(testbed.stats.sequential)",
        }
    if s["risk"] is not None:
        res["risk"] = s["risk"]
    res["workers"] = workers
    res["backend"] = s["backend"]
    if s["address"]:
        res["address"] = s["address"]
    res["seconds_trials"] = t_trials
    res["seconds_aggregate"] = time.perf_counter() - t1
    res["more_trials"] = resume_command(config, s["seed"], out, 4 * res["trials"])
    with _saving(out / "curves.npz"):
        write_curves(out, curves)
    _write_results(out, res)  # the numbers on disk before the figures and videos, which may fail
    ok = [r for r in records if "error" not in r]
    with _saving(out / "summary.png"), replacing(out / "summary.png") as tmp:
        plots.summary_figure(res, curves, ok, tmp)
    with _saving(out / "paths.png"), replacing(out / "paths.png") as tmp:
        plots.paths_figure(res, curves, ok, tmp)

    code = 0
    if want_video:
        code = _videos(out, ok, args.video_failures, res)
    res["seconds_total"] = time.perf_counter() - t0
    _write_results(out, res)
    print(table(res))
    print(
        f"  trials {t_trials:.0f} s ({where}), total {res['seconds_total']:.0f} s; files in {out}"
    )
    print(f"  more trials (resumes this run): {res['more_trials']}")
    print(f"  watch trial N: python -m testbed.video {out} --trial N")
    return code


def sequential_step(res: dict, decide: str) -> dict:
    """The anytime-valid verdict of the ``decide`` bound at the run's current trials."""
    bound = res[f"bound_{decide}"]
    low, high = beta_binomial_cs(res["unsafe"], res["trials"], res["level"])
    verdict = (
        sequential_verdict(bound, res["unsafe"], res["trials"], res["level"])
        if math.isfinite(bound)
        else "undecided"
    )
    return {
        "trials": res["trials"],
        "unsafe": res["unsafe"],
        "bound": bound,
        "cs": [float(low), float(high)],
        "verdict": verdict,
    }


@contextlib.contextmanager
def _saving(path: Path):
    """Write ``path`` atomically (testbed.runner.atomic); a full disk is one line (RunStopped) with
    the resume hint."""
    try:
        yield
    except OSError as exc:
        if not is_storage_error(exc):
            raise
        raise RunStopped(
            f"cannot write {path}: {exc.strerror}; every finished trial is saved in "
            f"'{path.parent}' and {path.name} is as before: free space there and rerun with "
            "--resume"
        ) from None


def _write_results(out: Path, res: dict) -> None:
    """``results.json``, atomically."""
    with _saving(out / "results.json"):
        write_results(out, res)


def _videos(out: Path, records, failures: bool, res: dict) -> int:
    todo = [(0, out / "video.mp4")]
    if failures:
        unsafe = [r["trial"] for r in records if r["outcome"] == "unsafe"]
        if unsafe:
            todo.append((unsafe[0], out / "video_unsafe.mp4"))
        else:
            print("[run] no unsafe trial to render", file=sys.stderr)
    res["videos"] = []
    for trial, path in todo:
        t = time.perf_counter()
        try:
            info = render_trial(out, trial, path)
        except (gl_backend.RenderError, OSError) as err:
            if isinstance(err, OSError) and not is_storage_error(err):
                raise
            why = (
                " ".join(str(err).split())
                if isinstance(err, gl_backend.RenderError)
                else f"cannot write {err.filename}: {err.strerror}"
            )
            print(f"warning: no video ({why}); the numbers are written", file=sys.stderr)
            res["video_error"] = why
            return 2
        info["seconds"] = time.perf_counter() - t
        res["videos"].append(info)
        if info["matches_record"] is False:
            print(f"warning: video of trial {trial} differs from the record", file=sys.stderr)
    return 0


if __name__ == "__main__":
    cli_main(main)
