"""Transfer study: where Thm. 3's Freedman bound holds on the full-body biped, over push size, rate and robot.

    python -m experiments.transfer [--quick] [--out runs/transfer] [--trials 500] [--steps 75]
                                   [--variants nominal,ankle,light,heavy] [--dmax 0.05,0.1,0.2,0.3]
                                   [--alpha 0.9,0.95,0.99,0.999] [--workers N] [--backend local|ray]
                                   [--address ADDR] [--aggregate-only]

Stages (each reads what the previous one wrote, so every stage can be rerun alone):

1. Simulate: every cell (variant x dmax x alpha) is a run of the validation machinery (testbed.trial
   through testbed.runner) in its own folder ``OUT/<variant>/dmax_<d>_alpha_<a>/trials.jsonl``, resumed on
   rerun (a preempted sweep loses at most the trials in flight; a larger ``--trials`` extends it). All cells
   use the same seed: trial i meets the same push stream in every cell (common random numbers). Each run's
   wall time is appended to the cell's ``timing.jsonl`` (the measured per-trial cost of the projection).
2. Aggregate (testbed.compare.aggregate per cell, on whatever trials are on disk): ``results.json`` and
   ``curves.npz`` per cell, one row per cell in ``OUT/transfer.csv``.
3. Figures and report from the CSV and curves: ``heatmap.png`` (bound - empirical failure per variant,
   violated cells marked), ``failure_vs_k.png`` (a few cells), ``delta_sigma.png`` (estimated vs analytic),
   ``report.md`` (findings in sentences with the numbers, the per-cell table, trial counts, wall times).

Variants: ``light`` / ``nominal`` / ``heavy`` leg mass (models.MODEL_VARIANTS, centre of pressure held at the
sole centre), and ``ankle``: nominal legs with the centre of pressure released (ankle strategy,
``WalkConfig(hold_cop=False)``). Falls are their own outcome, reported apart from safety failures.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import json
import math
import os
import sys
import time
from pathlib import Path
from testbed.runner import json_default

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
QUICK = dict(variants=("nominal", "ankle"), dmax=(0.1, 0.3), alpha=(0.9, 0.999), trials=3, steps=10,
             audit_pushes=5, reduced_trials=500)
REDUCED_TRIALS = 5000  # fresh-push reduced-order trials per cell
LEVEL = 0.95


@dataclasses.dataclass(frozen=True)
class Study:
    variants: tuple[str, ...] = ("nominal", "ankle", "light", "heavy")
    dmax: tuple[float, ...] = DMAX  # m/s
    alpha: tuple[float, ...] = ALPHA
    trials: int = TRIALS  # per cell
    steps: int = STEPS  # horizon K
    seed: int = 0
    audit_states: int = 1  # re-simulated states per trial
    audit_pushes: int = 16  # fresh pushes per audited state
    reduced_trials: int = REDUCED_TRIALS

    def cells(self):
        return [(v, d, a) for v in self.variants for d in self.dmax for a in self.alpha]

    def trial_config(self, variant: str, dmax: float, alpha: float):
        from testbed.trial import TrialConfig

        model, hold_cop = VARIANTS[variant]
        return TrialConfig(dmax=dmax, alpha=alpha, steps=self.steps, model=model, hold_cop=hold_cop,
                           audit_states=self.audit_states, audit_pushes=self.audit_pushes)


def cell_dir(out: Path, variant: str, dmax: float, alpha: float) -> Path:
    return Path(out) / variant / f"dmax_{dmax:g}_alpha_{alpha:g}"


# ---------------------------------------------------------------------------------------------------
# Stage 1: simulate.


def simulate(study: Study, out: Path, workers: int | None, backend: str = "local", address: str | None = None,
             progress: bool = True) -> None:
    """Run (or resume, or extend) every cell's trials."""
    import contextlib

    from testbed.runner import run_trials
    from testbed.trial import trial_fn

    context = contextlib.nullcontext()
    if backend == "ray":  # one Ray instance for all cells
        from testbed.ray_backend import session

        context = session(address, workers)
    with context:
        cells = study.cells()
        for n, (variant, dmax, alpha) in enumerate(cells, start=1):
            cfg = study.trial_config(variant, dmax, alpha)
            folder = cell_dir(out, variant, dmax, alpha)
            from testbed.runner import read_trials

            before = len([i for i in read_trials(folder / "trials.jsonl") if i < study.trials])
            print(f"[transfer] cell {n}/{len(cells)}: {variant}, dmax {dmax:g}, alpha {alpha:g}: "
                  f"{before}/{study.trials} on disk", file=sys.stderr, flush=True)
            if before >= study.trials:
                continue
            t0 = time.perf_counter()
            run_trials(functools.partial(trial_fn, cfg.to_dict()), study.trials, study.seed,
                       folder / "trials.jsonl", workers=workers, resume=True, progress=progress,
                       config={"trial": cfg.to_dict()}, backend=backend, address=address)
            used = workers or os.cpu_count() or 1
            with open(folder / "timing.jsonl", "a") as f:
                f.write(json.dumps({"trials_run": study.trials - before, "seconds": time.perf_counter() - t0,
                                    "workers": used, "backend": backend, "steps": study.steps,
                                    "cluster": address is not None}) + "\n")


# ---------------------------------------------------------------------------------------------------
# Stage 2: aggregate.

COLUMNS = ("variant", "model", "hold_cop", "dmax", "alpha", "K", "trials", "errors", "safe", "unsafe", "falls",
           "diverged", "fall_rate", "fall_ci_low", "fall_ci_high", "failure_rate", "failure_ci_low",
           "failure_ci_high", "failure_rate_falls_as_failures", "reduced_same_failure_rate",
           "reduced_fresh_failure_rate", "reduced_fresh_ci_low", "reduced_fresh_ci_high", "bias_hat", "bias_lower",
           "bias_analytic", "c", "delta_hat", "delta_upper", "delta_analytic", "sigma_hat", "sigma_upper",
           "sigma_analytic", "audit_states", "expectation_violated", "expectation_violated_confident",
           "filter_gap_negative", "bound_estimated", "bound_estimated_point", "bound_analytic", "bound_holds",
           "bound_holds_analytic", "bound_minus_failure", "steps_recorded", "core_seconds_per_trial")


def aggregate_cell(study: Study, out: Path, variant: str, dmax: float, alpha: float) -> dict | None:
    """One CSV row from the cell's trials on disk (None if it has none); writes results.json, curves.npz."""
    import numpy as np

    from testbed.compare import aggregate
    from testbed.runner import read_trials
    from testbed.stats import clopper_pearson

    folder = cell_dir(out, variant, dmax, alpha)
    records = [r for _, r in sorted(read_trials(folder / "trials.jsonl").items())]
    if not any("error" not in r for r in records):
        return None
    cfg = study.trial_config(variant, dmax, alpha)
    agg = aggregate(records, cfg, study.seed, level=LEVEL, reduced_trials=study.reduced_trials)
    res, curves = agg["results"], agg["curves"]
    (folder / "results.json").write_text(json.dumps(res, indent=2, default=json_default) + "\n")
    np.savez_compressed(folder / "curves.npz", **{k: np.asarray(v) for k, v in curves.items()})
    n = res["trials"]
    fall_lo, fall_hi = clopper_pearson(res["falls"], n, LEVEL)
    audit = res["audit"]
    model, hold_cop = VARIANTS[variant]
    row = {
        "variant": variant, "model": model, "hold_cop": hold_cop, "dmax": dmax, "alpha": alpha, "K": res["K"],
        "trials": n, "errors": res["errors"], "safe": res["safe"], "unsafe": res["unsafe"], "falls": res["falls"],
        "diverged": res["diverged"], "fall_rate": res["falls"] / n, "fall_ci_low": float(fall_lo),
        "fall_ci_high": float(fall_hi), "failure_rate": res["failure_rate"],
        "failure_ci_low": res["failure_ci"][0], "failure_ci_high": res["failure_ci"][1],
        "failure_rate_falls_as_failures": res["failure_rate_falls_as_failures"],
        "reduced_same_failure_rate": res["reduced_failure_rate"],
        "reduced_fresh_failure_rate": res.get("reduced_fresh_failure_rate", math.nan),
        "reduced_fresh_ci_low": res.get("reduced_fresh_ci", [math.nan] * 2)[0],
        "reduced_fresh_ci_high": res.get("reduced_fresh_ci", [math.nan] * 2)[1],
        "bias_hat": res["bias_hat"], "bias_lower": res.get("bias_lower", math.nan), "bias_analytic": 0.0,
        "c": res["c"], "delta_hat": res["delta_hat"], "delta_upper": res.get("delta_upper", math.nan),
        "delta_analytic": res["delta_analytic"], "sigma_hat": res["sigma_hat"],
        "sigma_upper": res.get("sigma_upper", math.nan), "sigma_analytic": res["sigma_analytic"],
        "audit_states": audit.get("states", 0),
        "expectation_violated": audit.get("frac_mean_violated_point", math.nan),
        "expectation_violated_confident": audit.get("frac_mean_violated", math.nan),
        "filter_gap_negative": res["filter_gap"]["frac_negative"],
        "bound_estimated": res["bound_estimated"], "bound_estimated_point": res["bound_estimated_point"],
        "bound_analytic": res["bound_analytic"], "bound_holds": res["bound_holds"],
        "bound_holds_analytic": res["bound_holds_analytic"],
        "bound_minus_failure": res["bound_estimated"] - res["failure_rate"],
        "steps_recorded": res["steps_recorded"], "core_seconds_per_trial": _cost_per_trial(folder),
    }
    return row


def _cost_per_trial(folder: Path) -> float:
    """Measured core-seconds per trial (wall time x workers / trials) over the cell's local runs."""
    path = folder / "timing.jsonl"
    if not path.exists():
        return math.nan
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if not r.get("cluster") and r["trials_run"] > 0]
    trials = sum(r["trials_run"] for r in rows)
    return sum(r["seconds"] * r["workers"] for r in rows) / trials if trials else math.nan


def aggregate_all(study: Study, out: Path) -> list[dict]:
    rows = []
    for variant, dmax, alpha in study.cells():
        row = aggregate_cell(study, out, variant, dmax, alpha)
        if row is None:
            print(f"[transfer] no trials yet: {variant}, dmax {dmax:g}, alpha {alpha:g}", file=sys.stderr)
            continue
        rows.append(row)
    with open(Path(out) / "transfer.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def read_csv(path) -> list[dict]:
    """The rows of ``transfer.csv`` with numbers and booleans parsed."""
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed = {}
            for k, v in row.items():
                if k in ("variant", "model"):
                    parsed[k] = v
                elif v in ("True", "False"):
                    parsed[k] = v == "True"
                else:
                    parsed[k] = float(v) if v not in ("", "nan") else math.nan
            for k in ("K", "trials", "errors", "safe", "unsafe", "falls", "diverged", "audit_states",
                      "steps_recorded"):
                parsed[k] = int(parsed[k])
            out.append(parsed)
    return out


# ---------------------------------------------------------------------------------------------------
# Stage 3: figures and report (from the saved files).


def figures(out: Path, rows: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import SymLogNorm

    out = Path(out)
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    dmaxs = sorted({r["dmax"] for r in rows})
    alphas = sorted({r["alpha"] for r in rows})
    paths = []

    # Heat map of (bound - empirical failure) per variant; violated cells (CP lower limit > bound) marked.
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants) + 1, 3.8), squeeze=False)
    norm = SymLogNorm(linthresh=1e-3, vmin=-1, vmax=1)
    for ax, variant in zip(axes[0], variants):
        grid = np.full((len(alphas), len(dmaxs)), np.nan)
        for r in rows:
            if r["variant"] != variant:
                continue
            i, j = alphas.index(r["alpha"]), dmaxs.index(r["dmax"])
            grid[i, j] = r["bound_minus_failure"]
            text = f"{r['bound_minus_failure']:+.2g}\nn={r['trials']} fall {r['fall_rate']:.0%}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
            if not r["bound_holds"]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="k", lw=2.5))
                ax.plot(j, i, "x", color="k", ms=22, mew=1.5, alpha=0.5)
        im = ax.imshow(grid, origin="lower", cmap="RdBu", norm=norm, aspect="auto")
        ax.set_xticks(range(len(dmaxs)), [f"{d:g}" for d in dmaxs])
        ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
        ax.set_xlabel("dmax (m/s)")
        ax.set_ylabel("alpha")
        ax.set_title(f"{variant}: bound - failure at K")
    fig.colorbar(im, ax=axes[0].tolist(), label="estimated bound - empirical failure (symlog)")
    fig.text(0.01, 0.01, "boxed x: bound violated (Clopper-Pearson lower limit of the failure rate > bound)",
             fontsize=7)
    paths.append(out / "heatmap.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    # Failure vs k for a few cells: the first variant at the corners, each other variant at its worst cell.
    picks = []
    first = [r for r in rows if r["variant"] == variants[0]]
    for d, a in ((dmaxs[-1], alphas[-1]), (dmaxs[-1], alphas[0]), (dmaxs[0], alphas[-1])):
        picks += [r for r in first if r["dmax"] == d and r["alpha"] == a]
    for variant in variants[1:]:
        mine = [r for r in rows if r["variant"] == variant]
        picks.append(max(mine, key=lambda r: (r["failure_rate"] - r["bound_estimated"], r["dmax"], r["alpha"])))
    picks = list({(p["variant"], p["dmax"], p["alpha"]): p for p in picks}.values())[:6]
    fig, axes = plt.subplots(1, len(picks), figsize=(4 * len(picks), 3.4), squeeze=False, sharey=True)
    for ax, r in zip(axes[0], picks):
        c = np.load(cell_dir(out, r["variant"], r["dmax"], r["alpha"]) / "curves.npz")
        k = c["k"]
        ax.fill_between(k, c["full_low"], c["full_high"], color="C0", alpha=0.2, step="post")
        ax.step(k, c["full_failure"], where="post", color="C0", label="full body (95% CP)")
        if "reduced_fresh" in c:
            ax.plot(k, c["reduced_fresh"], color="C1", label="reduced-order HLIP")
        ax.plot(k, c["falls"], color="C7", ls=":", label="falls (apart)")
        ax.plot(k, c["bound_estimated"], color="C3", label="bound, estimated")
        ax.plot(k, c["bound_analytic"], color="C3", ls="--", label="bound, analytic")
        ax.set_yscale("symlog", linthresh=1e-5)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("step k")
        ax.set_title(f"{r['variant']}, dmax {r['dmax']:g}, alpha {r['alpha']:g} (n={r['trials']})", fontsize=9)
    axes[0][0].set_ylabel("P(failed by k)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "failure_vs_k.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    # delta and sigma: estimated (point and upper bound) vs the push distribution's analytic values.
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, name in zip(axes, ("delta", "sigma")):
        an = sorted({(r["dmax"], r[f"{name}_analytic"]) for r in rows})
        ax.plot([a[0] for a in an], [a[1] for a in an], "k-", lw=2, label="analytic (push distribution)")
        for n, variant in enumerate(variants):
            mine = [r for r in rows if r["variant"] == variant]
            for m, a in enumerate(alphas):
                pts = [r for r in mine if r["alpha"] == a]
                x = np.array([r["dmax"] for r in pts]) * (1 + 0.015 * (n * len(alphas) + m - 6))
                hat = np.array([r[f"{name}_hat"] for r in pts])
                up = np.array([r[f"{name}_upper"] for r in pts])
                ax.errorbar(x, hat, yerr=[np.zeros_like(hat), np.clip(up - hat, 0, None)], fmt="o", ms=3,
                            color=f"C{n}", alpha=0.4 + 0.6 * m / max(1, len(alphas) - 1), capsize=2,
                            label=variant if m == len(alphas) - 1 else None)
        ax.set_xlabel("dmax (m/s)")
        ax.set_ylabel(f"{name} (m)")
        ax.set_title(f"{name}: estimate (dot) and 95% upper bound (bar), all alpha")
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "delta_sigma.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def projection(rows: list[dict], full: Study, cores: int) -> dict:
    """Wall time of the full default grid from the measured core-seconds per trial (scaled to K linearly)."""
    import numpy as np

    costs = np.array([r["core_seconds_per_trial"] for r in rows])
    trials = np.array([r["trials"] for r in rows])
    ok = np.isfinite(costs)
    if not ok.any():
        return {}
    k = rows[0]["K"]
    per_trial = float(np.average(costs[ok], weights=trials[ok]))
    per_trial_full = per_trial * full.steps / k
    total = per_trial_full * len(full.cells()) * full.trials
    return {"measured_core_s_per_trial": per_trial, "measured_K": k, "core_s_per_trial_full_K": per_trial_full,
            "full_grid_trials": len(full.cells()) * full.trials, "full_grid_core_hours": total / 3600,
            "full_grid_hours_here": total / 3600 / cores, "cores_here": cores,
            "full_grid_minutes_on_256_cpus": total / 60 / 256}


def _pct(x) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.0f}%"


def _g(x, digits=2) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"


def findings(rows: list[dict]) -> list[str]:
    """Plain sentences with the numbers, one paragraph per variant, then comparisons."""
    import numpy as np

    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        n = sum(r["trials"] for r in mine)
        bias = np.array([r["bias_hat"] for r in mine])
        aud = np.array([r["audit_states"] for r in mine])
        viol = np.array([r["expectation_violated"] for r in mine])
        gap = np.array([r["filter_gap_negative"] for r in mine])
        ok = np.isfinite(viol) & (aud > 0)
        pooled = float(np.average(viol[ok], weights=aud[ok])) if ok.any() else math.nan
        falls = sum(r["falls"] for r in mine)
        worst_fall = max(mine, key=lambda r: r["fall_rate"])
        violated = sorted((r["dmax"], r["alpha"]) for r in mine if not r["bound_holds"])
        violated_an = sorted((r["dmax"], r["alpha"]) for r in mine if not r["bound_holds_analytic"])
        unsafe = sum(r["unsafe"] for r in mine)
        s = (f"**{variant}** ({len(mine)} cells, {n} trials, {min(r['trials'] for r in mine)}-"
             f"{max(r['trials'] for r in mine)} per cell): the residual bias (mean of h - h_hat; 0 if the HLIP "
             f"model were exact) ranges from {_g(np.nanmin(bias), 3)} to {_g(np.nanmax(bias), 3)} m "
             f"(median {_g(float(np.nanmedian(bias)), 3)} m); the DTCBF expectation condition "
             f"E[h_k+1 | x_k] >= alpha h_k fails in {_pct(pooled)} of {int(aud.sum())} audited steps "
             f"(re-simulated), and the model-mean version h_hat_k+1 >= alpha h_k fails in "
             f"{_pct(float(np.nanmean(gap)))} of recorded steps. ")
        s += (f"{unsafe} trials went unsafe and {falls} fell ({_pct(falls / n)} of all trials; worst cell "
              f"dmax {worst_fall['dmax']:g}, alpha {worst_fall['alpha']:g}: {_pct(worst_fall['fall_rate'])} "
              f"of {worst_fall['trials']}). ")
        if violated:
            s += (f"The bound with estimated parameters is violated in {len(violated)} cells, the first at "
                  f"dmax >= {violated[0][0]:g} (cells: {', '.join(f'({d:g}, {a:g})' for d, a in violated)}). ")
        else:
            s += "The bound with estimated parameters holds in every cell. "
        if violated_an:
            s += (f"With the analytic parameters (c = 0) it is violated in {len(violated_an)} cells, from dmax >= "
                  f"{violated_an[0][0]:g}.")
        else:
            s += "With the analytic parameters (c = 0) it also holds in every cell."
        out.append(s)
    return out


def report(out: Path, rows: list[dict], study: Study, wall: dict | None = None, cores: int | None = None) -> Path:
    """``report.md``: findings, the projection, the per-cell table, the figures."""
    cores = cores or os.cpu_count() or 1
    proj = projection(rows, Study(), cores)
    total = sum(r["trials"] for r in rows)
    lines = ["# Transfer study: the Freedman bound on the full-body biped", ""]
    lines.append(f"{len(rows)} cells (variants {', '.join(dict.fromkeys(r['variant'] for r in rows))}; dmax "
                 f"{', '.join(f'{d:g}' for d in sorted({r['dmax'] for r in rows}))} m/s; alpha "
                 f"{', '.join(f'{a:g}' for a in sorted({r['alpha'] for r in rows}))}), K = {rows[0]['K']} steps, "
                 f"{total} trials in all ({min(r['trials'] for r in rows)}-{max(r['trials'] for r in rows)} per "
                 f"cell), seed {study.seed} in every cell (common push streams). Intervals are 95%: "
                 f"Clopper-Pearson for rates, one-sided bounds for bias/delta/sigma. 'Holds' means the "
                 f"Clopper-Pearson lower limit of the full-body failure rate at K does not exceed the bound. "
                 f"Falls (the walk ended before any unsafe step) are counted apart from safety failures.")
    lines += ["", "## Findings", ""] + [f"- {s}" for s in findings(rows)]
    if proj:
        lines += ["", "## Time", "",
                  f"- Measured cost: {proj['measured_core_s_per_trial']:.2f} core-seconds per trial at K = "
                  f"{proj['measured_K']} (wall time x workers / trials, incl. audit and pool start-up), i.e. "
                  f"{proj['core_s_per_trial_full_K']:.2f} core-s per trial at K = 75 (linear in K).",
                  f"- Full default grid ({proj['full_grid_trials']} trials: 4 variants x 16 cells x 500 x 75 steps): "
                  f"{proj['full_grid_core_hours']:.1f} core-hours = {proj['full_grid_hours_here']:.1f} h on this "
                  f"machine's {cores} cores, about {proj['full_grid_minutes_on_256_cpus']:.0f} min on a 256-CPU "
                  f"Ray cluster."]
    if wall:
        lines.append(f"- This run: {wall['seconds'] / 60:.1f} min of wall time for the trials on disk.")
    lines += ["", "## Cells", "",
              "| variant | dmax | alpha | n | falls | unsafe | full-body failure [95%] | reduced-order [95%] | "
              "bound est. | bound an. | holds (est/an) | bias (lower) m | delta est/up/an m | sigma est/up/an m | "
              "E-cond. fails |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['trials']} | {r['falls']} "
            f"({_pct(r['fall_rate'])}) | {r['unsafe']} | {_g(r['failure_rate'])} [{_g(r['failure_ci_low'])}, "
            f"{_g(r['failure_ci_high'])}] | {_g(r['reduced_fresh_failure_rate'])} [{_g(r['reduced_fresh_ci_low'])}, "
            f"{_g(r['reduced_fresh_ci_high'])}] | {_g(r['bound_estimated'])} | {_g(r['bound_analytic'])} | "
            f"{'yes' if r['bound_holds'] else 'NO'}/{'yes' if r['bound_holds_analytic'] else 'NO'} | "
            f"{_g(r['bias_hat'])} ({_g(r['bias_lower'])}) | {_g(r['delta_hat'])}/{_g(r['delta_upper'])}/"
            f"{_g(r['delta_analytic'])} | {_g(r['sigma_hat'])}/{_g(r['sigma_upper'])}/{_g(r['sigma_analytic'])} | "
            f"{_pct(r['expectation_violated'])} of {r['audit_states']} |")
    lines += ["", "## Figures", "", "- `heatmap.png`: estimated bound - empirical failure at K per variant "
              "(boxed x: violated).", "- `failure_vs_k.png`: failure vs k for a few cells (full body with its "
              "interval, reduced order, falls, both bounds).", "- `delta_sigma.png`: delta and sigma, estimated "
              "vs analytic.", "", "Per-cell details: `<variant>/dmax_<d>_alpha_<a>/results.json`; all numbers: "
              "`transfer.csv`.", ""]
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines))
    return path




# ---------------------------------------------------------------------------------------------------
# CLI.


def _floats(text: str, name: str) -> tuple[float, ...]:
    from testbed.validation import UsageError

    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UsageError(f"--{name} must be a comma-separated list of numbers, got {text!r}") from None


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m experiments.transfer", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/transfer", help="output folder (default runs/transfer)")
    p.add_argument("--quick", action="store_true",
                   help="CI setting: nominal and ankle x dmax 0.1, 0.3 x alpha 0.9, 0.999 x 3 trials x 10 steps")
    p.add_argument("--variants", default=None, help=f"comma-separated, from {', '.join(VARIANTS)} (default all)")
    p.add_argument("--dmax", default=None, help="comma-separated push sizes, m/s (default 0.05,0.1,0.2,0.3)")
    p.add_argument("--alpha", default=None, help="comma-separated DTCBF rates (default 0.9,0.95,0.99,0.999)")
    p.add_argument("--trials", default=None, help=f"trials per cell (default {TRIALS}; a larger value extends)")
    p.add_argument("--steps", default=None, help=f"horizon K, steps of 0.33 s (default {STEPS})")
    p.add_argument("--seed", default=0, help="seed of every cell (default 0)")
    p.add_argument("--workers", default=None, help="worker processes / Ray CPUs (default: all cores)")
    p.add_argument("--backend", default="local", help="local (default) or ray")
    p.add_argument("--address", default=None, help="with --backend ray: an existing cluster (e.g. auto)")
    p.add_argument("--audit-pushes", default=None, help="fresh pushes per audited state (default 16)")
    p.add_argument("--reduced-trials", default=None, help=f"fresh-push reduced-order trials per cell "
                                                          f"(default {REDUCED_TRIALS})")
    p.add_argument("--aggregate-only", action="store_true",
                   help="no simulation: aggregate the trials on disk, redraw the figures and the report")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def study_from_args(args) -> Study:
    from testbed.validation import UsageError, _integer, check_alpha, check_choice, check_dmax, check_steps

    base = Study(**{k: v for k, v in QUICK.items()}) if args.quick else Study()
    kw = {}
    if args.variants is not None:
        kw["variants"] = tuple(check_choice("variant", v.strip(), VARIANTS) for v in args.variants.split(","))
    if args.dmax is not None:
        kw["dmax"] = tuple(check_dmax(d) for d in _floats(args.dmax, "dmax"))
    if args.alpha is not None:
        kw["alpha"] = tuple(check_alpha(a) for a in _floats(args.alpha, "alpha"))
    if args.trials is not None:
        kw["trials"] = _integer("trials", args.trials, 1)
    if args.steps is not None:
        kw["steps"] = check_steps(args.steps)
    if args.audit_pushes is not None:
        kw["audit_pushes"] = _integer("audit-pushes", args.audit_pushes, 5)
    if args.reduced_trials is not None:
        kw["reduced_trials"] = _integer("reduced-trials", args.reduced_trials, 0)
    kw["seed"] = _integer("seed", args.seed, 0)
    study = dataclasses.replace(base, **kw)
    if not (study.variants and study.dmax and study.alpha):
        raise UsageError("need at least one variant, dmax and alpha")
    return study


def main(argv=None) -> int:
    from testbed import render
    from testbed.run import check_backend
    from testbed.validation import check_workers

    args = parse_args(argv)
    study = study_from_args(args)
    workers = check_workers(args.workers)
    backend = check_backend(args.backend, args.address)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    render.configure_gl(probe=False)  # before anything imports mujoco (no rendering here)
    (out / "study.json").write_text(json.dumps(dataclasses.asdict(study), indent=2) + "\n")
    t0 = time.perf_counter()
    if not args.aggregate_only:
        simulate(study, out, workers, backend, args.address, progress=not args.quiet)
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
    print(f"[transfer] simulate {t_sim:.0f} s, total {time.perf_counter() - t0:.0f} s; files in {out}",
          file=sys.stderr)
    return 0


def _wall_seconds(study: Study, out: Path) -> float:
    total = 0.0
    for v, d, a in study.cells():
        path = cell_dir(out, v, d, a) / "timing.jsonl"
        if path.exists():
            total += sum(json.loads(x)["seconds"] for x in path.read_text().splitlines() if x.strip())
    return total


if __name__ == "__main__":
    from testbed.validation import cli_main

    cli_main(main)
