"""Known-truth processes (testbed.reduced.processes) and the coverage study (experiments.coverage),
small version.

The full study (``python -m experiments.coverage``, results/coverage/) runs 200 replications of 200
trials per process and cell; here 20 replications of 100 trials of cell B of each process, against a
truth from 50,000 trials.
"""

import subprocess
import sys

import numpy as np
import pytest

from experiments import coverage
from testbed.reduced import model as reduced
from testbed.reduced.processes import HlipProcess, ProcessSpec
from testbed.runner.cli import cli_main
from testbed.sim.pushes import sample_push_images
from testbed.stats.binomial import clopper_pearson

LEVEL = 0.95


def _study(kind, cell):
    return next(i for i, (k, c, _) in enumerate(coverage.STUDIES) if (k, c) == (kind, cell))


@pytest.mark.parametrize("alpha,dmax", [(0.95, 0.5), (0.999, 1.2), (0.9, 0.05)])
def test_step_matches_reduced_simulate(alpha, dmax):
    """Same disturbances => the same h paths as testbed.reduced.model.simulate, to 1e-12."""
    proc = HlipProcess(ProcessSpec("exact", alpha, dmax))
    n = 300
    d = sample_push_images(np.random.default_rng(7), dmax, (n, proc.K), proc.lam, proc.t_ssp)
    traj = proc.run(n, disturbances=d)
    ref = reduced.simulate(proc.scenario, alpha, dmax, n, disturbances=d, n_paths=n)
    assert np.max(np.abs(traj.h - ref.h)) < 1e-12
    assert int(traj.unsafe.sum()) == int(ref.failures[-1])
    np.testing.assert_allclose(
        traj.states[:, 0:2].transpose(2, 0, 1), ref.paths, rtol=0, atol=1e-12
    )


def test_audit_resimulates_with_the_same_step():
    """Audited states: drawn from 1..K-1 without replacement, none at or after the stop, samples =
    step()."""
    proc = HlipProcess(coverage.STUDIES[_study("biased", "B")][2])
    traj = proc.run(60, np.random.default_rng(1))
    audit = proc.audit(traj, 20, 8, np.random.default_rng(2), np.random.default_rng(3))
    assert audit.draws == 20 and audit.samples.shape == (audit.trial.size, 8)
    # Recover k of each audited state from h_now (states are distinct in h along a trial).
    for i in np.unique(audit.trial)[:5]:
        rows = np.flatnonzero(audit.trial == i)
        ks = [int(np.flatnonzero(traj.h[i] == h)[0]) for h in audit.h_now[rows]]
        assert len(set(ks)) == len(ks) and all(1 <= k < traj.stop[i] for k in ks)
    # Re-simulating one audited state by hand with the audit's own push stream gives its samples.
    rng_p = np.random.default_rng(3)
    first = audit.trial[0]
    k0 = int(np.flatnonzero(traj.h[first] == audit.h_now[0])[0])
    d = proc.sample(rng_p, (audit.trial.size * 8,))[:8]
    x = np.repeat(traj.states[k0][:, [first]], 8, axis=1)
    np.testing.assert_array_equal(proc.h(proc.step(x, d)), audit.samples[0])
    if hasattr(audit, "h_hat"):
        np.testing.assert_allclose(
            audit.h_hat[0], proc.h_hat(traj.states[k0][:, [first]])[0], atol=1e-12
        )


def test_variants_do_what_they_say():
    """The bias lowers E h(x_{k+1}) by ~b below the threshold only; the heavy tail scales a share q
    of pushes."""
    spec = coverage.STUDIES[_study("biased", "B")][2]
    biased, exact = HlipProcess(spec), HlipProcess(ProcessSpec("exact", spec.alpha, spec.dmax))
    traj = exact.run(200, np.random.default_rng(4))
    x = traj.states[30]
    zero = np.zeros((x.shape[1], 4))
    drop = exact.h(exact.step(x, zero)) - biased.h(biased.step(x, zero))
    below = exact.h(x) < spec.bias_below
    np.testing.assert_allclose(drop[below], spec.bias, atol=1e-12)
    np.testing.assert_array_equal(drop[~below], 0.0)
    heavy = HlipProcess(ProcessSpec("heavy", 0.999, 0.05, heavy_prob=0.1, heavy_scale=10.0))
    d = heavy.sample(np.random.default_rng(5), (20000,))
    big = (
        np.hypot(d[:, 2], d[:, 3])
        > np.hypot(
            *sample_push_images(np.random.default_rng(6), 0.05, (200000,), heavy.lam, heavy.t_ssp)[
                :, 2:
            ].T
        ).max()
    )
    assert 0.08 < big.mean() < 0.1  # scaled pushes beyond the nominal support: ~q (most of the 0.1)


@pytest.fixture(scope="module")
def small_study():
    """Cell B of each process: 20 replications of 100 trials, truth from 50,000 trials."""
    out = {}
    for kind in ("exact", "biased", "heavy"):
        i = _study(kind, "B")
        summary, rows = coverage.run_study(
            i, reps=20, trials=100, draws=74, pushes=16, truth_trials=50_000
        )
        out[kind] = (summary, rows)
    return out


@pytest.mark.parametrize("kind", ["exact", "biased", "heavy"])
def test_certified_bound_covers(small_study, kind):
    """No evidence of undercoverage: the Clopper-Pearson upper limit of the coverage is >= level.

    Stronger, as the full study shows with a wide margin (certified >= 0.1 in every replication of
    cell B, truths <= 0.06): every replication's bound is above the truth's upper confidence limit.
    """
    summary, rows = small_study[kind]
    bounds = np.array([r["certified"] for r in rows])
    ok = int(np.sum(bounds >= summary["truth"]))
    assert clopper_pearson(ok, len(rows), LEVEL)[1] >= LEVEL
    assert np.all(bounds >= summary["truth_high"])
    parts = np.array([[r["freedman"], r["trial_mass"], r["state_mass"]] for r in rows])
    assert np.all(parts >= 0) and np.all(bounds <= 1.0)


def test_plugin_undercovers_under_bias(small_study):
    """The plug-in bound misses the biased process's truth (the full study: coverage 0 of 200 in
    cell B)."""
    summary, rows = small_study["biased"]
    assert 0.02 < summary["truth"] < 0.1  # the bias raised the truth from ~0 to ~0.05
    plug = np.array([r["plugin"] for r in rows])
    ok = int(np.sum(plug >= summary["truth"]))
    assert clopper_pearson(ok, len(rows), LEVEL)[1] < LEVEL
    # Reported for the heavy-tailed process (no assertion: its coverage depends on how many scaled
    # pushes a replication happens to see).
    heavy, _ = small_study["heavy"]
    print(
        f"plug-in coverage: biased {summary['cov_plugin']:.2f}, heavy {heavy['cov_plugin']:.2f}, "
        f"exact {small_study['exact'][0]['cov_plugin']:.2f}"
    )


def test_outputs_written(small_study, tmp_path):
    summaries = [s for s, _ in small_study.values()]
    reps = [r for _, rows in small_study.values() for r in rows]
    meta = {
        "reps": 20,
        "trials": 100,
        "audit_states": 74,
        "audit_pushes": 16,
        "truth_trials": 50_000,
        "level": LEVEL,
        "wall_seconds": 0.0,
    }
    paths = coverage.write_outputs(tmp_path, summaries, reps, meta)
    assert all(p.exists() and p.stat().st_size > 0 for p in paths)
    text = (tmp_path / "report.md").read_text()
    assert text.index("| process | cell | truth") < text.index("## Findings")
    assert len((tmp_path / "coverage.csv").read_text().strip().splitlines()) == 1 + len(summaries)
    assert not list(tmp_path.glob(".*.tmp*"))
    # --report-only redraws the same report from the files.
    with pytest.raises(SystemExit) as exc:
        cli_main(coverage.main, ["--report-only", "--out", str(tmp_path)])
    assert exc.value.code == 0
    assert (tmp_path / "report.md").read_text().split("## Findings")[1] == text.split(
        "## Findings"
    )[1]


@pytest.mark.parametrize(
    "argv,name",
    [
        (["--reps", "0"], "reps"),
        (["--reps", "x"], "reps"),
        (["--trials", "1"], "trials"),
        (["--audit-states", "75"], "audit-states"),
        (["--audit-states", "0"], "audit-states"),
        (["--audit-pushes", "4"], "audit-pushes"),
        (["--truth-trials", "1.5"], "truth-trials"),
        (["--only", "nonsense"], "--only"),
    ],
)
def test_cli_bad_input_exits_2(argv, name, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        cli_main(coverage.main, argv + ["--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and name in err[0]


def test_cli_bad_input_subprocess(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "experiments.coverage", "--reps", "-3", "--out", str(tmp_path)],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "reps" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.slow
def test_cli_quick_end_to_end(tmp_path):
    """``--quick`` on two studies through the CLI: the four result files, atomically written."""
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.coverage",
            "--quick",
            "--no-scan",
            "--only",
            "exact:B,biased:B",
            "--out",
            str(tmp_path),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    for name in ("coverage.csv", "coverage.png", "report.md", "replications.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert "## Findings" in (tmp_path / "report.md").read_text()
