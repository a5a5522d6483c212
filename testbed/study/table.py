"""The comparison table a run prints at its end (``python -m testbed.run``): the verdicts first,
then the bounds.

``table(res)`` formats a run's ``results.json`` dict; nothing here computes a number.
"""

from __future__ import annotations

import math


def fmt(x, digits=4) -> str:
    """A float to ``digits`` significant digits ("n/a" for nan), anything else as ``str``: the
    summary table's number format."""
    if isinstance(x, float):
        if math.isnan(x):
            return "n/a"
        return f"{x:.{digits}g}"
    return str(x)


def _ci(x, ci, gap: str = "  ") -> str:
    """``x  [lo, hi]``, the way the table writes a rate with its interval."""
    return f"{fmt(x)}{gap}[{fmt(ci[0])}, {fmt(ci[1])}]"


def _m(key: str, res: dict) -> str:
    return fmt(res.get(key, math.nan))


def _verdict_line(v: dict | None) -> str:
    """``holds (bound 0.12; 3.4x the rate [1.2, 9.9])``, or what else the verdict says."""
    if v is None:
        return "not computed"
    text = f"{v['verdict']} (bound {fmt(v['bound'])}"
    if v["verdict"] == "holds" and v["tightness"] is not None:
        text += (
            f"; {fmt(v['tightness'], 3)}x the rate "
            f"[{fmt(v['tightness_low'], 3)}, {fmt(v['tightness_high'], 3)}]"
        )
    elif v["verdict"] == "untestable" and v["trials_to_test"] is not None:
        cost = f", {fmt(v['core_hours'], 3)} core-h" if v.get("core_hours") is not None else ""
        text += f"; needs {v['trials_to_test']} trials{cost}"
    return text + ")"


def table(res: dict) -> str:
    """The comparison table printed at the end of a run: the verdicts first."""
    lvl = f"{res['level']:.0%}"
    errors = f"  ({res['errors']} errors)" if res["errors"] else ""
    gap = res["filter_gap"]
    delta_mass = (
        f"(mass {fmt(res.get('delta_mass', math.nan), 2)} per {res.get('delta_scope', '-')} above)"
    )
    v = res["verdicts"]
    rows = [
        ("VERDICT (certified bound vs unsafe, falls competing)", _verdict_line(v["certified"])),
        ("  plug-in bound (heuristic)", _verdict_line(v["plugin"])),
        ("  analytic bound (reduced-order model)", _verdict_line(v["analytic"])),
        ("  certified bound vs unsafe or fell", res["verdict_falls_as_failures"]),
        (
            "trials / falls / diverged / unsafe",
            f"{res['trials']} / {res['falls']} / {res['diverged']} / {res['unsafe']}{errors}",
        ),
        (
            f"unsafe rate at K={res['K']}, falls competing ({lvl} Clopper-Pearson)",
            _ci(res["failure_rate"], res["failure_ci"]),
        ),
        (
            "  counting falls as failures",
            _ci(res["failure_rate_falls_as_failures"], res["failure_ci_falls_as_failures"]),
        ),
    ]
    cert = res.get("certificate")
    if cert:
        rows += [
            (
                f"certified bound ({cert['level']:.0%} joint confidence)",
                f"{fmt(cert['bound'])} = Freedman {fmt(cert['freedman'], 3)} + trial tail "
                f"{fmt(cert['trial_mass'], 3)} + state tail {fmt(cert['state_mass'], 3)}",
            ),
            (
                "  at delta / b* / deficit budget / sigma",
                f"{fmt(cert['delta'], 3)} / {fmt(cert['bias'], 3)} / {fmt(cert['deficit'], 3)} "
                f"/ {fmt(cert['sigma'], 3)} m; {cert['states']} audited states, "
                f"{cert['flagged_trials']} trials flagged"
                + (
                    f"; {cert['rule']} rule (the floor rule alone: "
                    f"{fmt(cert['floor_rule_bound'], 3)})"
                    if "floor_rule_bound" in cert
                    else ""
                )
                + (f"; {cert['reason']}" if cert["reason"] else "")
                + (
                    f"; >= {fmt(cert['floor'], 3)} by the design (trials x audited states), "
                    f">= {fmt(cert['any_audit'], 3)} by these trials with any audit"
                    if "any_audit" in cert
                    else ""
                ),
            ),
        ]
    rows += [
        ("residual steps", str(res["steps_recorded"])),
        (
            "  re-timed (footstep saturated, T_SSP not kept)",
            f"{fmt(res.get('retimed_fraction', math.nan), 2)} of the steps",
        ),
        (
            f"bias (mean residual), {lvl} lower bound",
            f"{fmt(res['bias_hat'])} m, {_m('bias_lower', res)} m",
        ),
        ("  c of the general condition (plug-in)", f"{fmt(res['c'])} m"),
        (
            f"delta: max seen, {lvl} upper bound",
            f"{fmt(res['delta_hat'])} m, {_m('delta_upper', res)} m {delta_mass}",
        ),
        (
            f"sigma: sample, {lvl} upper bound (BCa)",
            f"{fmt(res['sigma_hat'])} m, {_m('sigma_upper', res)} m",
        ),
        ("plug-in bound at K (heuristic)", fmt(res["bound_plugin"])),
        ("  with point estimates", fmt(res["bound_plugin_point"])),
        (
            "  also with the worst filter gap in c",
            f"{fmt(gap['bound_with_gap'])} (c = {fmt(gap['c_with_gap'])} m)",
        ),
        (
            "analytic bound at K (c = 0)",
            f"{fmt(res['bound_analytic'])} (delta {fmt(res['delta_analytic'])} m, "
            f"sigma {fmt(res['sigma_analytic'])} m)",
        ),
        (
            "reduced-order HLIP failure rate, same pushes",
            f"{fmt(res['reduced_failure_rate'])} (min h {fmt(res['reduced_min_h'])} m)",
        ),
    ]
    if "reduced_fresh_failure_rate" in res:
        rows.append(
            (
                f"  {res['reduced_fresh_trials']} fresh pushes",
                _ci(res["reduced_fresh_failure_rate"], res["reduced_fresh_ci"], gap=" "),
            )
        )
    rows.append(("full-body min h over all trials", f"{fmt(res['full_min_h'])} m"))
    a = res["audit"]
    if a.get("states", 0):
        rows.append(
            (
                f"audit: {a['states']} states x {a['pushes_per_state']} pushes",
                f"E[h'] < alpha h: {a['frac_mean_violated_point']:.0%} "
                f"(with confidence {a['frac_mean_violated']:.0%}); "
                f"with c: {a['frac_mean_violated_with_c_point']:.0%}",
            )
        )
        for name, chk in a["sigma_checks"].items():
            rows.append(
                (
                    f"  Var > sigma^2 ({name}, {chk['sigma']:.3g} m)",
                    f"{chk['frac_var_exceeded_point']:.0%} (with confidence "
                    f"{chk['frac_var_exceeded']:.0%})",
                )
            )
    width = max(len(r[0]) for r in rows)
    lines = [
        f"dmax {res['dmax']:g} m/s, alpha {res['alpha']:g}, K {res['K']}, seed {res['seed']}, "
        f"model {res['model']}"
        + ("" if res.get("hold_cop", True) else " (ankle strategy)")
        + (" (swing re-planned)" if res.get("swing_replan", False) else "")
        + (f" (swing reach {res['swing_reach']:g} m/s^2)" if res.get("swing_reach", 0) else "")
    ]
    lines += [f"  {name:<{width}}  {value}" for name, value in rows]
    lines.append("  (how each bound and verdict is made: docs/certified-bound.md)")
    return "\n".join(lines)
