"""Timing-aware variants of the footstep filter against the paper's fixed-timing one, paired \
trial by trial.

    python -m experiments.robust_timing --out runs/robust [--arm robust|safe|aware|...]
                                        [--cells light:0.2:0.99,...] [--trials 200]
                                        [--baseline runs/transfer] [--workers W] [--quick]

Why: the transfer study found that the steps timing adaptation shortens leave the fixed-T_SSP HLIP
model that the filter's DTCBF row assumes (and fit it again with their measured duration). The
timing-robust arm (``--arm robust``: ``TrialConfig(robust_timing=True)``,
`controllers.footstep_qp.FootstepFilter` with ``step_models``) imposes the row for every duration
the adaptation can pick for the next step (t_min to T_SSP, its 9 candidates). The safe-timing arm
(``--arm safe``: ``TrialConfig(safe_timing=True)``) keeps the paper's filter and makes the
adaptation itself safety-aware: when it re-times a step it chooses among the candidate durations
whose predicted pre-impact COM keeps ``h >= alpha h(x_k)`` (all, if none or all do).

For each cell (``variant:dmax:alpha``, the transfer study's set-up, seed 0) the trials run with the
arm into ``OUT/<variant>/dmax_<d>_alpha_<a>/<arm>/``, and with the fixed-timing filter into
``.../fixed/`` unless ``--baseline`` names a transfer-study folder whose cell already holds them
(its configuration is checked; the first ``--trials`` are used). Trial i gets the same seed under
both filters, so the same push draws: the comparison is paired. Per cell: unsafe and fall rates
(Clopper-Pearson), McNemar's exact test on the trials where the two disagree, the median of each
trial's least h, the share of re-timed steps and the residual on them. Writes ``<arm>_timing.csv``,
``<arm>_timing.png`` and ``<arm>_report.md``.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from experiments.timing_arms import ARMS
from experiments.transfer import cells_from_args
from experiments.transfer_study import Study, cell_dir
from testbed.runner.atomic import replacing, save_figure_atomic, write_text_atomic
from testbed.runner.cli import (
    ArgumentParser,
    UsageError,
    check_choice,
    check_out_dir,
    check_steps,
    check_trials,
    check_workers,
    cli_main,
    max_workers,
)
from testbed.runner.pool import run_trials
from testbed.runner.run_folder import metadata_path, read_metadata, read_trials
from testbed.sim import gl_backend
from testbed.stats.binomial import clopper_pearson
from testbed.study.retiming import residual_by_timing
from testbed.study.trial import trial_fn, warm_up

DEFAULT_CELLS = "light:0.2:0.99,light:0.3:0.99,nominal:0.3:0.99,heavy:0.2:0.99"
QUICK = dict(cells="nominal:0.3:0.99", trials=4, steps=10, audit_pushes=5)


_COLUMNS = (
    "variant",
    "dmax",
    "alpha",
    "trials",
    "unsafe_fixed",
    "unsafe_ARM",
    "falls_fixed",
    "falls_ARM",
    "unsafe_rate_fixed",
    "unsafe_low_fixed",
    "unsafe_high_fixed",
    "unsafe_rate_ARM",
    "unsafe_low_ARM",
    "unsafe_high_ARM",
    "fall_rate_fixed",
    "fall_rate_ARM",
    "unsafe_only_fixed",
    "unsafe_only_ARM",
    "unsafe_p",
    "unsafe_fixed_ARM_safe",
    "unsafe_fixed_ARM_fall",
    "fall_only_fixed",
    "fall_only_ARM",
    "fall_p",
    "min_h_median_fixed",
    "min_h_median_ARM",
    "retimed_share_fixed",
    "retimed_share_ARM",
    "residual_mean_retimed_fixed",
    "residual_mean_retimed_ARM",
    "slack_steps_ARM",
)


def columns(arm: str) -> tuple[str, ...]:
    return tuple(c.replace("ARM", arm) for c in _COLUMNS)


def run_cell(
    study: Study,
    out: Path,
    cell,
    workers,
    baseline: Path | None,
    progress: bool,
    arm: str = "robust",
) -> dict:
    """The fixed filter's and the arm's records of one cell (running what is not on disk)."""
    fixed_cfg = study.trial_config(*cell)
    records = {}
    for name, cfg in (
        ("fixed", fixed_cfg),
        (arm, dataclasses.replace(fixed_cfg, **ARMS[arm].changes)),
    ):
        path = cell_dir(out, *cell) / name / "trials.jsonl"
        if name == "fixed" and baseline is not None:
            path = cell_dir(baseline, *cell) / "trials.jsonl"
            try:
                stored = (
                    read_metadata(metadata_path(path))["config"].get("trial")
                    if path.exists()
                    else None
                )
            except ValueError as err:
                raise UsageError(f"--baseline {baseline}: {err}") from None
            if stored != fixed_cfg.to_dict():
                raise UsageError(
                    f"--baseline {baseline}: {path} does not hold this cell's trials "
                    f"(configuration {stored})"
                )
            done = read_trials(path)
            if sum(1 for i in range(study.trials) if i in done) < study.trials:
                raise UsageError(
                    f"--baseline {baseline}: {path} has fewer than {study.trials} trials"
                )
            records[name] = [done[i] for i in range(study.trials)]
            continue
        try:
            done = read_trials(path)
        except ValueError as err:
            raise UsageError(str(err)) from None
        on_disk = sum(1 for i in range(study.trials) if i in done and "error" not in done[i])
        if (
            on_disk >= study.trials
        ):  # nothing to run (the folder may hold more trials than asked for)
            records[name] = [done[i] for i in range(study.trials)]
            continue
        print(
            f"[robust_timing] {cell[0]}, dmax {cell[1]:g}, alpha {cell[2]:g}, {name} filter: "
            f"{on_disk}/{study.trials} on disk",
            file=sys.stderr,
            flush=True,
        )
        try:
            records[name] = run_trials(
                functools.partial(trial_fn, cfg.to_dict()),
                study.trials,
                study.seed,
                path,
                workers=workers,
                resume=True,
                progress=progress,
                config={"trial": cfg.to_dict()},
                retry_errors=True,
                warmup=functools.partial(warm_up, cfg.to_dict()),
            )
        except (
            ValueError
        ) as err:  # a folder in use, a changed setting, more trials on disk than asked for
            raise UsageError(str(err)) from None
    return records


def compare_cell(cell, records: dict, arm: str = "robust") -> dict:
    """One CSV row: the fixed filter's and the arm's outcomes, paired."""
    pairs = [
        (f, r)
        for f, r in zip(records["fixed"], records[arm])
        if "error" not in f and "error" not in r
    ]
    n = len(pairs)
    row = {"variant": cell[0], "dmax": cell[1], "alpha": cell[2], "trials": n}
    for outcome, key in (("unsafe", "unsafe"), ("fall", "fall")):
        a = np.array([f["outcome"] == outcome for f, _ in pairs])
        b = np.array([r["outcome"] == outcome for _, r in pairs])
        only_f, only_r = int((a & ~b).sum()), int((~a & b).sum())
        p = (
            binomtest(only_f, only_f + only_r, 0.5).pvalue if only_f + only_r else 1.0
        )  # McNemar, exact
        row.update({f"{key}_only_fixed": only_f, f"{key}_only_{arm}": only_r, f"{key}_p": float(p)})
        for name, x in (("fixed", a), (arm, b)):
            row[f"{'falls' if key == 'fall' else key}_{name}"] = int(x.sum())
            row[f"{key}_rate_{name}"] = float(x.mean()) if n else math.nan
            if key == "unsafe":
                lo, hi = clopper_pearson(int(x.sum()), max(n, 1))
                row[f"unsafe_low_{name}"], row[f"unsafe_high_{name}"] = float(lo), float(hi)
    was_unsafe = [
        r["outcome"] for f, r in pairs if f["outcome"] == "unsafe"
    ]  # what the arm made of them
    row[f"unsafe_fixed_{arm}_safe"] = was_unsafe.count("safe")
    row[f"unsafe_fixed_{arm}_fall"] = was_unsafe.count("fall")
    for name, i in (("fixed", 0), (arm, 1)):
        mine = [p[i] for p in pairs]
        row[f"min_h_median_{name}"] = (
            float(np.median([min(r["h"]) for r in mine])) if mine else math.nan
        )
        timing = residual_by_timing(mine)
        row[f"retimed_share_{name}"] = timing.share
        row[f"residual_mean_retimed_{name}"] = timing.retimed.mean
    row[f"slack_steps_{arm}"] = int(
        sum(np.sum(np.asarray(r["filter_slack"]) > 0) for _, r in pairs)
    )
    return row


def figure(out: Path, rows: list[dict], arm: str = "robust") -> Path:
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    x = np.arange(len(rows))
    labels = [f"{r['variant']}\n({r['dmax']:g}, {r['alpha']:g})" for r in rows]
    for k, (name, color) in enumerate((("fixed", "C0"), (arm, "C2"))):
        rate = np.array([r[f"unsafe_rate_{name}"] for r in rows])
        err = [
            rate - [r[f"unsafe_low_{name}"] for r in rows],
            [r[f"unsafe_high_{name}"] for r in rows] - rate,
        ]
        axes[0].bar(
            x + (k - 0.5) * 0.38,
            rate,
            0.38,
            yerr=err,
            capsize=3,
            color=color,
            label="fixed-timing filter" if name == "fixed" else ARMS[arm].label,
        )
        axes[1].bar(x + (k - 0.5) * 0.38, [r[f"fall_rate_{name}"] for r in rows], 0.38, color=color)
    axes[0].set_ylabel("unsafe by K (95% Clopper-Pearson)")
    axes[1].set_ylabel("fell by K")
    for ax, title in zip(axes, ("unsafe trials", "falls")):
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_title(f"{title}, paired trials (n = {rows[0]['trials']} per cell)", fontsize=10)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out / f"{arm}_timing.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def report(out: Path, rows: list[dict], arm: str = "robust") -> Path:
    lines = [
        f"# {ARMS[arm].label.capitalize()} vs the fixed-timing filter (paired trials)",
        "",
        "Same trials (seed 0, trial i gets the same seed: the same push draws) with the paper's "
        f"filter (one DTCBF row for the next step at T_SSP) and with {ARMS[arm].text}. McNemar's "
        "exact test on the trials where the two disagree.",
        "",
    ]
    for r in rows:
        lines.append(
            f"- **{r['variant']}, dmax {r['dmax']:g}, alpha {r['alpha']:g}** ({r['trials']} "
            f"trials): unsafe {r['unsafe_fixed']} -> {r[f'unsafe_{arm}']} (only with the fixed "
            f"filter {r['unsafe_only_fixed']}, only with the {arm} arm {r[f'unsafe_only_{arm}']}, "
            f"p = {r['unsafe_p']:.2g}; the fixed filter's unsafe trials are safe in "
            f"{r[f'unsafe_fixed_{arm}_safe']} and fall in {r[f'unsafe_fixed_{arm}_fall']} with "
            f"the {arm} arm); falls {r['falls_fixed']} -> {r[f'falls_{arm}']} (p = "
            f"{r['fall_p']:.2g}); median least h {r['min_h_median_fixed']:.3f} -> "
            f"{r[f'min_h_median_{arm}']:.3f} m; re-timed steps {r['retimed_share_fixed']:.1%} -> "
            f"{r[f'retimed_share_{arm}']:.1%}, their residual mean "
            f"{r['residual_mean_retimed_fixed'] * 1e3:+.1f} -> "
            f"{r[f'residual_mean_retimed_{arm}'] * 1e3:+.1f} mm; steps with slack ({arm}) "
            f"{r[f'slack_steps_{arm}']}."
        )
    lines += ["", f"Figure: `{arm}_timing.png`; numbers: `{arm}_timing.csv`.", ""]
    path = out / f"{arm}_report.md"
    write_text_atomic(path, "\n".join(lines))
    return path


def parse_args(argv):
    p = ArgumentParser(
        prog="python -m experiments.robust_timing", description=__doc__.split("\n")[0]
    )
    p.add_argument("--out", default="runs/robust", help="output folder (default runs/robust)")
    p.add_argument(
        "--arm",
        default="robust",
        help="the arm beside the fixed-timing filter (default robust): "
        + ", ".join(ARMS)
        + " (what each is: experiments/timing_arms.py)",
    )
    p.add_argument(
        "--cells", default=DEFAULT_CELLS, help=f"variant:dmax:alpha items (default {DEFAULT_CELLS})"
    )
    p.add_argument("--trials", default="200", help="paired trials per cell (default 200)")
    p.add_argument("--steps", default=None, help="horizon K, steps (default 75)")
    p.add_argument(
        "--baseline", default=None, help="a transfer-study folder holding the fixed-filter trials"
    )
    p.add_argument("--workers", default=None, help="worker processes (default: all cores)")
    p.add_argument(
        "--quick", action="store_true", help="CI setting: one cell, 4 trials of 10 steps"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.quick:
        args.cells, args.trials, args.steps = QUICK["cells"], QUICK["trials"], QUICK["steps"]
    study = Study(
        trials=check_trials(args.trials),
        audit_pushes=QUICK["audit_pushes"] if args.quick else Study.audit_pushes,
    )
    if args.steps is not None:
        study = dataclasses.replace(study, steps=check_steps(args.steps))
    cells = cells_from_args(args.cells)
    workers = check_workers(args.workers, max_workers())
    arm = check_choice("arm", args.arm, ARMS)
    out = check_out_dir(args.out)
    baseline = Path(args.baseline) if args.baseline else None
    gl_backend.configure_gl(probe=False)  # before anything imports mujoco (no rendering here)
    rows = [
        compare_cell(c, run_cell(study, out, c, workers, baseline, not args.quiet, arm), arm)
        for c in cells
    ]
    with replacing(out / f"{arm}_timing.csv") as _tmp, open(_tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns(arm))
        writer.writeheader()
        writer.writerows(rows)
    figure(out, rows, arm)
    print(report(out, rows, arm).read_text())
    return 0


if __name__ == "__main__":
    cli_main(main)
