"""Where the swing foot lands, modelled (issue 17: the moved swing path leaves part of a late move
undone), from the folders `experiments.robust_timing` wrote.

    python -m experiments.swing_landing --study runs/study17 \\
        --pilot runs/pilot19 --out results/timing_aware/landing

For every cell folder holding ``aware_compensate/`` and ``aware_landing/`` trials: one walk
(checked: the same ``h`` in every trial), with ``h_hat`` of each decision taken at the commanded
footstep (``aware_compensate``) or at where the placement model predicts the foot to land
(``aware_landing``, controllers/timing/placement.py), ``F_k`` at the last decision in both. Per
cell: the distance from where the foot landed to the commanded footstep and to the predicted
landing (median and 95th percentile), and for both versions the residual mean and sd, the
estimated delta's upper limit, the filter gap (mean, negative part's 99th percentile: the
realized condition), the residual mean on the steps the rescue timing shortened and on the
others (`testbed.study.retiming.residual_by_timing`), the audit's share of states with
``E[h'|x] < alpha h - c`` (the same walk and audit in both) and the plug-in and certified bounds,
aggregated as ``python -m testbed.run`` does.

``--pilot``: cell folders holding ``aware_lag/`` (each decision's row imposed on the predicted
landing) or ``aware_reach/`` (the re-planned swing, decisions within its reach) trials on the first
trials of a ``--study`` cell; per arm: unsafe and falls on those trials beside the study's
``fixed``, ``aware_compensate`` and ``aware_replan`` (McNemar's exact p against
``aware_compensate``, paired), the landing distance and the long steps (`long_steps`). Writes
``landing.csv``, ``landing_pilots.csv``, ``report.md`` (tables first) and ``landing.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import load_run, mcnemar
from experiments.timing_aware_study import sort_cells, study_cells, variant, write_tables
from experiments.timing_filtration import _stats, _targets, check_same_walk
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.retiming import residual_by_timing
from testbed.study.scenario import SCENARIO
from testbed.study.trial import TrialConfig

VERSIONS = {"commanded": "aware_compensate", "landing": "aware_landing"}
PILOT_ARMS = ("aware_lag", "aware_reach")
LONG = 0.02  # s: a step longer than T_SSP by this much (a late touchdown or a lengthened step)
BEFORE = 6  # steps before a fall in which a long step is looked for
STUDY_ARMS = ("fixed", "aware_compensate", "aware_replan")
STATS = (
    "residual_mean_mm",
    "residual_sd_mm",
    "delta_upper_mm",
    "gap_mean_mm",
    "gap_neg_p99_mm",
    "audit_below_c_share",
    "bound_plugin",
    "verdict_plugin",
    "bound_certified",
    "verdict_certified",
)


def landing_distance(recs: list[dict], key: str) -> np.ndarray:
    """Distance (m) from where the foot landed to ``key`` (a per-step footstep field), every step
    that ended in an impact."""
    out = []
    for r in recs:
        placed = np.asarray(r["timed_u_placed"], dtype=float).reshape(-1, 2)
        other = np.asarray(r[key], dtype=float).reshape(-1, 2)[: placed.shape[0]]
        d = np.linalg.norm(placed - other, axis=1)
        out.append(d[np.isfinite(d)])
    return np.concatenate(out)


def one_walk(folder: Path, versions: dict) -> tuple[dict, dict]:
    """Two arms of one walk (``versions``: name -> arm folder, the walk's first): their
    ``(config, records, seed)`` by name, checked to be the same trials, seed and ``h``, and the
    cell's row so far (the cell, the analytic delta and sigma, the walk's unsafe trials and
    falls)."""
    loaded = {name: load_run(folder / arm) for name, arm in versions.items()}
    (_, (cfg, a, seed)), (_, (_, b, seed_b)) = loaded.items()
    arm_a, arm_b = versions.values()
    if len(a) != len(b) or seed != seed_b:
        raise UsageError(
            f"{folder}: {arm_b} holds {len(b)} trials (seed {seed_b}), "
            f"{arm_a} {len(a)} (seed {seed}): not one walk"
        )
    check_same_walk(folder, a, b)
    h = SCENARIO.hlip
    an = analytic_delta_sigma(cfg["dmax"], h.lam, h.t_ssp)
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "trials": len(a)}
    row["analytic_sigma_mm"], row["analytic_delta_mm"] = 1e3 * an.sigma, 1e3 * an.delta
    row["unsafe"] = sum(r["outcome"] == "unsafe" for r in a)
    row["falls"] = sum(r["outcome"] == "fall" for r in a)
    return loaded, row


def version_stats(row: dict, loaded: dict) -> dict:
    """``row`` with each version's `STATS` and its residual mean on the re-timed steps and on the
    others (`residual_by_timing`), prefixed by the version's name."""
    for name, (c, recs, s) in loaded.items():
        stats = _stats(recs, TrialConfig.from_stored(c), s)
        row.update({f"{name}_{k}": stats[k] for k in STATS})
        split = residual_by_timing(recs)  # the steps the rescue timing shortened, and the others
        row["retimed_share"] = split.share
        row[f"{name}_residual_mean_retimed_mm"] = 1e3 * split.retimed.mean
        row[f"{name}_residual_mean_fixed_mm"] = 1e3 * split.fixed.mean
    return row


def cell_row(folder: Path) -> dict:
    """One cell: the walk's landing distances and both versions' statistics."""
    loaded, row = one_walk(folder, VERSIONS)
    landed = loaded["landing"][1]
    for name, key in (("commanded", "timed_u_final"), ("landing", "timed_u_landing")):
        d = landing_distance(landed, key)
        row[f"{name}_distance_median_mm"] = 1e3 * float(np.median(d))
        row[f"{name}_distance_p95_mm"] = 1e3 * float(np.percentile(d, 95))
    return version_stats(row, loaded)


def long_steps(recs: list[dict]) -> tuple[float, float]:
    """The share of steps longer than ``T_SSP + LONG``, and the share of the
    falls with such a step among the last ``BEFORE`` steps before the fall (nan without falls)."""
    limit = SCENARIO.hlip.t_ssp + LONG
    dur = [np.asarray(r["timed_step_duration"], dtype=float) for r in recs]
    every = np.concatenate(dur)
    every = every[np.isfinite(every)]
    before = [
        bool(np.any(d[np.isfinite(d)][-BEFORE:] > limit))
        for r, d in zip(recs, dur)
        if r["outcome"] == "fall"
    ]
    return float(np.mean(every > limit)), float(np.mean(before)) if before else np.nan


def pilot_rows(pilots: list[str], studies: list[str]) -> list[dict]:
    """Each pilot cell (its pilot arms) against the study's arms on the same (first) trials."""
    folders = sorted({f for arm in PILOT_ARMS for f in study_cells(pilots, arm)})
    rows = []
    for folder in folders:
        arms = {a: load_run(folder / a) for a in PILOT_ARMS if (folder / a).is_dir()}
        cfg, _, seed = next(iter(arms.values()))
        n = min(len(r) for _, r, _ in arms.values())
        rel = folder.relative_to(next(Path(p) for p in pilots if Path(p) in folder.parents))
        here = [Path(s) / rel for s in studies if (Path(s) / rel / STUDY_ARMS[1]).is_dir()]
        if not here:
            raise UsageError(f"--pilot {folder}: no --study cell {rel} holds aware_compensate")
        study = {a: load_run(here[0] / a) for a in STUDY_ARMS if (here[0] / a).is_dir()}
        if any(s != seed or len(r) < n for _, r, s in [*study.values(), *arms.values()]):
            raise UsageError(f"--pilot {folder}: not the study cell's first {n} trials")
        base = np.array([r["outcome"] == "fall" for r in study[STUDY_ARMS[1]][1][:n]])
        row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "trials": n}
        for name, (_, rs, _) in [*study.items(), *arms.items()]:
            rs = rs[:n]
            falls = np.array([r["outcome"] == "fall" for r in rs])
            row[f"{name}_unsafe"] = sum(r["outcome"] == "unsafe" for r in rs)
            row[f"{name}_falls"] = int(falls.sum())
            row[f"{name}_falls_p"] = mcnemar(falls, base)
            if "timed_step_duration" in rs[0]:
                row[f"{name}_long_share"], row[f"{name}_long_before_fall"] = long_steps(rs)
            key = "timed_u_landing" if "timed_u_landing" in rs[0] else "timed_u_final"
            if "timed_u_placed" in rs[0]:
                row[f"{name}_landing_median_mm"] = 1e3 * float(np.median(landing_distance(rs, key)))
        rows.append(row)
    return rows


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    labels = [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.0))
    for ax, (key, title, unit) in zip(
        axes,
        (
            ("distance_median_mm", "landed foot to the footstep (median)", "mm"),
            ("residual_mean_mm", "residual mean (F_k at the last decision)", "mm"),
            ("gap_neg_p99_mm", "negative gap, p99 (commanded: the filter's own row, 0)", "mm"),
        ),
    ):
        for off, name, label in ((-0.2, "commanded", "commanded"), (0.2, "landing", "predicted")):
            ax.bar(x + off, [r[f"{name}_{key}"] for r in rows], 0.4, label=label)
        if key == "residual_mean_mm":
            ax.axhspan(-1.5, 1.5, color="0.85", zorder=0, label="target +-1.5 mm")
        if key == "gap_neg_p99_mm":
            ax.plot(x, [r["analytic_delta_mm"] for r in rows], "k_", ms=14, label="analytic delta")
        ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "landing.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def report(rows: list[dict], pilots: list[dict]) -> str:
    lines = [
        "# Where the swing foot lands, modelled",
        "",
        "`aware_compensate`'s walk, `h_hat` at the commanded footstep (commanded) or at the "
        "landing the placement model predicts (predicted, `aware_landing`); `F_k` at the last "
        "decision. Distances and residuals in mm; sd over the analytic sigma; delta: the "
        "estimated delta's upper limit over the analytic delta; targets: residual mean within "
        "+-1.5 mm / sd within 1.2x / gap mean >= 0 and its negative part's p99 within the "
        "analytic delta.",
        "",
        "| variant | dmax | alpha | unsafe / falls | landed to footstep, median / p95: commanded "
        "| predicted | residual mean: commanded / predicted | on re-timed steps (share) | on the "
        "others | sd | delta | gap mean / neg p99: commanded | predicted | targets: commanded | "
        "predicted | audit share | plug-in / certified (predicted) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]
        c, p = "commanded", "landing"
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['unsafe']} / {r['falls']} | "
            f"{r[f'{c}_distance_median_mm']:.1f} / {r[f'{c}_distance_p95_mm']:.0f} | "
            f"{r[f'{p}_distance_median_mm']:.1f} / {r[f'{p}_distance_p95_mm']:.0f} | "
            f"{r[f'{c}_residual_mean_mm']:+.2f} / {r[f'{p}_residual_mean_mm']:+.2f} | "
            f"{r[f'{c}_residual_mean_retimed_mm']:+.1f} / {r[f'{p}_residual_mean_retimed_mm']:+.1f}"
            f" ({r['retimed_share']:.2f}) | "
            f"{r[f'{c}_residual_mean_fixed_mm']:+.1f} / {r[f'{p}_residual_mean_fixed_mm']:+.1f} | "
            f"{r[f'{c}_residual_sd_mm'] / s:.2f}x / {r[f'{p}_residual_sd_mm'] / s:.2f}x | "
            f"{r[f'{c}_delta_upper_mm'] / d:.1f}x / {r[f'{p}_delta_upper_mm'] / d:.1f}x | "
            f"{r[f'{c}_gap_mean_mm']:.1f} / {r[f'{c}_gap_neg_p99_mm']:.1f} | "
            f"{r[f'{p}_gap_mean_mm']:.1f} / {r[f'{p}_gap_neg_p99_mm']:.1f} | "
            f"{_targets(r, c)} | {_targets(r, p)} | {r[f'{p}_audit_below_c_share']:.3f} | "
            f"{r[f'{p}_bound_plugin']:.3g} ({r[f'{p}_verdict_plugin']}) / "
            f"{r[f'{p}_bound_certified']:.3g} ({r[f'{p}_verdict_certified']}) |"
        )
    if pilots:
        names = (*STUDY_ARMS, *PILOT_ARMS)
        lines += [
            "",
            "## Pilots: the swing made to land where the filter asks",
            "",
            "Unsafe / falls on the cell's first trials (the same pushes), McNemar's exact p of "
            "the falls against `aware_compensate` in brackets, the median distance from the "
            "landed foot to the footstep the arm's model expects (mm), the share of steps longer "
            f"than T_SSP + {1e3 * LONG:.0f} ms (touchdowns later than the nominal step: a late "
            "foot or a lengthened step) and the share of the falls with "
            f"such a step among the {BEFORE} steps before them.",
            "",
            "| variant | dmax | alpha | trials | " + " | ".join(names) + " |",
            "|---|---|---|---|" + "---|" * len(names),
        ]
        for r in pilots:
            cells = []
            for n in names:
                if f"{n}_falls" not in r:
                    cells.append("-")
                    continue
                dist = r.get(f"{n}_landing_median_mm")
                where = f", {dist:.1f} mm" if dist is not None and dist == dist else ""
                long = r.get(f"{n}_long_share")
                if long is not None:
                    before = r[f"{n}_long_before_fall"]
                    where += f"; long {long:.3f}, before falls {before:.2f}"
                cells.append(
                    f"{r[f'{n}_unsafe']} / {r[f'{n}_falls']} (p {r[f'{n}_falls_p']:.2g}){where}"
                )
            lines.append(
                f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['trials']} | "
                + " | ".join(cells)
                + " |"
            )
    return "\n".join(lines) + "\n"


def _table(rows: list[dict]) -> list[dict]:
    keys = list(dict.fromkeys(k for r in rows for k in r))  # every row: the same columns
    return [{k: r.get(k, "") for k in keys} for r in rows]


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.swing_landing", description=__doc__.split("\n")[0]
    )
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--pilot", nargs="*", default=[], help="folders of the pilot arms")
    p.add_argument("--out", default="results/timing_aware/landing", help="output folder")
    args = p.parse_args(argv)
    for pilot in args.pilot:
        if not Path(pilot).is_dir():
            raise UsageError(f"--pilot: {pilot} is not a folder")
    folders = study_cells(args.study, VERSIONS["landing"])
    folders = [f for f in folders if (f / VERSIONS["commanded"] / "trials.jsonl").is_file()]
    if not folders:
        raise UsageError(
            "--study: no cell folder holds aware_compensate/ and aware_landing/ trials"
        )
    rows = sort_cells([cell_row(f) for f in folders])
    pilots = sort_cells(pilot_rows(args.pilot, args.study)) if args.pilot else []
    text = report(rows, pilots)
    out = Path(args.out)
    write_tables(out, "landing.csv", _table(rows), text)
    if pilots:
        write_tables(out, "landing_pilots.csv", _table(pilots), text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
