"""The validation CLI without simulation: bad input, help, the audit defaults, ``--risk``, and the
table printed from hand-made records (end to end: tests/test_run.py)."""

import dataclasses
import math
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed.run import alpha_for_risk, main
from testbed.runner.cli import cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.stats import bounds
from testbed.study.compare import aggregate
from testbed.study.run_options import parse_args, resume_command
from testbed.study.scenario import SCENARIO
from testbed.study.table import table
from testbed.study.trial import TrialConfig

ROOT = Path(__file__).resolve().parents[1]


def _cli(args):
    return subprocess.run(
        [sys.executable, "-m", "testbed.run", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _usage(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv)
    err = capsys.readouterr().err.strip()
    return exc.value.code, err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--dmax", "-0.1"], "dmax must be > 0"),
        (["--dmax", "0"], "dmax must be > 0"),
        (["--dmax", "nan"], "dmax must be finite"),
        (["--dmax", "abc"], "dmax must be a number"),
        (["--alpha", "0"], "alpha must be in (0, 1]"),
        (["--alpha", "1.5"], "alpha must be in (0, 1]"),
        (["--alpha", "nan"], "alpha must be finite"),
        (["--risk", "1.2"], "risk must be in (0, 1)"),
        (["--alpha", "0.9", "--risk", "0.1"], "not both"),
        (["--trials", "0"], "trials must be >= 1"),
        (["--trials", "2.5"], "trials must be an integer"),
        (["--steps", "0"], "steps must be >= 1"),
        (["--workers", "0"], "workers must be >= 1"),
        (["--model", "giant"], "unknown model 'giant'"),
        (["--resume"], "--resume needs --out"),
        (["--timing-aware", "--robust-timing"], "--timing-aware replaces the timing arms"),
        (["--timing-aware", "--safe-timing"], "--timing-aware replaces the timing arms"),
        (["--timing-phase", "0.2"], "--timing-phase goes with --timing-aware"),
        (["--timing-aware", "--timing-phase", "0.3"], "timing-phase must be in [0, 0.28]"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(argv, message, capsys):
    code, err = _usage(argv + ["--no-video"], capsys)
    assert code == 2 and err.startswith("error: ") and message in err and "\n" not in err


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, err = _usage(["--out", str(blocker / "sub"), "--no-video"], capsys)
    assert code == 2 and "cannot write to output folder" in err and "\n" not in err


def test_risk_picks_the_least_conservative_alpha():
    alpha = alpha_for_risk(0.01, 0.1, 75)
    an = analytic_delta_sigma(0.1, SCENARIO.hlip.lam, SCENARIO.hlip.t_ssp)
    h0 = math.hypot(1.5, 1.0) - SCENARIO.obstacle_radius
    assert bounds.freedman_bound(h0, 75, an.delta, an.sigma, alpha=alpha) == pytest.approx(
        0.01, rel=1e-6
    )
    assert bounds.freedman_bound(h0, 75, an.delta, an.sigma, alpha=alpha * 0.999) > 0.01


def test_help_explains_units():
    res = _cli(["--help"])
    assert res.returncode == 0
    for text in (
        "m/s",
        "--risk",
        "--resume",
        "--model",
        "--video-failures",
        "--workers",
        "--no-video",
    ):
        assert text in res.stdout


def test_cli_audit_defaults_are_trialconfigs_and_no_mujoco_before_configure_gl():
    # The CLI takes its audit defaults from TrialConfig (one source of truth); importing testbed.run
    # (and with it testbed.study.trial) must not import mujoco, which fixes its GL backend at
    # import: configure_gl first.
    code = (
        "import sys; from testbed.study.run_options import parse_args; from testbed.study.trial "
        "import TrialConfig; a = parse_args(['--dmax', '0.1']); c = TrialConfig(); assert "
        "(int(a.audit_states), int(a.audit_pushes)) == (c.audit_states, c.audit_pushes) == (5, "
        "16); assert 'mujoco' not in sys.modules and 'dm_control' not in sys.modules, 'mujoco "
        "imported'"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr


def test_table_and_results_of_synthetic_records():
    """Aggregation and the printed table on hand-made records (no simulation)."""
    K = 5
    rng = np.random.default_rng(0)
    recs = []
    for i in range(6):
        h = 0.88856 - 0.2 * np.arange(K + 1) * (i == 0)  # trial 0 ends unsafe at k = 5
        recs.append(
            {
                "trial": i,
                "outcome": "unsafe" if i == 0 else ("fall" if i == 1 else "safe"),
                "walk_outcome": "fall" if i == 1 else "ok",
                "first_unsafe": 5 if i == 0 else None,
                "steps_completed": K,
                "h0": 0.88856,
                "h": h,
                "residual": rng.normal(0, 0.01, K),
                "h_hat": h[1:],
                "filter_gap": np.zeros(K),
                "filter_active": np.ones(K, bool),
                "filter_slack": np.zeros(K),
                "push_image": rng.uniform(-0.01, 0.01, (K, 4)),
                "audit": [],
                "wall_seconds": 1.0,
                "sim_seconds": 2.0,
            }
        )
    res = aggregate(recs, TrialConfig(dmax=0.1, steps=K), seed=0, reduced_trials=100)["results"]
    assert res["unsafe"] == 1 and res["falls"] == 1 and res["failure_rate"] == pytest.approx(1 / 6)
    text = table(res)
    assert text.splitlines()[1].lstrip().startswith("VERDICT") and "Clopper-Pearson" in text
    # No audit_draws in these records: the certificate cannot be computed, and says so.
    assert res["bound_certified"] == 1.0 and "no audited states" in res["certificate"]["reason"]
    assert res["verdict"] == "vacuous" and res["verdicts"]["certified"]["verdict"] == "vacuous"
    # 1 unsafe of 6 against an analytic bound of ~1e-30 at K = 5: a known violation is "violated"
    assert res["bound_analytic"] < 1e-6 and res["verdicts"]["analytic"]["verdict"] == "violated"


@pytest.mark.parametrize(
    "changed",
    [
        {},
        dict(dmax=0.3, alpha=0.99, steps=12, model="heavy", audit_states=2, audit_pushes=7),
        dict(robust_timing=True, safe_timing=True, audit_states=0),
        dict(timing_aware=True, timing_phase=0.2),
        dict(hold_cop=False, model="light"),
        dict(hold_cop=False, swing_replan=True),
        dict(timing_aware=True, timing_predicted=True, timing_filtration="final"),
        dict(timing_aware=True, timing_predicted=True, timing_filtration="touchdown"),
        dict(
            timing_aware=True,
            timing_predicted=True,
            timing_redecide="compensate",
            timing_filtration="final",
        ),
        dict(timing_aware=True, timing_state="alip"),
        dict(timing_aware=True, timing_state="alip_model"),
    ],
)
def test_the_resume_hint_parses_back_to_the_runs_options(changed):

    config = TrialConfig(**changed)
    argv = shlex.split(resume_command(config, 5, Path("runs/x"), 40))
    assert argv[:3] == ["python", "-m", "testbed.run"]
    args = parse_args(argv[3:])
    assert (int(args.seed), int(args.trials), args.resume, args.out) == (5, 40, True, "runs/x")
    settable = [f.name for f in dataclasses.fields(config) if hasattr(args, f.name)]
    assert set(settable) == set(dataclasses.asdict(config)) - {"hold_cop"}  # set by --ankle
    assert args.ankle == (not config.hold_cop)
    for name in settable:
        value = getattr(config, name)
        assert type(value)(getattr(args, name)) == value, name
