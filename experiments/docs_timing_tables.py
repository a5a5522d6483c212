"""The timing arms' tables of ``docs/results.md`` (experiments.docs_results): the robust and safe
timing arms, the timing-aware pilots, the paired study and its noise budget, each a markdown table
from the stored CSV rows."""

from __future__ import annotations

import math
from pathlib import Path

from experiments.timing_aware_study import pooled
from experiments.timing_filtration import _targets
from experiments.touchdown_timing import early_cell, model_cell, residuals_cell
from experiments.transfer_verdicts import read_rows


def fmt_g(x, digits=3) -> str:
    """A table entry: "-" for a missing value (None, "", NaN), a float to ``digits`` significant
    digits, anything else as it is (CSV rows hold strings)."""
    if x is None or x == "" or (isinstance(x, float) and x != x):
        return "-"
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def timing_table(rows: list[dict], arm: str) -> str:
    lines = [
        f"| variant | dmax | alpha | trials | unsafe: fixed -> {arm} (p) | falls: fixed -> {arm} "
        "(p) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe_fixed'])} -> {int(r[f'unsafe_{arm}'])} ({fmt_g(r['unsafe_p'], 2)}) | "
            f"{int(r['falls_fixed'])} -> {int(r[f'falls_{arm}'])} ({fmt_g(r['fall_p'], 2)}) |"
        )
    return "\n".join(lines)


def pilots(root: Path) -> list[tuple[str, Path, list[dict]]]:
    """``(title, folder, rows)`` of every stored timing-aware pilot, the title from its summary."""
    out = []
    for path in sorted((root / "results" / "timing_aware").rglob("pilot.csv")):
        summary = path.with_name("summary.md")
        title = summary.read_text().splitlines()[0].lstrip("# ") if summary.is_file() else ""
        out.append((title, path.parent, read_rows(path)))
    return out


def pilot_table(rows: list[dict]) -> str:
    lines = [
        "| arm | trials | unsafe (pre-impact) | falls (McNemar p) | residual mean / sd, mm "
        "(analytic sigma) | filter gap mean / negative p99, mm | footstep change p90, mm |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = "" if r["arm"] == "fixed" else f" ({fmt_g(r['mcnemar_p_falls'], 2)})"
        lines.append(
            f"| {r['arm']} | {int(r['trials'])} | {int(r['unsafe_pre_impact'])} | "
            f"{int(r['falls'])}{p} | {r['residual_mean_mm']:.1f} / {r['residual_sd_mm']:.1f} "
            f"({r['analytic_sigma_mm']:.1f}) | {r['filter_gap_mean_mm']:.1f} / "
            f"{r['filter_gap_neg_p99_mm']:.0f} | {r['footstep_change_p90_mm']:.0f} |"
        )
    return "\n".join(lines)


def study_table(rows: list[dict]) -> str:
    """The paired timing-aware study (experiments.timing_aware_study), one line per cell."""
    lines = [
        "| variant | dmax | alpha | trials | unsafe: fixed -> arm (twin 95% high) | falls: "
        "fixed -> arm (McNemar p) | residual after last decision: mean / sd, mm (analytic sigma) | "
        "certified: fixed / arm | analytic verdict: fixed / arm |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe_fixed'])} -> {int(r['unsafe_arm'])} "
            f"({fmt_g(r['twin_rate_high'], 2)}) | "
            f"{int(r['falls_fixed'])} -> {int(r['falls_arm'])} ({fmt_g(r['falls_p'], 2)}) | "
            f"{fmt_g(r['residual_final_mean_mm'], 2)} / {fmt_g(r['residual_final_sd_mm'], 3)} "
            f"({r['analytic_sigma_mm']:.1f}) | {r['verdict_fixed']} / {r['verdict_arm']} | "
            f"{r['verdict_analytic_fixed']} / {r['verdict_analytic_arm']} |"
        )
    return "\n".join(lines)


def budget_table(rows: list[dict]) -> str:
    """The noise budget (experiments.timing_noise_budget): residual sd over the analytic sigma."""
    lines = [
        "| variant | dmax | alpha | commit's prediction | after the last decision | less a "
        "placement fit | fixed-timing filter | footstep move after the commit, mm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['commit_sd_ratio']:.2f}x | "
            f"{r['final_sd_ratio']:.2f}x | {r['final_less_placement_sd_ratio']:.2f}x | "
            f"{r['fixed_sd_ratio']:.2f}x | {r['move_median_mm']:.0f} |"
        )
    return "\n".join(lines)


OLD_RULE_NOTE = (
    "The any-audit floors of a study stored before session 20 used the certificate's floor rule "
    "alone (no credit for the steps with margin to spare; docs/decisions.md)."
)


def filtration_table(rows: list[dict]) -> str:
    """The arm's statistics by filtration (experiments.timing_filtration): ``aware_through`` with
    ``F_k`` at the commit and at the last decision, and ``aware_compensate`` where walked."""
    lines = [
        "| variant | dmax | alpha | residual sd / sigma: commit, final, compensate | delta / "
        "analytic: commit, final, compensate | gap negative p99, mm: final, compensate | "
        "any-audit floor: commit, final, compensate |",
        "|---|---|---|---|---|---|---|",
    ]

    def three(r, key, ref=None, digits=2):
        out = []
        for v in ("commit", "final", "compensate"):
            x = r.get(f"{v}_{key}", "")
            if x == "" or x is None:
                out.append("-")
            else:
                x = x / r[ref] if ref else x
                out.append(f"{x:.{digits}f}x" if ref else f"{x:.{digits}g}")
        return ", ".join(out)

    for r in rows:
        comp = r.get("compensate_gap_neg_p99_mm", "")
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | "
            f"{three(r, 'residual_sd_mm', 'analytic_sigma_mm')} | "
            f"{three(r, 'delta_upper_mm', 'analytic_delta_mm', 1)} | "
            f"{r['final_gap_neg_p99_mm']:.0f}, {'-' if comp == '' else f'{comp:.0f}'} | "
            f"{three(r, 'any_audit', digits=3)} |"
        )
    if any(not r.get("certificate_rules") for r in rows):
        lines += ["", OLD_RULE_NOTE]
    return "\n".join(lines)


def step_targets(rows: list[dict]) -> dict[str, list[bool]]:
    """Issue 17's step-model targets, met or not in each cell of a study."""
    return {
        "residual mean within 1.5 mm": [abs(r["residual_mean_mm"]) <= 1.5 for r in rows],
        "residual sd within 1.2x": [
            r["residual_sd_mm"] <= 1.2 * r["analytic_sigma_mm"] for r in rows
        ],
        "delta within 2x": [r["delta_upper_mm"] <= 2 * r["analytic_delta_mm"] for r in rows],
        "realized condition": [
            r["gap_mean_mm"] >= 0 and r["gap_neg_p99_mm"] <= r["analytic_delta_mm"] for r in rows
        ],
        "audit <= 5%": [r["audit_below_c_share"] <= 0.05 for r in rows],
    }


def arm_line(rows: list[dict], arm: str, folder: str) -> str:
    """The README's line of a timing-aware arm's study (``results/timing_aware/<folder>``):
    unsafe, falls and issue 17's step-model targets met (cells)."""
    total = pooled(rows)
    targets = ", ".join(f"{k} in {sum(v)}" for k, v in step_targets(rows).items())
    return (
        f"| timing-aware arm `{arm}` (#17), {len(rows)} cells x "
        f"{int(rows[0]['trials'])} paired trials | unsafe {total['unsafe_fixed']} -> "
        f"{total['unsafe_arm']}, falls {total['falls_fixed']} -> {total['falls_arm']} (fixed -> "
        f"arm; pooled McNemar p {total['falls_p']:.2g}); {targets} of {len(rows)} cells | "
        f"[report](results/timing_aware/{folder}/report.md) |"
    )


def low_line(rows: list[dict], arm: str, folder: str) -> str:
    """The README's line of a timing-aware arm's dmax 0.05 study: unsafe, the analytic bound, the
    realized condition and the audit (the targets the issue states for those cells)."""
    gap = [float(r["gap_mean_mm"]) for r in rows]
    flags = [100 * float(r["audit_below_c_share"]) for r in rows]
    u_f, u_a = (sum(int(r[f"unsafe_{a}"]) for r in rows) for a in ("fixed", "arm"))
    met = step_targets(rows)
    return (
        f"| timing-aware arm `{arm}` (#17), dmax 0.05: {len(rows)} cells x "
        f"{int(rows[0]['trials'])} paired trials | unsafe {u_f} -> {u_a} (fixed -> arm), the "
        f"arm's analytic bound violated in "
        f"{sum(r['verdict_analytic_arm'] == 'violated' for r in rows)}; realized condition: "
        f"gap mean {min(gap):.0f} to {max(gap):.0f} mm, negative part's p99 at most "
        f"{max(float(r['gap_neg_p99_mm']) for r in rows):.1f} mm (met in "
        f"{sum(met['realized condition'])}); audit: E[h'\\|x] < alpha h - c in "
        f"{min(flags):.1f}-{max(flags):.1f}% of states (<= 5% in {sum(met['audit <= 5%'])}); "
        + ", ".join(f"{k} in {sum(met[k])}" for k in list(met)[:3])
        + f" | [report](results/timing_aware/{folder}/report.md) |"
    )


def _num(value, scale: float, fmt: str) -> str:
    """``value / scale`` in ``fmt``; "-" where the value is missing or NaN."""
    try:
        x = float(value) / scale
    except (TypeError, ValueError):
        return "-"
    return "-" if math.isnan(x) else fmt.format(x)


def _pair(r: dict, walks: tuple[str, str], key: str, scale=1.0, fmt="{:.2f}") -> str:
    """``a -> b``: the two walks' ``<walk>_<key>`` of row ``r`` over ``scale`` in ``fmt``."""
    return " -> ".join(_num(r[f"{w}_{key}"], scale, fmt) for w in walks)


def swing_table(rows: list[dict]) -> str:
    """``experiments.swing_replan``'s cells: the timing-aware walk with the swing path moved at
    once and re-planned (unsafe, falls, placement error, lag, and the residual and gap targets
    under F_k at the last decision and at the touchdown)."""
    lines = [
        "| variant | dmax | alpha | trials | unsafe: moved -> re-planned | falls (McNemar p) | "
        "placement median mm | lag slope | residual mean, sd / sigma (F_k at the last decision) "
        "| gap negative p99 / analytic delta (F_k at the touchdown) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]

        def pair(key, scale=1.0, fmt="{:.2f}"):
            return _pair(r, ("moved", "replan"), key, scale, fmt)

        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['moved_trials'])} | "
            f"{int(r['moved_unsafe'])} -> {int(r['replan_unsafe'])} | "
            f"{int(r['moved_falls'])} -> {int(r['replan_falls'])} ({r['moved_falls_p']:.2g}) | "
            f"{pair('placement_median_mm', fmt='{:.1f}')} | {pair('lag_slope', fmt='{:.3f}')} | "
            f"{pair('final_residual_mean_mm', fmt='{:+.1f}')} mm, "
            f"{pair('final_residual_sd_mm', s)} | {pair('touchdown_gap_neg_p99_mm', d)} |"
        )
    return "\n".join(lines)


def landing_table(rows: list[dict]) -> str:
    """``experiments.swing_landing``'s cells: one walk with ``h_hat`` at the commanded footstep
    and at the predicted landing (landing distance, residual, delta, realized condition)."""
    lines = [
        "| variant | dmax | alpha | trials | unsafe / falls | landed to footstep, median mm: "
        "commanded -> predicted | residual mean mm | on re-timed steps | on the others | sd / "
        "sigma | delta / analytic | gap mean mm | gap negative p99 / analytic delta | audit "
        "share |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]

        def pair(key, scale=1.0, fmt="{:.2f}"):
            return _pair(r, ("commanded", "landing"), key, scale, fmt)

        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['unsafe'])} / {int(r['falls'])} | "
            f"{pair('distance_median_mm', fmt='{:.1f}')} | "
            f"{pair('residual_mean_mm', fmt='{:+.1f}')} | "
            f"{pair('residual_mean_retimed_mm', fmt='{:+.1f}')} | "
            f"{pair('residual_mean_fixed_mm', fmt='{:+.1f}')} | {pair('residual_sd_mm', s)} | "
            f"{pair('delta_upper_mm', d, '{:.1f}')} | {pair('gap_mean_mm', fmt='{:.1f}')} | "
            f"{pair('gap_neg_p99_mm', d)} | {_num(r['landing_audit_below_c_share'], 1, '{:.3f}')} |"
        )
    return "\n".join(lines)


def landing_pilot_table(rows: list[dict]) -> str:
    """``experiments.swing_landing``'s pilots: unsafe / falls of the arms that make the swing land
    where the filter asks, beside the study's arms on the same trials, and each arm's share of
    steps longer than T_SSP + 20 ms."""
    names = ("fixed", "aware_compensate", "aware_replan", "aware_lag", "aware_reach")
    lines = [
        "| variant | dmax | alpha | arm | trials | " + " | ".join(f"`{n}`" for n in names) + " |",
        "|---|---|---|---|---|" + "---|" * len(names),
    ]
    for r in rows:
        cells = []
        for n in names:
            falls = r.get(f"{n}_falls", "")
            if falls == "":
                cells.append("-")
                continue
            long = _num(r.get(f"{n}_long_share", ""), 0.01, "{:.1f}%")
            cells.append(
                f"{int(r[f'{n}_unsafe'])} / {int(falls)} (p {r[f'{n}_falls_p']:.2g}); long {long}"
            )
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines)


def touchdown_table(rows: list[dict]) -> str:
    """``experiments.touchdown_timing``'s cells: the residual after the last decision with the
    planned, the touchdown-time model's and the actual time to the impact, by step length, and
    the model's touchdown against the actual one."""
    lines = [
        "| variant | dmax | alpha | trials | residual mm, planned -> model -> actual time to "
        "impact: steps < 0.22 s | nominal length | all | planned minus actual touchdown, ms "
        "(share > 20 ms): steps < 0.22 s | model minus actual, ms (rms): steps < 0.22 s | all |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{residuals_cell(r, 'short')} | {residuals_cell(r, 'nominal')} | "
            f"{residuals_cell(r, 'all')} | {early_cell(r, 'short')} | {model_cell(r, 'short')} | "
            f"{model_cell(r, 'all')} |"
        )
    return "\n".join(lines)


def touchdown_study_table(rows: list[dict]) -> str:
    """``experiments.touchdown_study``'s cells: the certificate's statistics with the planned and
    the modelled touchdown, and the verdicts beside the fixed filter's."""
    lines = [
        "| variant | dmax | alpha | unsafe / falls | residual mean mm, planned -> modelled | on "
        "re-timed steps | on the others | sd / sigma | delta / analytic | targets (mean/sd/gap): "
        "planned -> modelled | audit share | certified (modelled) | certified (fixed filter) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = float(r["analytic_sigma_mm"]), float(r["analytic_delta_mm"])

        def pair(key, fmt, scale=1.0, r=r):
            a, b = float(r[f"planned_{key}"]) / scale, float(r[f"modelled_{key}"]) / scale
            return f"{a:{fmt}} -> {b:{fmt}}"

        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['unsafe'])} / "
            f"{int(r['falls'])} | {pair('residual_mean_mm', '+.1f')} | "
            f"{pair('residual_mean_retimed_mm', '+.1f')} | {pair('residual_mean_fixed_mm', '+.1f')}"
            f" | {pair('residual_sd_mm', '.2f', s)} | {pair('delta_upper_mm', '.1f', d)} | "
            f"{_targets(r, 'planned')} -> {_targets(r, 'modelled')} | "
            f"{float(r['modelled_audit_below_c_share']):.3f} | "
            f"{float(r['modelled_bound_certified']):.3g} ({r['modelled_verdict_certified']}) | "
            f"{float(r['fixed_bound_certified']):.3g} ({r['fixed_verdict_certified']}) |"
        )
    return "\n".join(lines)


def angular_table(rows: list[dict]) -> str:
    """``experiments.angular_momentum``'s cells: the residual after the last decision and its part
    from the robot's angular momentum about the COM."""
    lines = [
        "| variant | dmax | alpha | trials | steps | residual mean mm | angular-momentum part | "
        "without it | sd -> without it | correlation |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"{int(r['steps'])} | {r['residual_mean_mm']:+.1f} | "
            f"{r['angular_part_mean_mm']:+.1f} | {r['without_mean_mm']:+.1f} | "
            f"{r['residual_sd_mm']:.1f} -> {r['without_sd_mm']:.1f} | {r['correlation']:.2f} |"
        )
    return "\n".join(lines)
