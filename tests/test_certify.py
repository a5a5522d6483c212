"""The certified bound (testbed.stats.certify) on processes where the truth is known."""

import numpy as np
import pytest

from testbed.stats.certify import AuditData, certify
from testbed.stats.deficits import credit_terms, deficit_sums, max_drops
from testbed.stats.floors import any_audit_floor, certified_floor
from testbed.study.certificate_inputs import audit_data


def stopped(H: np.ndarray) -> list[np.ndarray]:
    """Each row of ``H`` (h_0 .. h_K) cut at its first h < 0."""
    paths = []
    for h in H:
        neg = np.flatnonzero(h < 0)
        paths.append(h[: neg[0] + 1] if neg.size else h)
    return paths


def ar_runs(rng, n, K, alpha, h0, s, S, N, bias=0.0, below=0.0):
    """``h_{k+1} = alpha h_k - bias 1{h_k < below} + U(-s, s)``: E[h'|h] = alpha h exactly where
    ``h >= below`` (the paper's Fig. 3 process), stopped at the first h < 0, with S audited states
    per trial (drawn from 1..K-1 without replacement, independently of the noise) under N fresh
    draws."""
    x = np.full(n, float(h0))
    H = np.empty((n, K + 1))
    H[:, 0] = h0
    ks = np.array([rng.choice(np.arange(1, K), size=S, replace=False) for _ in range(n)])
    alive = np.ones(n, bool)
    at, ah, ay = [], [], []
    for k in range(K):
        sel = np.nonzero(alive & (ks == k).any(axis=1))[0] if k >= 1 else np.zeros(0, int)
        if sel.size:
            xs = x[sel]
            ay.append(
                alpha * xs[:, None]
                - bias * (xs[:, None] < below)
                + rng.uniform(-s, s, (sel.size, N))
            )
            at.append(sel)
            ah.append(xs)
        x = np.where(alive, alpha * x - bias * (x < below) + rng.uniform(-s, s, n), x)
        H[:, k + 1] = x
        alive &= x >= 0
    paths = stopped(H)
    gaps = [np.zeros(len(p) - 1) for p in paths]  # the model h_hat = alpha h (blind to the bias)
    ah = np.concatenate(ah)
    audit = AuditData(np.concatenate(at), ah, alpha * ah, np.concatenate(ay), S)
    return paths, gaps, audit


def truth(rng, n, K, alpha, h0, s, bias=0.0, below=0.0):
    x, unsafe = np.full(n, float(h0)), np.zeros(n, bool)
    for _ in range(K):
        x = alpha * x - bias * (x < below) + rng.uniform(-s, s, n)
        unsafe |= x < 0
    return unsafe.mean()


CASE = dict(K=20, alpha=0.99, h0=6.0, s=1.0)


@pytest.mark.parametrize("bias", [0.0, 0.3])
def test_certified_bound_covers_the_truth(bias):
    rng = np.random.default_rng(7)
    p = truth(rng, 400_000, **CASE, bias=bias, below=3.0)  # 0.027 (exact), 0.13 (biased); se < 6e-4
    bounds = []
    for _ in range(8):
        paths, gaps, audit = ar_runs(rng, 400, **CASE, S=CASE["K"] - 1, N=256, bias=bias, below=3.0)
        cert = certify(
            paths,
            gaps,
            CASE["alpha"] * CASE["h0"],
            audit,
            alpha=CASE["alpha"],
            K=CASE["K"],
            delta_ref=CASE["s"],
            sigma_ref=CASE["s"] / np.sqrt(3),
        )
        assert (
            cert.freedman + cert.trial_mass + cert.state_mass
            == pytest.approx(min(cert.bound, 10), abs=1e-12)
            or cert.bound == 1.0
        )
        bounds.append(cert.bound)
    assert (
        min(bounds) >= p
    )  # 8 of 8 cover (the construction is conservative; a miss would be a bug)
    if bias == 0.0:
        assert np.median(bounds) < 1.0  # and it says something: informative on the exact process


def test_biased_states_are_flagged_and_paid_for():
    rng = np.random.default_rng(3)
    paths, gaps, audit = ar_runs(rng, 300, **CASE, S=CASE["K"] - 1, N=256, bias=0.6, below=4.0)
    cert = certify(
        paths,
        gaps,
        CASE["alpha"] * CASE["h0"],
        audit,
        alpha=CASE["alpha"],
        K=CASE["K"],
        delta_ref=CASE["s"],
        sigma_ref=CASE["s"] / np.sqrt(3),
    )
    # The bias (0.6 = 1.04 sigma) must either be covered by the chosen b* or paid as flagged trials.
    assert cert.bias >= 0.6 or cert.flagged_trials > 0


def test_no_audit_or_too_few_trials_is_vacuous_with_a_reason():
    rng = np.random.default_rng(0)
    paths, gaps, audit = ar_runs(rng, 50, **CASE, S=3, N=16)
    cert = certify(paths, gaps, 5.94, None, alpha=0.99, K=CASE["K"], delta_ref=1.0, sigma_ref=0.577)
    assert cert.bound == 1.0 and "no audited states" in cert.reason
    few = audit.trial < 4
    small = AuditData(audit.trial[few], audit.h_now[few], audit.h_hat[few], audit.samples[few], 3)
    cert = certify(
        paths[:4], gaps[:4], 5.94, small, alpha=0.99, K=CASE["K"], delta_ref=1.0, sigma_ref=0.577
    )
    assert cert.bound == 1.0 and "fewer than 5 trials" in cert.reason
    with pytest.raises(ValueError):
        certify(paths, gaps, 5.94, audit, alpha=0.99, K=CASE["K"], delta_ref=0.0, sigma_ref=0.577)
    with pytest.raises(ValueError, match="rules"):
        certify(paths, gaps, 5.94, audit, alpha=0.99, K=CASE["K"], delta_ref=1.0, sigma_ref=0.577,
                rules=("floor", "bogus"))  # fmt: skip


def test_drops_and_deficit_sums_closed_forms():
    paths = [np.array([1.0, 0.5, 0.8, -0.1]), np.array([1.0])]
    assert np.allclose(max_drops(paths, 0.9), [max(0.9 - 0.5, 0.45 - 0.8, 0.72 + 0.1), -np.inf])
    gaps = [np.array([0.2, -0.1, 0.0])]
    got = deficit_sums(gaps, 0.5, 3, np.array([0.0, 0.1]))
    # steps k = 0, 1, 2 weigh alpha^(K-1-k) = 0.25, 0.5, 1
    assert np.allclose(got[:, 0], [0.5 * 0.1, 0.5 * 0.2 + 1.0 * 0.1])


def test_credit_terms_closed_forms():
    """c = max(b - gap, -(delta + (1 - a) h)), e = a h - c - h', summed and maxed per trial."""
    a, K, delta, b = 0.5, 3, 0.2, 0.05
    h, gap = np.array([1.0, 0.6, 0.9, 0.1]), np.array([0.1, 0.8, -0.3])
    c = np.maximum(b - gap, -(delta + (1 - a) * h[:3]))
    assert np.allclose(c, [-0.05, -0.5, 0.35])  # the middle credit, 0.75, capped at 0.2 + 0.3
    sums, inc = credit_terms([h, h[:1]], [gap, np.zeros(0)], a, K, [delta], [b])
    assert sums[0, 0, 0] == pytest.approx(float(c @ [0.25, 0.5, 1.0]))
    assert inc[0, 0, 0] == pytest.approx(float(np.max(a * h[:3] - c - h[1:])))
    assert sums[0, 0, 1] == 0.0 and inc[0, 0, 1] == -np.inf  # a path of one state
    # the residual form of the increment: min(h_hat - b - h', delta + h - h')
    h_hat = gap + a * h[:3]
    assert np.allclose(a * h[:3] - c - h[1:], np.minimum(h_hat - b - h[1:], delta + h[:3] - h[1:]))
    # a step ending in a fall (h' = h) stays within delta whatever its margin
    _, inc = credit_terms([np.array([0.4, 0.4])], [np.array([50.0])], a, K, [delta], [0.0, b])
    assert np.all(inc <= delta + 1e-12)  # = delta up to rounding
    # no margin: an infinite deficit
    sums, _ = credit_terms([h[:2]], [np.array([-np.inf])], a, K, [delta], [b])
    assert sums[0, 0, 0] == np.inf


def alternating_runs(rng, n, K, alpha, h0, s, mu, S, N):
    """``h_{k+1} = alpha h_k + mu (-1)^k + U(-s, s)`` and its exact model (``gap_k = mu (-1)^k``):
    a margin of mu at even steps that the odd steps spend. Stopped at the first h < 0; S audited
    states per trial under N fresh draws."""
    sign = (-1.0) ** np.arange(K)
    x, H = np.full(n, float(h0)), np.empty((n, K + 1))
    H[:, 0] = h0
    ks = np.array([rng.choice(np.arange(1, K), size=S, replace=False) for _ in range(n)])
    alive = np.ones(n, bool)
    at, ah, ay, am = [], [], [], []
    for k in range(K):
        sel = np.nonzero(alive & (ks == k).any(axis=1))[0] if k >= 1 else np.zeros(0, int)
        if sel.size:
            mean = alpha * x[sel] + mu * sign[k]
            ay.append(mean[:, None] + rng.uniform(-s, s, (sel.size, N)))
            at.append(sel), ah.append(x[sel]), am.append(mean)
        x = np.where(alive, alpha * x + mu * sign[k] + rng.uniform(-s, s, n), x)
        H[:, k + 1] = x
        alive &= x >= 0
    paths = stopped(H)
    gaps = [mu * sign[: len(p) - 1] for p in paths]
    audit = AuditData(
        np.concatenate(at), np.concatenate(ah), np.concatenate(am), np.concatenate(ay), S
    )
    return paths, gaps, audit


def test_the_credit_rule_certifies_margins_spent_later_and_covers_the_truth():
    """Margins of +-1 alternate: the floor rule pays every odd step's 1 (about 10 x 1 = 10 of a
    budget alpha^K h_0 = 8.2, so every safe trial exceeds its largest budget and that rule is
    vacuous); the credit rule lets the even steps' margin pay for it. The certificate must then
    be informative (0.42-0.51 over these four replications, the per-state audit's b* = 0.14 paid
    at every step), choose the credit rule, and cover the Monte-Carlo truth (about 3e-4)."""
    K, alpha, h0, s, mu = 20, 0.99, 10.0, 1.0, 1.0
    rng = np.random.default_rng(21)
    x, unsafe = np.full(400_000, h0), np.zeros(400_000, bool)
    for k in range(K):
        x = alpha * x + mu * (-1.0) ** k + rng.uniform(-s, s, x.size)
        unsafe |= x < 0
    truth = unsafe.mean()
    kw = dict(alpha=alpha, K=K, delta_ref=s, sigma_ref=s / np.sqrt(3))
    for _ in range(4):
        paths, gaps, audit = alternating_runs(rng, 400, K, alpha, h0, s, mu, S=K - 1, N=256)
        floor_sums = deficit_sums(gaps, alpha, K, np.array([0.0]))[0]
        whole = np.array([len(p) == K + 1 for p in paths])  # the trials that stay safe
        assert whole.mean() > 0.9 and np.all(floor_sums[whole] > alpha**K * h0 * 0.95)
        cert = certify(paths, gaps, alpha * h0 + mu, audit, **kw)
        assert cert.rule == "credit" and cert.bound < 0.6
        assert certify(paths, gaps, alpha * h0 + mu, audit, **kw, rules=("floor",)).bound == 1.0
        assert cert.bound >= truth
        assert 0 < any_audit_floor(paths, gaps, **kw) <= cert.bound


def test_a_rare_large_jump_is_paid_in_the_trial_mass():
    rng = np.random.default_rng(5)
    paths, gaps, audit = ar_runs(rng, 400, **CASE, S=CASE["K"] - 1, N=256)
    base = certify(
        paths, gaps, 5.94, audit, alpha=0.99, K=CASE["K"], delta_ref=1.0, sigma_ref=0.577
    )
    jumped = [p.copy() for p in paths]
    for p in jumped[:40]:  # 10% of the trials drop by 30 at step 2 (beyond every delta of the grid)
        p[2] = 0.99 * p[1] - 30.0
        p.resize(3, refcheck=False)  # and stop there: unsafe
    cert = certify(
        jumped,
        [g[: len(p) - 1] for g, p in zip(gaps, jumped)],
        5.94,
        audit,
        alpha=0.99,
        K=CASE["K"],
        delta_ref=1.0,
        sigma_ref=0.577,
    )
    assert base.bound < 1.0 and cert.exceeding_trials >= 40 and cert.trial_mass >= 0.1
    assert cert.bound > base.bound


def test_audit_data_from_records_keeps_falls_and_flags_unaudited_states():
    h = np.linspace(0.9, 0.5, 6)  # x_0 .. x_5
    base = {"first_unsafe": None, "h": h, "audit_draws": [2, 4]}
    fell = {
        "k": 2,
        "h_k": h[2],
        "h_hat": h[3],
        "samples": [0.7, float("nan"), 0.71, 0.69, 0.7],
        "outcomes": ["ok", "fall", "ok", "ok", "ok"],
    }
    records = [
        {**base, "audit": [fell, {**fell, "k": 4}]},  # both drawn states audited
        {**base, "audit": [fell]},  # state 4 visited, never re-simulated: flagged
        {
            **base,
            "h": h[:3],
            "audit": [fell],
        },  # the walk ended during step 2: state 4 never visited
        {**base, "first_unsafe": 2, "h": h - 0.8, "audit": []},  # unsafe at 2: both draws stopped
    ]
    a = audit_data(records, 2)
    assert list(a.missing) == [False, True, False, False]
    assert list(a.trial) == [0, 0, 1, 2] and a.samples[0, 1] == h[2]  # a fallen push keeps h(x_k)
    assert list(a.k) == [2, 4, 2, 2] and not a.walked.any()  # each state's index; all had a fall
    walked = {**fell, "samples": [0.7, 0.72, 0.71, 0.69, 0.7], "outcomes": ["ok"] * 5}
    b = audit_data([{**base, "audit": [walked, fell | {"k": 4}]}], 2)
    assert list(b.k) == [2, 4] and list(b.walked) == [True, False]
    assert (
        audit_data([{k: v for k, v in r.items() if k != "audit_draws"} for r in records], 2) is None
    )


@pytest.mark.parametrize("S", [1, 3, CASE["K"] - 1])
def test_the_design_floor_is_reached_by_perfect_data_and_never_undercut(S):
    """`certified_floor`: with a small noise (no drop near delta, every state confirmed) the trial
    and state masses are exactly the floor; with the biased process the bound stays above it."""
    n, K = 300, CASE["K"]
    rng = np.random.default_rng(11)
    paths, gaps, audit = ar_runs(rng, n, K, 0.99, 6.0, 0.05, S=S, N=64)
    cert = certify(paths, gaps, 5.94, audit, alpha=0.99, K=K, delta_ref=1.0, sigma_ref=0.577)
    assert cert.exceeding_trials == 0 and cert.flagged_trials == 0
    floor = certified_floor(n, S, K)
    assert cert.trial_mass + cert.state_mass == pytest.approx(floor, rel=1e-12)
    assert cert.bound >= floor
    paths, gaps, audit = ar_runs(rng, n, **CASE, S=S, N=16, bias=0.6, below=4.0)
    cert = certify(paths, gaps, 5.94, audit, alpha=0.99, K=K, delta_ref=1.0, sigma_ref=0.577)
    assert cert.bound >= floor


def test_the_design_floor_closed_form_and_limits():
    """0 of n at one-sided share b: 1 - b^(1/n); no audit: 1; K = 1: no state term."""
    b_t, b_s = 0.6 * 0.05 / (2 * 11 * 12 * 20), 0.3 * 0.05 / (12 * 11)  # 2 deficit rules
    want = (1 - b_t ** (1 / 500)) + (74 / (10 * 0.9)) * (1 - b_s ** (1 / 500))
    assert certified_floor(500, 10, 75) == pytest.approx(want, rel=1e-9)
    assert certified_floor(500, 0, 75) == 1.0
    assert certified_floor(500, 1, 75) == 1.0  # the transfer study's design: vacuous by design
    assert certified_floor(500, 3, 1) == pytest.approx(1 - b_t ** (1 / 500), rel=1e-9)
    assert certified_floor(10**6, 74, 75) < 1e-4
    with pytest.raises(ValueError):
        certified_floor(1, 5, 75)


@pytest.mark.parametrize("bias", [0.0, 0.3])
def test_no_audit_certifies_below_the_any_audit_floor(bias):
    """`any_audit_floor` is a lower bound of the certificate whatever the audit (S states of N
    pushes, fully audited included), and it reads only the paths and the margins."""
    rng = np.random.default_rng(5)
    for S, N in [(1, 16), (5, 64), (CASE["K"] - 1, 256)]:
        paths, gaps, audit = ar_runs(rng, 400, **CASE, S=S, N=N, bias=bias, below=3.0)
        kw = dict(
            alpha=CASE["alpha"], K=CASE["K"], delta_ref=CASE["s"], sigma_ref=CASE["s"] / 3**0.5
        )
        floor = any_audit_floor(paths, gaps, **kw)
        cert = certify(paths, gaps, CASE["alpha"] * CASE["h0"], audit, **kw)
        assert 0 < floor <= cert.bound


def test_the_any_audit_floor_pays_the_observed_drops_and_deficits():
    """Every trial drops by more than the largest delta of the grid: the trial mass is ~1 whatever
    the audit. Margins of -1 at every step: the deficit sum exceeds every budget."""
    n, K = 200, CASE["K"]
    kw = dict(alpha=0.99, K=K, delta_ref=0.01, sigma_ref=0.01)
    paths = [
        np.r_[6.0, 5.0, np.full(K - 1, 5.0)] for _ in range(n)
    ]  # a drop of 0.94 = 94 delta_ref
    assert any_audit_floor(paths, [np.zeros(K)] * n, **kw) == 1.0
    flat = [np.full(K + 1, 6.0) for _ in range(n)]
    assert any_audit_floor(flat, [np.full(K, -1.0)] * n, **kw) == 1.0
    assert any_audit_floor(flat, [np.full(K, 1.0)] * n, **kw) < 0.2  # no drop, margins: small
