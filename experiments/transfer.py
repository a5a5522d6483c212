"""Transfer study: where Thm. 3's Freedman bound holds on the full-body biped, over push size, \
rate and robot.

    python -m experiments.transfer [--quick] [--out runs/transfer] [--trials 500] [--steps 75]
                                   [--variants nominal,ankle,light,heavy] [--dmax 0.05,0.1,0.2,0.3]
                                   [--alpha 0.9,0.95,0.99,0.999] [--workers N] [--backend local|ray]
                                   [--address ADDR] [--aggregate-only]
                                   [--cells nominal:0.2:0.999,...]   # extend chosen cells only

Stages (each reads what the previous one wrote, so every stage can be rerun alone):

1. Simulate: every cell (variant x dmax x alpha) is a run of the validation machinery
   (testbed.study.trial through testbed.runner.pool) in its own folder
   ``OUT/<variant>/dmax_<d>_alpha_<a>/trials.jsonl``, resumed on rerun (a preempted sweep loses at
   most the trials in flight; a larger ``--trials`` extends it, and ``--cells`` limits the
   simulation to the named cells while stages 2-3 still cover the grid). All cells use the same
   seed: trial i meets the same push stream in every cell (common random numbers). Each run's wall
   time is appended to the cell's ``timing.jsonl`` (the measured per-trial cost of the projection).
2. Aggregate (testbed.study.compare.aggregate per cell, on whatever trials are on disk):
   ``results.json`` and ``curves.npz`` per cell, one row per cell in ``OUT/transfer.csv``.
3. Figures and report from the CSV and curves: ``heatmap.png`` (bound - empirical failure per
   variant, violated cells marked), ``failure_vs_k.png`` (a few cells), ``delta_sigma.png``
   (estimated vs analytic), ``report.md`` (findings in sentences with the numbers, the per-cell
   table, trial counts, wall times).

Variants: ``light`` / ``nominal`` / ``heavy`` leg mass (models.MODEL_VARIANTS, centre of pressure
held at the sole centre), and ``ankle``: nominal legs with the centre of pressure released (ankle
strategy, ``WalkConfig(hold_cop=False)``). Falls are their own outcome, reported apart from safety
failures.

Modules: the grid (variants, cells, folders) is experiments.transfer_study; stage 2 (aggregation)
is experiments.transfer_aggregate; stage 3 (figures, report) is experiments.transfer_report. This
module runs stage 1 and the CLI.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import os
import sys
import time
from pathlib import Path

from experiments.transfer_aggregate import aggregate_all, read_csv
from experiments.transfer_figures import figures
from experiments.transfer_report import report
from experiments.transfer_study import (
    QUICK,
    STEPS,
    TRIALS,
    VARIANTS,
    Study,
    cell_dir,
)
from testbed.runner.atomic import append_line, write_text_atomic
from testbed.runner.cli import (
    ArgumentParser,
    UsageError,
    check_alpha,
    check_choice,
    check_dmax,
    check_integer,
    check_out_dir,
    check_seed,
    check_steps,
    check_trials,
    check_workers,
    max_workers,
)
from testbed.runner.pool import run_trials
from testbed.runner.ray_backend import session
from testbed.runner.run_folder import read_trials
from testbed.sim import gl_backend
from testbed.study.compare import REDUCED_TRIALS
from testbed.study.run_options import MAX_AUDIT_PUSHES, RECORD_FIELDS, check_backend
from testbed.study.trial import trial_fn, warm_up

# --------------------------------------------------------------------------------------------------
# Stage 1: simulate.


def simulate(
    study: Study,
    out: Path,
    workers: int | None,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    cells: list[tuple[str, float, float]] | None = None,
) -> None:
    """Run (or resume, or extend) the trials of ``cells`` (None: every cell of the study)."""
    context = contextlib.nullcontext()
    if backend == "ray":  # one Ray instance for all cells
        context = session(address, workers)
    with context:
        cells = study.cells() if cells is None else cells
        for n, (variant, dmax, alpha) in enumerate(cells, start=1):
            cfg = study.trial_config(variant, dmax, alpha)
            folder = cell_dir(out, variant, dmax, alpha)

            try:
                stored = read_trials(folder / "trials.jsonl", required=RECORD_FIELDS)
            except ValueError as err:
                raise UsageError(str(err)) from None
            before = len([i for i, r in stored.items() if i < study.trials and "error" not in r])
            print(
                f"[transfer] cell {n}/{len(cells)}: {variant}, dmax {dmax:g}, alpha {alpha:g}: "
                f"{before}/{study.trials} on disk",
                file=sys.stderr,
                flush=True,
            )
            if before >= study.trials:
                continue
            t0 = time.perf_counter()
            try:
                run_trials(
                    functools.partial(trial_fn, cfg.to_dict()),
                    max(study.trials, max(stored, default=-1) + 1),
                    study.seed,
                    folder / "trials.jsonl",
                    workers=workers,
                    resume=True,
                    progress=progress,
                    config={"trial": cfg.to_dict()},
                    backend=backend,
                    address=address,
                    warmup=functools.partial(warm_up, cfg.to_dict()),
                    retry_errors=True,
                    required=RECORD_FIELDS,
                )
            except (
                ValueError
            ) as err:  # a cell in use by another run, a damaged file, a changed setting
                raise UsageError(str(err)) from None
            used = workers or os.cpu_count() or 1
            with open(folder / "timing.jsonl", "ab") as f:
                append_line(
                    f,
                    (
                        json.dumps(
                            {
                                "trials_run": study.trials - before,
                                "seconds": time.perf_counter() - t0,
                                "workers": used,
                                "backend": backend,
                                "steps": study.steps,
                                "cluster": address is not None,
                            }
                        )
                        + "\n"
                    ).encode(),
                )


# --------------------------------------------------------------------------------------------------
# CLI.

MAX_REDUCED_TRIALS = (
    10_000_000  # fresh-push reduced-order trials per cell (vectorized: ~1 s per million)
)


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UsageError(
            f"--{name} must be a comma-separated list of numbers, got {text!r}"
        ) from None


def parse_args(argv):
    p = ArgumentParser(
        prog="python -m experiments.transfer",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default="runs/transfer", help="output folder (default runs/transfer)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="CI setting: nominal and ankle x dmax 0.1, 0.3 x alpha 0.9, 0.999 x 3 trials x 10 "
        "steps",
    )
    p.add_argument(
        "--variants",
        default=None,
        help=f"comma-separated, from {', '.join(VARIANTS)} (default all)",
    )
    p.add_argument(
        "--dmax", default=None, help="comma-separated push sizes, m/s (default 0.05,0.1,0.2,0.3)"
    )
    p.add_argument(
        "--alpha", default=None, help="comma-separated DTCBF rates (default 0.9,0.95,0.99,0.999)"
    )
    p.add_argument(
        "--cells",
        default=None,
        help="simulate only these cells, e.g. nominal:0.2:0.999,heavy:0.1:0.99 "
        "(variant:dmax:alpha); the report still covers the grid of --variants/--dmax/--alpha",
    )
    p.add_argument(
        "--trials", default=None, help=f"trials per cell (default {TRIALS}; a larger value extends)"
    )
    p.add_argument("--steps", default=None, help=f"horizon K, steps of 0.33 s (default {STEPS})")
    p.add_argument("--seed", default=0, help="seed of every cell (default 0)")
    p.add_argument(
        "--workers", default=None, help="worker processes / Ray CPUs (default: all cores)"
    )
    p.add_argument("--backend", default="local", help="local (default) or ray")
    p.add_argument(
        "--address", default=None, help="with --backend ray: an existing cluster (e.g. auto)"
    )
    p.add_argument(
        "--audit-pushes",
        default=None,
        help=f"fresh pushes per audited state (default {Study.audit_pushes})",
    )
    p.add_argument(
        "--reduced-trials",
        default=None,
        help=f"fresh-push reduced-order trials per cell (default {REDUCED_TRIALS})",
    )
    p.add_argument(
        "--aggregate-only",
        action="store_true",
        help="no simulation: aggregate the trials on disk, redraw the figures and the report",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def study_from_args(args) -> Study:
    base = Study(**{k: v for k, v in QUICK.items()}) if args.quick else Study()
    kw = {}
    if args.variants is not None:
        kw["variants"] = tuple(
            check_choice("variant", v.strip(), VARIANTS) for v in args.variants.split(",")
        )
    if args.dmax is not None:
        kw["dmax"] = tuple(check_dmax(d) for d in _floats(args.dmax, "dmax"))
    if args.alpha is not None:
        kw["alpha"] = tuple(check_alpha(a) for a in _floats(args.alpha, "alpha"))
    if args.trials is not None:
        kw["trials"] = check_trials(args.trials)
    if args.steps is not None:
        kw["steps"] = check_steps(args.steps)
    if args.audit_pushes is not None:
        kw["audit_pushes"] = check_integer("audit-pushes", args.audit_pushes, 5, MAX_AUDIT_PUSHES)
    if args.reduced_trials is not None:
        kw["reduced_trials"] = check_integer(
            "reduced-trials", args.reduced_trials, 0, MAX_REDUCED_TRIALS
        )
    kw["seed"] = check_seed(args.seed)
    study = dataclasses.replace(base, **kw)
    if not (study.variants and study.dmax and study.alpha):
        raise UsageError("need at least one variant, dmax and alpha")
    return study


def cells_from_args(text: str | None) -> list[tuple[str, float, float]] | None:
    """``--cells`` as (variant, dmax, alpha) triples, checked like the grid's own values."""
    if text is None:
        return None
    cells = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        parts = item.split(":")
        if len(parts) != 3:
            raise UsageError(f"--cells takes variant:dmax:alpha items, got {item!r}")
        variant = check_choice("variant", parts[0], VARIANTS)
        try:
            dmax, alpha = float(parts[1]), float(parts[2])
        except ValueError:
            raise UsageError(f"--cells: dmax and alpha must be numbers, got {item!r}") from None
        cells.append((variant, check_dmax(dmax), check_alpha(alpha)))
    if not cells:
        raise UsageError("--cells is empty")
    return cells


def main(argv=None) -> int:
    args = parse_args(argv)
    study = study_from_args(args)
    cells = cells_from_args(args.cells)
    backend = check_backend(args.backend, args.address)
    workers = check_workers(args.workers, None if backend == "ray" else max_workers())
    out = check_out_dir(args.out)
    gl_backend.configure_gl(probe=False)  # before anything imports mujoco (no rendering here)
    write_text_atomic(out / "study.json", json.dumps(dataclasses.asdict(study), indent=2) + "\n")
    t0 = time.perf_counter()
    if not args.aggregate_only:
        simulate(study, out, workers, backend, args.address, progress=not args.quiet, cells=cells)
    t_sim = time.perf_counter() - t0
    rows = aggregate_all(study, out)
    if not rows:
        print("[transfer] no trials on disk", file=sys.stderr)
        return 1
    rows = read_csv(out / "transfer.csv")  # the figures and the report read the saved numbers
    figures(out, rows)
    wall = _wall_seconds(study, out)
    path = report(out, rows, study, wall={"seconds": wall} if wall else None, cores=workers)
    print(path.read_text().split("## Cells")[0])
    print(
        f"[transfer] simulate {t_sim:.0f} s, total {time.perf_counter() - t0:.0f} s; files in "
        f"{out}",
        file=sys.stderr,
    )
    return 0


def _wall_seconds(study: Study, out: Path) -> float:
    total = 0.0
    for v, d, a in study.cells():
        path = cell_dir(out, v, d, a) / "timing.jsonl"
        if path.exists():
            total += sum(
                json.loads(x)["seconds"] for x in path.read_text().splitlines() if x.strip()
            )
    return total


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
