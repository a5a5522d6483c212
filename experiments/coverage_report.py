"""Stage 2 of the coverage study: ``coverage.png``, ``report.md`` and the CSVs, from its rows.

Reads only the summaries and replications that experiments.coverage computed (or read back with
``--report-only``); every number in the report is formatted from them.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from testbed.runner.atomic import save_figure_atomic, write_text_atomic

NAN = float("nan")  # a summary made before a field existed


def cells_note(scan: list[dict], summaries: list[dict]) -> list[str]:
    """The "Cells" section of report.md, from the scan's numbers."""
    lines = [
        (
            f"Scan of the exact process (scan.csv: truth from {scan[0]['truth_trials']} trials "
            "per cell; certified and plug-in bounds from one replication):"
        ),
        "",
        "| alpha | dmax | truth | analytic | plug-in | certified |",
        "|---|---|---|---|---|---|",
    ]
    for r in scan:
        lines.append(
            f"| {r['alpha']:g} | {r['dmax']:g} | {r['truth']:.4g} | {r['analytic']:.3g} | "
            f"{r['plugin']:.3g} | {r['certified']:.3g} |"
        )
    moderate = [r for r in scan if 0.005 <= r["truth"] <= 0.3]
    informative = [r for r in moderate if r["analytic"] < 0.95]
    lines += [""]
    if moderate:
        lines.append(
            f"{len(moderate)} of {len(scan)} scanned cells have a moderate truth (0.005-0.3); in "
            f"{len(moderate) - len(informative)} of them even the analytic bound is >= 0.95 "
            f"(lowest analytic bound among them {min(r['analytic'] for r in moderate):.3g}), and "
            "the certified bound is "
            f"{'1 in all' if all(r['certified'] >= 1 for r in moderate) else 'below 1 in some'} "
            "of them. The analytic bound is below 0.5 only in cells whose scanned truth is at "
            "most "
            f"{max((r['truth'] for r in scan if r['analytic'] < 0.5), default=NAN):.2g}. "
            "So no cell is both moderate in truth and tight in any bound; the study uses two "
            "kinds of cell:"
        )
    lines += [
        "",
        "* A (moderate truth, the bounds below 1 but far above it): alpha 0.999 and a large dmax;",
        (
            "* B (tiny noise: the exact truth ~0, the certified bound not vacuous, the plug-in "
            "bound ~0): there a variant that raises the truth shows whether a bound notices."
        ),
        "",
        "The variants' sizes (bias b metres toward the centre where h < a threshold; a push's "
        "image scaled by a factor with a small probability) were set per cell so that the truth "
        "rises above the exact process's and stays estimable by the truth run: "
        + "; ".join(f"{s['process']} {s['cell']}: {s['variant']}" for s in summaries)
        + ".",
    ]
    return lines


# --------------------------------------------------------------------------------------------------
# Outputs.


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def plot(path: Path, summaries: list[dict], reps: list[dict]) -> None:
    """Bounds per replication (strips) against the truth (line and CI band), one panel per
    process."""
    # lazy: matplotlib adds ~0.35 s to the bad-input exit of python -m experiments.coverage
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    kinds = list(dict.fromkeys(s["process"] for s in summaries))
    fig, axes = plt.subplots(
        1, len(kinds), figsize=(5.2 * len(kinds), 4.8), squeeze=False, sharey=True
    )
    names = (
        ("certified", "C3", "certified"),
        ("plugin", "C0", "plug-in"),
        ("analytic", "C2", "analytic"),
    )
    rng = np.random.default_rng(0)  # jitter only
    for ax, kind in zip(axes[0], kinds):
        mine = [s for s in summaries if s["process"] == kind]
        for ci, s in enumerate(mine):
            rows = [r for r in reps if r["process"] == kind and r["cell"] == s["cell"]]
            for bi, (name, color, label) in enumerate(names):
                x0 = ci * 4 + bi
                y = np.array([r[name] for r in rows])
                ax.scatter(
                    x0 + rng.uniform(-0.3, 0.3, y.size),
                    np.maximum(y, 1e-6),
                    s=5,
                    color=color,
                    alpha=0.35,
                    lw=0,
                    label=label if ci == 0 else None,
                )
                ax.plot([x0 - 0.4, x0 + 0.4], [max(np.median(y), 1e-6)] * 2, color=color, lw=1.5)
                ax.text(x0, 1.6, f"{s[f'cov_{name}']:.2f}", ha="center", fontsize=7, color=color)
            xs = [ci * 4 - 0.6, ci * 4 + 2.6]
            ax.fill_between(
                xs,
                max(s["truth_low"], 1e-6),
                max(s["truth_high"], 1e-6),
                color="k",
                alpha=0.15,
                lw=0,
            )
            ax.plot(
                xs,
                [max(s["truth"], 1e-6)] * 2,
                color="k",
                lw=1.2,
                label="truth (CI)" if ci == 0 else None,
            )
        ax.set_xticks(
            [ci * 4 + 1 for ci in range(len(mine))],
            [
                f"cell {s['cell']}\n" + s["variant"].replace(", ", "\n", 1).replace(", ", "\n", 1)
                for s in mine
            ],
            fontsize=6.5,
        )
        ax.set_yscale("log")
        ax.set_ylim(1e-6, 3.0)
        ax.set_title(f"{kind}: bound per replication vs truth", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].set_ylabel("P(unsafe by K) (bounds floored at 1e-6)")
    axes[0, 0].legend(fontsize=7, loc="lower left", markerscale=2)
    fig.text(
        0.5,
        0.005,
        "dots: one replication each (bounds below 1e-6 drawn at 1e-6); bars: medians; numbers: "
        "coverage (fraction of replications with bound >= truth); black line and band: truth and "
        "its CI",
        ha="center",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    save_figure_atomic(fig, path, dpi=130)


def _fmt_cov(s, name):
    return f"{s[f'cov_{name}']:.3f} [{s[f'cov_{name}_low']:.3f}, {s[f'cov_{name}_high']:.3f}]"


def report(summaries: list[dict], meta: dict, scan: list[dict] | None = None) -> str:
    """report.md: the table, then findings generated from the numbers."""
    level = meta["level"]
    lines = [
        "# Coverage of the certified, plug-in and analytic bounds",
        "",
        (
            f"{meta['reps']} replications of {meta['trials']} trials per process and cell, "
            f"{meta['audit_states']} audited states per trial under {meta['audit_pushes']} fresh "
            f"pushes, truth from {meta['truth_trials']} trials; every interval at {level:g} "
            "(Clopper-Pearson). Coverage: fraction of replications whose bound is >= the truth's "
            "point estimate. Generated by `python -m experiments.coverage` in "
            f"{meta['wall_seconds']:.0f} s."
        ),
        "",
        (
            "| process | cell | truth [CI] | coverage certified [CI] | coverage plug-in [CI] | "
            "coverage analytic [CI] | mean certified | mean plug-in | analytic |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lines.append(
            f"| {s['process']} | {s['cell']}: {s['variant']} | {s['truth']:.4g} "
            f"[{s['truth_low']:.4g}, {s['truth_high']:.4g}] | {_fmt_cov(s, 'certified')} | "
            f"{_fmt_cov(s, 'plugin')} | {_fmt_cov(s, 'analytic')} | {s['mean_certified']:.3g} | "
            f"{s['mean_plugin']:.3g} | {s['mean_analytic']:.3g} |"
        )
    lines += [
        "",
        "Certificate parts (means over replications) and plug-in estimates:",
        "",
        (
            "| process | cell | vacuous certified | freedman | jump/trial mass | state mass | c "
            "or b* chosen | credit rule chosen | plug-in c | plug-in delta | plug-in sigma | "
            "vacuous plug-in |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lines.append(
            f"| {s['process']} | {s['cell']} | {s['vacuous_certified']:.2f} | "
            f"{s['mean_freedman']:.3g} | {s['mean_trial_mass']:.3g} | {s['mean_state_mass']:.3g} "
            f"| {s['mean_cert_bias']:.3g} | {s.get('mean_cert_credit', NAN):.2f} | "
            f"{s['mean_plugin_c']:.3g} | "
            f"{s['mean_plugin_delta']:.3g} | {s['mean_plugin_sigma']:.3g} | "
            f"{s['vacuous_plugin']:.2f} |"
        )
    lines += ["", "## Findings", ""]
    lines += [f"- {t}" for t in findings(summaries, level)]
    if scan:
        lines += ["", "## Cells", ""] + cells_note(scan, summaries)
    return "\n".join(lines) + "\n"


def _names(rows, value=None) -> str:
    return ", ".join(
        f"{s['process']} {s['cell']}" + (f" {value(s)}" if value else "") for s in rows
    )


def findings(summaries: list[dict], level: float) -> list[str]:
    """At most six sentences, each from the numbers of ``summaries``."""
    out = []
    under = [s for s in summaries if s["cov_certified_high"] < level]
    worst = min(summaries, key=lambda s: s["cov_certified"])
    vac = [s for s in summaries if s["vacuous_certified"] > 0.5]
    nonvac = [s for s in summaries if s["vacuous_certified"] <= 0.5]
    first = (
        "The certified bound UNDER-COVERS in "
        f"{_names(under, lambda s: '(' + _fmt_cov(s, 'certified') + ')')}: its Clopper-Pearson "
        f"upper limit is below {level:g}, a bug in the certificate or in its data"
        if under
        else "The certified bound covers the truth in every process-cell (lowest coverage "
        f"{worst['cov_certified']:.3f}, {worst['process']} {worst['cell']}; no "
        f"Clopper-Pearson upper limit below {level:g})"
    )
    if nonvac:
        first += "; it is below 1 in " + _names(
            nonvac, lambda s: f"(mean {s['mean_certified']:.3g} vs truth {s['truth']:.3g})"
        )
    if vac:
        first += f" and vacuous (= 1) in most replications of {_names(vac)}"
    out.append(first + ".")
    deficit = [
        s for s in vac if s["mean_trial_mass"] >= 0.5 and np.isfinite(s["mean_deficit_median"])
    ]
    state = [s for s in vac if s["mean_state_mass"] >= 0.5]
    why = []
    if deficit:
        why.append(
            "where the trial (jump/deficit) mass is ~1 "
            f"({_names(deficit, lambda s: format(s['mean_trial_mass'], '.3g'))}) the audit's "
            f"one-sided per-state t test at {deficit[0]['audit_pushes']} pushes confirms "
            "E[h_(k+1)|x_k] >= h_hat - b* only for b* of the order of the per-state sd (chosen "
            "b* "
            + ", ".join(f"{s['mean_cert_bias']:.3g} m" for s in deficit)
            + "), the floor rule's deficit max(0, b* - gap_k) accrues "
            "on the steps whose model margin is below b* (the filter-active ones; shares "
            + ", ".join(f"{s['mean_share_gap_below_b']:.2f}" for s in deficit)
            + "), and the median trial's "
            "discounted deficit sum ("
            + ", ".join(f"{s['mean_deficit_median']:.3g} m" for s in deficit)
            + "; under the credit rule, which the steps with margin to spare pay for, "
            + ", ".join(f"{s.get('mean_credit_deficit_median', NAN):.3g} m" for s in deficit)
            + f") exceeds alpha^K h_0 = {deficit[0]['mean_floor']:.3g} m, so either the budget "
            "takes the whole Freedman threshold (freedman "
            + ", ".join(f"{s['mean_freedman']:.3g}" for s in deficit)
            + ") or nearly every trial exceeds it"
        )
    if state:
        why.append(
            "where the state mass is >= 0.5 "
            f"({_names(state, lambda s: format(s['mean_state_mass'], '.3g'))}) audited states are "
            "flagged because a large push is among their fresh pushes"
        )
    if why:
        out.append(
            "Its parts (means at the best grid point) say why it is vacuous: "
            + "; ".join(why)
            + "."
        )
    broken = [s for s in summaries if s.get("premise_variance_premise_fails")]
    if broken:
        out.append(
            "Its variance premise fails at the chosen sigma in "
            + "; ".join(
                f"{s['process']} {s['cell']} (true conditional sd up to "
                f"{s['premise_true_sd_max']:.3g} m at 8 states measured with 50,000 pushes each, "
                f"chosen sigma {s['premise_sigma_chosen']:.3g} m, and a {s['audit_pushes']}-push "
                f"audit flags that state at rate {s['premise_flag_rate_worst_state']:.3f}, not >= "
                "0.9)"
                for s in broken
            )
            + ": the asymptotic per-state Bonett test misses a rare heavy component, so 'a bad "
            "state is flagged with probability >= state_level' does not hold there, and "
            "coverage survives only because the bound is far above the truth ("
            + ", ".join(f"{s['mean_certified']:.3g} vs {s['truth']:.3g}" for s in broken)
            + ") and failures by large pushes are drops above delta, paid in the trial mass."
        )
    for kind in ("biased", "heavy"):
        mine = [s for s in summaries if s["process"] == kind]
        if not mine:
            continue
        parts = []
        for s in mine:
            exact = next(
                (e for e in summaries if e["process"] == "exact" and e["cell"] == s["cell"]), None
            )
            rise = f" (exact {exact['truth']:.3g})" if exact else ""
            verdict = (
                "under-covers"
                if s["cov_plugin_high"] < level
                else "covers"
                if s["cov_plugin"] >= level
                else "inconclusive"
            )
            parts.append(
                f"cell {s['cell']}, truth {s['truth']:.3g}{rise}: {_fmt_cov(s, 'plugin')}, "
                f"{verdict} (mean bound {s['mean_plugin']:.3g}, its c {s['mean_plugin_c']:.3g} m)"
            )
        out.append(f"Plug-in coverage, {kind}: " + "; ".join(parts) + ".")
    an_under = [s for s in summaries if s["cov_analytic"] < 1.0 - 1e-12]
    out.append(
        "The analytic bound (nominal delta and sigma, c = 0, fixed before the data) "
        + (
            "misses the truth in "
            + _names(an_under, lambda s: f"({s['mean_analytic']:.3g} < {s['truth']:.3g})")
            + ", where the process is not the nominal model"
            if an_under
            else "covers the truth in every process-cell"
        )
        + "."
    )
    return out


def write_outputs(
    out: Path, summaries: list[dict], reps: list[dict], meta: dict, scan: list[dict] | None = None
) -> list[Path]:
    paths = [
        out / "coverage.csv",
        out / "replications.csv",
        out / "coverage.png",
        out / "report.md",
        out / "study.json",
    ]
    if scan:
        paths.append(out / "scan.csv")
        write_text_atomic(paths[-1], _csv_text(scan))
    write_text_atomic(paths[0], _csv_text(summaries))
    write_text_atomic(paths[1], _csv_text(reps))
    plot(paths[2], summaries, reps)
    write_text_atomic(paths[3], report(summaries, meta, scan))
    write_text_atomic(paths[4], json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return paths
