from __future__ import annotations

import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, Proxy, ReactivePolicy, exact_value, rollouts
from scarce.estimators import log_mixture_denominator
from scarce.policies.likelihood import encode, log_likelihood_matrix
from tests.naive import naive_dr, naive_evaluate


def make_data(
    policy: FiniteStateController,
    n_policies: int,
    per_policy: int,
    horizon: int,
    seed: int,
    env_name: str = "load-unload",
) -> tuple[list[np.ndarray], scarce.Experience]:
    env = scarce.make(env_name, horizon=horizon)
    rng = np.random.default_rng(seed)
    thetas, parts = [], []
    for _ in range(n_policies):
        th = policy.random_params(rng)
        parts.append(rollouts(env, policy, th, per_policy, rng))
        thetas += [th] * per_policy
    return thetas, scarce.Experience.concatenate(parts)


POLICIES = [
    ReactivePolicy(5, 2),
    ReactivePolicy(5, 2, floor=0.3),
    FiniteStateController(5, 2, 1),
    FiniteStateController(5, 2, 2),
    FiniteStateController(5, 2, 2, floor=0.2, memory="observed"),
    FiniteStateController(5, 2, 3, floor=0.1),
    FiniteStateController(5, 2, 3, memory="observed"),
]


@pytest.mark.parametrize("policy", POLICIES, ids=lambda p: f"{p.spec}-{p.memory}-{p.floor}")
@pytest.mark.parametrize("estimator", ["is", "wis", "pdis", "pdwis", "pdwis-floor"])
def test_evaluate_matches_the_papers_naive_routine(
    policy: FiniteStateController, estimator: str
) -> None:
    horizon = 4 if policy.n_memory < 3 else 3
    n_pol, per = (6, 3) if estimator in ("is", "wis") else (4, 2)
    thetas, exp = make_data(policy, n_pol, per, horizon, seed=policy.n_memory * 7 + len(estimator))
    proxy = Proxy(policy, estimator)
    for th, ep in zip(thetas, exp, strict=True):
        proxy.add(th, ep)
    data = [(th, ep.ret, ep) for th, ep in zip(thetas, exp, strict=True)]
    rng = np.random.default_rng(99)
    for target in (policy.random_params(rng), thetas[0]):
        est = proxy.evaluate(target)
        value, grad = naive_evaluate(policy, data, target, estimator)
        assert est.n == len(data)
        np.testing.assert_allclose(est.value, value, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(est.gradient, grad, rtol=1e-9, atol=1e-12 * max(1, abs(value)))


def test_rewarding_data_is_checked_too() -> None:
    # With horizon 4 on load-unload returns are mostly 0; check on the bandit too.
    policy = ReactivePolicy(1, 2, floor=0.2)
    thetas, exp = make_data(policy, 20, 2, 1, seed=5, env_name="bandit-ht")
    proxy = Proxy(policy)
    proxy.extend(np.array(thetas), exp)
    data = [(th, ep.ret, ep) for th, ep in zip(thetas, exp, strict=True)]
    target = policy.params(np.array([[0.8, 0.2]]))
    est = proxy.evaluate(target)
    value, grad = naive_evaluate(policy, data, target, "wis")
    assert np.ptp(exp.returns) > 0
    np.testing.assert_allclose([est.value, *est.gradient], [value, *grad], rtol=1e-9)


def three_policies(n_obs: int, n_act: int) -> pytest.MarkDecorator:
    """Parametrize ``policy``: reactive with a floor, FSC-2, FSC-3 with a floor."""
    return pytest.mark.parametrize(
        "policy",
        [
            ReactivePolicy(n_obs, n_act, floor=0.1),
            FiniteStateController(n_obs, n_act, 2),
            FiniteStateController(n_obs, n_act, 3, floor=0.2),
        ],
        ids=["reactive", "fsc2", "fsc3"],
    )


@pytest.mark.parametrize("estimator", ["is", "wis", "pdis", "pdwis", "pdwis-floor", "pdwis-dr"])
@three_policies(5, 2)
def test_gradient_matches_finite_differences(policy: FiniteStateController, estimator: str) -> None:
    thetas, exp = make_data(policy, 10, 4, 30, seed=3)
    proxy = Proxy(policy, estimator)
    proxy.extend(np.array(thetas), exp)
    assert_gradient_matches_finite_differences(
        proxy, policy.random_params(np.random.default_rng(4))
    )


def assert_gradient_matches_finite_differences(proxy: Proxy, theta: np.ndarray) -> None:
    """The proxy's gradient at ``theta`` against central differences of its value."""
    grad = proxy.evaluate(theta).gradient
    h = 1e-5
    fd = np.array(
        [
            (proxy.value(theta + h * e) - proxy.value(theta - h * e)) / (2 * h)
            for e in np.eye(proxy.policy.n_params)
        ]
    )
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())


@three_policies(3, 3)
def test_pdwis_dr_matches_its_definition(policy: FiniteStateController) -> None:
    # tiger: a reward at every step, so the action values and the control variate are not 0
    horizon = 4 if policy.n_memory < 3 else 3
    thetas, exp = make_data(policy, 4, 2, horizon, seed=11, env_name="tiger")
    proxy = Proxy(policy, "pdwis-dr")
    proxy.extend(np.array(thetas), exp)
    data = [(th, ep.ret, ep) for th, ep in zip(thetas, exp, strict=True)]
    rng = np.random.default_rng(12)
    assert np.abs(proxy.action_values()).max() > 0.5
    for target in (policy.random_params(rng), thetas[0]):
        est = proxy.evaluate(target)
        np.testing.assert_allclose(est.value, naive_dr(policy, data, target), rtol=1e-9, atol=1e-12)
        plain = Proxy(policy, "pdwis")
        plain.extend(np.array(thetas), exp)
        assert abs(est.value - plain.value(target)) > 1e-3  # the control variate acts


def short_then_long(
    policy: FiniteStateController,
    estimator: str,
    env_name: str,
    horizons: tuple[int, int],
    seed: int,
) -> tuple[Proxy, list[tuple[np.ndarray, float, scarce.Episode]]]:
    """A proxy of 3 trials at the shorter horizon, then 3 of another policy at the longer one,
    and the same trials as ``(θ, R, episode)`` for the naive routines."""
    rng = np.random.default_rng(seed)
    th1, th2 = policy.random_params(rng), policy.random_params(rng)
    short = rollouts(scarce.make(env_name, horizon=horizons[0]), policy, th1, 3, rng)
    long = rollouts(scarce.make(env_name, horizon=horizons[1]), policy, th2, 3, rng)
    proxy = Proxy(policy, estimator)
    proxy.extend(th1, short)
    proxy.extend(th2, long)
    return proxy, [(th1, e.ret, e) for e in short] + [(th2, e.ret, e) for e in long]


def test_pdwis_dr_with_variable_lengths_matches_its_definition() -> None:
    # weights stay at their last prefix past a trial's end, where V and Q-hat are 0
    policy = FiniteStateController(3, 3, 2)
    proxy, data = short_then_long(policy, "pdwis-dr", "tiger", (2, 4), seed=5)
    target = policy.random_params(np.random.default_rng(6))
    np.testing.assert_allclose(
        proxy.value(target), naive_dr(policy, data, target), rtol=1e-9, atol=1e-12
    )
    np.testing.assert_array_equal(proxy.experience.lengths, [2, 2, 2, 4, 4, 4])


def test_pdwis_dr_is_consistent_and_its_control_variate_vanishes_on_average() -> None:
    # 4000 on-policy trials of a stochastic FSC on tiger: pdwis-dr is within 3 % of
    # the exact value; its correction to pdwis (mean 0 on-policy) is within 1 % of it.
    env = scarce.make("tiger")
    model = env.unwrapped.model  # type: ignore[attr-defined]
    policy = FiniteStateController(3, 3, 2)
    rng = np.random.default_rng(31)
    theta = policy.random_params(rng)
    exp = rollouts(env, policy, theta, 4000, rng)
    truth = exact_value(model, policy.probabilities(theta))
    dr, plain = Proxy(policy, "pdwis-dr"), Proxy(policy, "pdwis")
    dr.extend(theta, exp)
    plain.extend(theta, exp)
    v_dr, v_plain = dr.value(theta), plain.value(theta)
    assert abs(v_dr - truth) <= 0.03 * abs(truth), (v_dr, truth)
    assert abs(v_dr - v_plain) <= 0.01 * abs(truth), (v_dr, v_plain)


def se_over_spread(
    estimator: str, env_name: str, horizon: int, policy: FiniteStateController, **draw: float
) -> float:
    """Mean reported se over the standard deviation of the values, over ``draw["sets"]``
    independent data sets of ``draw["trials"]`` trials of one behaviour policy, each
    valued at one nearby target (seed ``draw["seed"]``)."""
    env = scarce.make(env_name, horizon=horizon)
    rng = np.random.default_rng(int(draw["seed"]))
    behaviour = draw["scale"] * policy.random_params(rng)
    target = behaviour + draw["step"] * rng.standard_normal(behaviour.shape)
    values, ses = [], []
    for _ in range(int(draw["sets"])):
        proxy = Proxy(policy, estimator)  # type: ignore[arg-type]
        proxy.extend(behaviour, rollouts(env, policy, behaviour, int(draw["trials"]), rng))
        est = proxy.evaluate(target, gradient=False)
        values.append(est.value)
        ses.append(est.se)
    return float(np.mean(ses) / np.std(values, ddof=1))


def test_pdwis_dr_standard_error_matches_the_spread_over_data_sets() -> None:
    # 80 independent data sets of 100 tiger trials (5 steps: each step's weights keep an
    # ESS near 80, so the pseudo-trial prior is negligible) from one behaviour policy,
    # valued at another: the mean se is within 25 % of the values' standard deviation
    # (the sample deviation of 80 values is itself uncertain by about 8 %).
    policy = FiniteStateController(3, 3, 2)
    draw = {"seed": 5, "scale": 0.5, "step": 0.5, "sets": 80, "trials": 100}
    ratio = se_over_spread("pdwis-dr", "tiger", 5, policy, **draw)
    assert 0.8 <= ratio <= 1.25, ratio


def test_pdwis_dr_refuses_what_it_cannot_do() -> None:
    policy = FiniteStateController(5, 2, 2)
    thetas, exp = make_data(policy, 2, 2, 5, seed=1)
    proxy = Proxy(policy, "pdwis-dr")
    proxy.extend(np.array(thetas), exp)
    with pytest.raises(ValueError, match="lcb is not available with pdwis-dr"):
        proxy.evaluate(thetas[0], lcb=1.0)
    observed = FiniteStateController(5, 2, 2, memory="observed")
    other = Proxy(observed, "pdwis-dr")
    other.extend(np.array(thetas), exp)
    with pytest.raises(ValueError, match='pdwis-dr needs memory="marginal"'):
        other.evaluate(thetas[0])
    with pytest.raises(ValueError, match="needs the policy's action probabilities"):
        scarce.estimators.estimate("pdwis-dr", np.zeros((2, 3)), np.zeros((2, 3)))


def test_on_policy_wis_is_sample_mean_and_ess_is_n() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    theta = policy.random_params(rng)
    exp = rollouts(scarce.make("load-unload"), policy, theta, 40, rng)
    proxy = Proxy(policy)
    proxy.extend(theta, exp)
    est = proxy.evaluate(theta)
    assert est.value == pytest.approx(exp.returns.mean(), rel=1e-12)
    assert est.ess == pytest.approx(40.0, rel=1e-12)
    assert est.log_mean_weight == pytest.approx(0.0, abs=1e-12)
    assert len(proxy.distinct_thetas) == 1
    far = proxy.evaluate(policy.params(np.full((2, 5, 2, 2), 0.25)))
    assert far.log_mean_weight < -1.0


def test_is_is_unbiased() -> None:
    # 2000 independent data sets of 5 trials from one behaviour policy; the IS
    # estimate of another policy averages to its exact value (4 standard errors).
    env = scarce.make("load-unload", horizon=12)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    policy = FiniteStateController(5, 2, 2, floor=0.4)
    rng = np.random.default_rng(2024)
    behaviour = policy.params(np.full((2, 5, 2, 2), 0.25))
    target = policy.random_params(rng)
    truth = exact_value(model, policy.probabilities(target))
    estimates = []
    for _ in range(2000):
        proxy = Proxy(policy, "is")
        proxy.extend(behaviour, rollouts(env, policy, behaviour, 5, rng))
        estimates.append(proxy.value(target))
    mean = np.mean(estimates)
    se = np.std(estimates, ddof=1) / np.sqrt(len(estimates))
    assert truth > 0.1
    assert abs(mean - truth) <= 4 * se, (mean, truth, se)


def test_wis_converges_as_n_grows() -> None:
    env = scarce.make("load-unload", horizon=20)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    policy = FiniteStateController(5, 2, 2, floor=0.3)
    rng = np.random.default_rng(7)
    behaviours = [policy.random_params(rng) for _ in range(4)]
    target = policy.random_params(rng)
    truth = exact_value(model, policy.probabilities(target))
    errors = {}
    for n in (20, 2000):
        errs = []
        for _ in range(10):
            proxy = Proxy(policy, "wis")
            for b in behaviours:
                proxy.extend(b, rollouts(env, policy, b, n // 4, rng))
            errs.append(abs(proxy.value(target) - truth))
        errors[n] = np.mean(errs)
    # Root-N convergence predicts a 10x drop; demand at least 3x and a small final error.
    assert errors[2000] * 3 < errors[20]
    assert errors[2000] < 0.1 * truth, (errors, truth)


def test_cached_denominators_equal_full_recomputation_and_batching_is_irrelevant() -> None:
    policy = FiniteStateController(5, 2, 2)
    thetas, exp = make_data(policy, 7, 3, 25, seed=11)
    one_by_one = Proxy(policy, "pdwis")
    for th, ep in zip(thetas, exp, strict=True):
        one_by_one.add(th, ep)
    batched = Proxy(policy, "pdwis")
    batched.extend(np.array(thetas[:9]), exp.subset(np.arange(9)))
    batched.extend(np.array(thetas[9:]), exp.subset(np.arange(9, 21)))
    full = log_likelihood_matrix(policy, np.array(thetas), encode(policy, exp))
    expected = log_mixture_denominator(full)
    np.testing.assert_allclose(one_by_one.log_denominators, expected, rtol=1e-12)
    np.testing.assert_allclose(batched.log_denominators, expected, rtol=1e-12)
    np.testing.assert_allclose(
        one_by_one.log_denominators_prefix, batched.log_denominators_prefix, rtol=1e-12
    )
    assert len(one_by_one.distinct_thetas) == 7
    np.testing.assert_array_equal(one_by_one.behaviour_thetas, np.array(thetas))


@pytest.mark.parametrize("estimator", ["pdis", "pdwis-floor"])
def test_per_decision_caches_follow_every_change_to_the_trials(estimator: str) -> None:
    """Denominator parts and reward sums are cached per data version: evaluating between
    changes (own trials, then logged ones) must give what a proxy built at once gives."""
    policy = FiniteStateController(5, 2, 2)
    thetas, exp = make_data(policy, 4, 3, 25, seed=13)
    logged = exp.subset(np.arange(3))
    log_b = np.where(logged.actions >= 0, np.log(0.5), 0.0)
    target = policy.random_params(np.random.default_rng(14))
    step = Proxy(policy, estimator)
    for k in range(len(exp)):
        step.add(thetas[k], exp.subset(np.arange(k, k + 1)))
        step.evaluate(target)  # fills the caches for this version
    step.extend_logged(logged, log_b)
    once = Proxy(policy, estimator)
    once.extend(np.array(thetas), exp)
    once.extend_logged(logged, log_b)
    a, b = step.evaluate(target), once.evaluate(target)
    assert a.value == pytest.approx(b.value, rel=1e-12)
    assert a.se == pytest.approx(b.se, rel=1e-10)
    np.testing.assert_allclose(a.gradient, b.gradient, rtol=1e-10, atol=1e-14)


def test_variable_lengths_and_longer_later_episodes() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(1)
    for estimator in ("wis", "pdwis"):
        proxy, data = short_then_long(policy, estimator, "load-unload", (3, 4), seed=0)
        target = policy.random_params(rng)
        est = proxy.evaluate(target)
        value, grad = naive_evaluate(policy, data, target, estimator)
        np.testing.assert_allclose(
            [est.value, *est.gradient], [value, *grad], rtol=1e-9, atol=1e-13
        )
    assert proxy.experience.horizon == 4
    np.testing.assert_array_equal(proxy.experience.lengths, [3, 3, 3, 4, 4, 4])


def _reference_loglik(
    policy: FiniteStateController, theta: np.ndarray, ep: scarce.Episode
) -> float:
    """Log-space forward pass in extended precision (np.longdouble)."""
    z = theta.astype(np.longdouble).reshape(policy.shape)
    lse = np.log(np.exp(z - z.max(axis=-1, keepdims=True)).sum(axis=-1, keepdims=True))
    lp = z - z.max(axis=-1, keepdims=True) - lse
    lp = lp.reshape(policy.n_memory, policy.n_obs, policy.n_actions, policy.n_memory)
    la = np.full(policy.n_memory, -np.inf, dtype=np.longdouble)
    la[0] = 0
    for o, a in zip(ep.observations, ep.actions, strict=True):
        x = la[:, None] + lp[:, o, a, :]
        top = x.max(axis=0)
        la = top + np.log(np.exp(x - top).sum(axis=0))
    top = la.max()
    return top + np.log(np.exp(la - top).sum())


def test_horizon_3000_is_finite_and_matches_extended_precision() -> None:
    policy = FiniteStateController(5, 2, 2)
    env = scarce.make("load-unload", horizon=3000)
    rng = np.random.default_rng(5)
    behaviours = [policy.random_params(rng) for _ in range(3)]
    proxy = Proxy(policy)
    exps = []
    for b in behaviours:
        e = rollouts(env, policy, b, 2, rng)
        proxy.extend(b, e)
        exps.append(e)
    target = behaviours[0] + 0.1 * rng.normal(size=policy.n_params)
    est = proxy.evaluate(target)
    assert np.isfinite(est.value) and np.all(np.isfinite(est.gradient))
    episodes = [ep for e in exps for ep in e]
    thetas = [b for b in behaviours for _ in range(2)]
    returns = np.array([ep.ret for ep in episodes], dtype=np.longdouble)

    den = []
    for ep in episodes:
        x = np.array([_reference_loglik(policy, t, ep) for t in thetas])
        den.append(x.max() + np.log(np.exp(x - x.max()).sum()))

    def reference(theta: np.ndarray) -> np.longdouble:
        ll = np.array([_reference_loglik(policy, theta, ep) for ep in episodes])
        lw = ll - np.array(den)
        w = np.exp(lw - lw.max())
        return (w * returns).sum() / w.sum()

    assert est.value == pytest.approx(float(reference(target)), rel=1e-9)
    # own likelihoods too: log Phi ~ -2000 here, far below float64's smallest number
    ll = scarce.policies.likelihood.log_likelihood(policy, target, exps[0])
    ref = [float(_reference_loglik(policy, target, ep)) for ep in exps[0]]
    assert max(ll) < -700
    np.testing.assert_allclose(ll, ref, rtol=1e-11)
    # gradient against a central difference of the extended-precision reference
    for j in (0, 7, 23):
        e = np.zeros(policy.n_params)
        e[j] = 1e-5
        fd = float((reference(target + e) - reference(target - e)) / np.longdouble(2e-5))
        assert est.gradient[j] == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_tiny_probabilities_stay_finite() -> None:
    policy = FiniteStateController(5, 2, 2)
    table = np.full((2, 5, 2, 2), 1e-300)
    table[:, :, 1, 0] = 1 - 3e-300  # "right, memory 0" almost surely
    theta = policy.params(table)
    assert policy.probabilities(theta).min() > 0
    rng = np.random.default_rng(0)
    behaviour = policy.random_params(rng)
    exp = rollouts(scarce.make("load-unload", horizon=200), policy, behaviour, 5, rng)
    proxy = Proxy(policy)
    proxy.extend(behaviour, exp)
    lp = np.log(table)
    theta_exact = lp.reshape(policy.shape) - lp.reshape(policy.shape).mean(axis=-1, keepdims=True)
    for th in (theta, theta_exact.reshape(-1)):
        est = proxy.evaluate(th)
        assert np.isfinite(est.value) and np.all(np.isfinite(est.gradient))
        ll = scarce.policies.likelihood.log_likelihood(policy, th, exp)
        assert np.all(np.isfinite(ll))


@pytest.mark.parametrize("estimator", ["pdis", "pdwis", "pdwis-floor"])
@pytest.mark.parametrize("n_memory", [2, 3])
def test_per_decision_weights_far_outside_float64_match_the_log_space_path(
    estimator: str, n_memory: int
) -> None:
    """The compiled kernel splits weights into mantissa and binary exponent; the numpy
    estimators work on log weights. Both must agree where exp(log w) under- or overflows."""
    policy = FiniteStateController(5, 2, n_memory)
    env = scarce.make("load-unload", horizon=1500)
    rng = np.random.default_rng(21)
    proxy = Proxy(policy, estimator)
    for _ in range(3):
        b = policy.random_params(rng)
        proxy.extend(b, rollouts(env, policy, b, 3, rng))
    store = proxy._store
    target = 8.0 * policy.random_params(rng)  # far from every behaviour policy
    est = proxy.evaluate(target)
    fwd = scarce.policies.likelihood.forward(policy, target, store.encoded(), prefix=True)
    assert fwd.prefix is not None
    prefix = fwd.prefix[store.distinct_histories().history_id]
    log_w = prefix - proxy.log_denominators_prefix
    assert log_w.min() < -745 and log_w.max() - log_w.min() > 1500  # exp under/overflows
    ref = scarce.estimators.estimate(estimator, log_w, store.discounted_rewards)
    assert est.value == pytest.approx(ref.value, rel=1e-9, abs=1e-12)
    assert est.ess == pytest.approx(ref.ess, rel=1e-9)
    assert np.all(np.isfinite(est.gradient))


def test_bad_input_is_rejected_and_leaves_the_proxy_unchanged() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    theta = policy.random_params(rng)
    exp = rollouts(scarce.make("load-unload", horizon=10), policy, theta, 3, rng)
    proxy = Proxy(policy)
    proxy.extend(theta, exp)
    before = (proxy.log_denominators.copy(), proxy.experience.observations.copy())
    with pytest.raises(ValueError, match=r"unknown estimator 'wsi'; choose one of is, wis, pdis"):
        Proxy(policy, "wsi")
    with pytest.raises(ValueError, match=r"theta must be a vector of length 40"):
        proxy.evaluate(np.zeros(12))
    with pytest.raises(ValueError, match=r"theta must be a vector of length 40"):
        proxy.add(np.zeros(12), exp.episode(0))
    bad_obs = scarce.Episode.from_arrays([0, 1, 7], [1, 1, 0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"episode 0, step 2: observation 7 is outside 0..4"):
        proxy.add(theta, bad_obs)
    bad_act = scarce.Episode.from_arrays([0, 1, 2], [1, 2, 0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"episode 0, step 1: action 2 is outside 0..1"):
        proxy.add(theta, bad_act)
    with pytest.raises(ValueError, match=r"thetas must have shape \(3, 40\)"):
        proxy.extend(np.zeros((2, 40)), exp)
    with pytest.raises(ValueError, match=r"add takes one trial, got 3"):
        proxy.add(theta, exp)
    with pytest.raises(ValueError, match="holds no trials"):
        Proxy(policy).evaluate(theta)
    observed = Proxy(FiniteStateController(5, 2, 2, memory="observed"))
    no_memory = scarce.Episode.from_arrays([0, 1], [1, 1], [0.0, 0.0])
    with pytest.raises(ValueError, match=r"memory -1 is outside 0..1"):
        observed.add(theta, no_memory)
    assert len(proxy) == 3
    np.testing.assert_array_equal(proxy.log_denominators, before[0])
    np.testing.assert_array_equal(proxy.experience.observations, before[1])


def test_log_weights_and_score_match_the_likelihood_functions() -> None:
    policy = FiniteStateController(5, 2, 2)
    thetas, exp = make_data(policy, 4, 3, 15, seed=21)
    proxy = Proxy(policy, "is")
    proxy.extend(np.array(thetas), exp)
    target = policy.random_params(np.random.default_rng(22))
    lw = proxy.log_weights(target)
    np.testing.assert_allclose(
        lw, scarce.log_likelihood(policy, target, exp) - proxy.log_denominators, rtol=1e-12
    )
    coef = np.random.default_rng(23).normal(size=len(exp))
    np.testing.assert_allclose(
        proxy.score(target, coef), scarce.weighted_score(policy, target, exp, coef), rtol=1e-12
    )
    # the IS estimate is the mean of w R, and its gradient the score with c = w R / N
    w = np.exp(lw)
    est = proxy.evaluate(target)
    assert est.value == pytest.approx(np.mean(w * exp.returns), rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(
        est.gradient, proxy.score(target, w * exp.returns / len(exp)), rtol=1e-10, atol=1e-15
    )


@pytest.mark.parametrize("estimator", ["is", "wis"])
def test_repeated_histories_are_stored_once_and_change_nothing(estimator: str) -> None:
    policy = FiniteStateController(5, 2, 2)
    thetas, exp = make_data(policy, 5, 3, 4, seed=5)
    episodes = list(exp)
    rng = np.random.default_rng(6)
    # the first trial again under two other policies, once with a different return
    first = episodes[0]
    bumped = first.rewards + np.r_[5.0, np.zeros(len(first) - 1)]
    extra = [first, scarce.Episode.from_arrays(first.observations, first.actions, bumped)]
    extra_thetas = [policy.random_params(rng) for _ in extra]
    proxy = Proxy(policy, estimator)
    data = []
    for th, ep in zip(thetas + extra_thetas, episodes + extra, strict=True):
        proxy.add(th, ep)
        data.append((th, ep.ret, ep))
    assert proxy.n_distinct_histories <= len(proxy) - 2
    assert f"distinct histories={proxy.n_distinct_histories}" in repr(proxy)
    for target in (policy.random_params(rng), extra_thetas[1]):
        est = proxy.evaluate(target)
        value, grad = naive_evaluate(policy, data, target, estimator)
        np.testing.assert_allclose(est.value, value, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(est.gradient, grad, rtol=1e-9, atol=1e-12 * max(1, abs(value)))
        np.testing.assert_allclose(proxy.values(target[None])[0], value, rtol=1e-9, atol=1e-13)
        lw = proxy.log_weights(target)
        np.testing.assert_allclose(
            lw[-2:], scarce.log_likelihood(policy, target, exp)[0] - proxy.log_denominators[-2:]
        )


@pytest.mark.parametrize("estimator", ["is", "wis"])
@pytest.mark.parametrize(
    "policy",
    [ReactivePolicy(5, 2, floor=0.1), FiniteStateController(5, 2, 2, floor=0.05)],
    ids=["reactive", "fsc2"],
)
def test_lower_bound_gradient_matches_finite_differences(
    policy: FiniteStateController, estimator: str
) -> None:
    thetas, exp = make_data(policy, 8, 3, 25, seed=11)
    proxy = Proxy(policy, estimator)
    proxy.extend(np.array(thetas), exp)
    theta = policy.random_params(np.random.default_rng(12))
    lam = 1.5
    est = proxy.evaluate(theta, lcb=lam)
    assert est.se > 0 and est.lower_bound(lam) == pytest.approx(est.value - lam * est.se)
    assert est.value == pytest.approx(proxy.evaluate(theta).value, rel=1e-12)

    def bound(x: np.ndarray) -> float:
        return proxy.evaluate(x, gradient=False).lower_bound(lam)

    h = 1e-5
    fd = np.array(
        [(bound(theta + h * e) - bound(theta - h * e)) / (2 * h) for e in np.eye(policy.n_params)]
    )
    np.testing.assert_allclose(est.gradient, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def test_standard_error_matches_its_formula() -> None:
    rng = np.random.default_rng(3)
    lw, r = rng.normal(size=40), rng.normal(2.0, 1.0, size=40)
    w = np.exp(lw)
    x = w * r
    assert scarce.estimators.standard_error("is", lw, r) == pytest.approx(
        np.std(x) / np.sqrt(40), rel=1e-12
    )
    p = w / w.sum()
    v = p @ r
    ess = w.sum() ** 2 / (w * w).sum()
    spread = p @ (r - v) ** 2
    var = (ess * spread + np.var(r)) / (ess + 1) / ess
    assert scarce.estimators.standard_error("wis", lw, r) == pytest.approx(np.sqrt(var), rel=1e-12)
    # one trajectory carries all the weight: the bound still sees the spread of returns
    one = np.r_[0.0, np.full(39, -800.0)]
    assert scarce.estimators.standard_error("wis", one, r) == pytest.approx(
        np.std(r) / np.sqrt(2), rel=1e-9
    )
    with pytest.raises(ValueError, match="standard errors are for 'is' and 'wis'"):
        scarce.estimators.standard_error("pdis", lw, r)


def test_lcb_is_rejected_where_it_is_undefined() -> None:
    policy = ReactivePolicy(5, 2)
    thetas, exp = make_data(policy, 2, 2, 5, seed=1)
    proxy = Proxy(policy, "pdwis")
    proxy.extend(np.array(thetas), exp)
    with pytest.raises(ValueError, match=r"lcb with a per-decision estimator needs a finite-state"):
        proxy.evaluate(thetas[0], lcb=1.0)
    with pytest.raises(ValueError, match=r"lcb must be >= 0, got -1\.0"):
        proxy.evaluate(thetas[0], lcb=-1.0)


@pytest.mark.parametrize("estimator", ["pdis", "pdwis", "pdwis-floor"])
@pytest.mark.parametrize("lam", [0.0, 1.5])
def test_per_decision_lower_bound_gradient_matches_finite_differences(
    estimator: str, lam: float
) -> None:
    policy = FiniteStateController(5, 2, 2, floor=0.1)
    thetas, exp = make_data(policy, 8, 3, 25, seed=11)
    proxy = Proxy(policy, estimator)
    proxy.extend(np.array(thetas), exp)
    theta = policy.random_params(np.random.default_rng(12))
    est = proxy.evaluate(theta, lcb=lam)
    assert est.se > 0 and np.isfinite(est.se)
    assert est.ess_steps is not None and est.ess_steps.shape == (exp.horizon,)
    assert est.ess == pytest.approx(est.ess_steps[-1])

    def bound(x: np.ndarray) -> float:
        e = proxy.evaluate(x, gradient=False)
        return e.value - lam * e.se

    h = 1e-5
    fd = np.array(
        [(bound(theta + h * e) - bound(theta - h * e)) / (2 * h) for e in np.eye(policy.n_params)]
    )
    np.testing.assert_allclose(est.gradient, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def both_kinds(n_obs: int, n_act: int, floor: float) -> pytest.MarkDecorator:
    """Parametrize ``policy``: reactive and FSC-2, both with ``floor`` (numpy and compiled
    per-decision paths)."""
    return pytest.mark.parametrize(
        "policy",
        [
            ReactivePolicy(n_obs, n_act, floor=floor),
            FiniteStateController(n_obs, n_act, 2, floor=floor),
        ],
        ids=["reactive", "fsc2"],
    )


@both_kinds(5, 2, 0.2)
def test_per_decision_standard_error_tracks_the_spread_of_repeated_estimates(
    policy: FiniteStateController,
) -> None:
    # PDWIS over 60 trials, 40 times: the reported se is the spread of the estimates (the
    # reactive policy's from the numpy pieces, the controller's from the compiled call)
    draw = {"seed": 21, "scale": 1.0, "step": 0.3, "sets": 40, "trials": 60}
    ratio = se_over_spread("pdwis", "load-unload", 20, policy, **draw)
    assert 0.5 < ratio < 2.0, ratio


@both_kinds(3, 3, 0.05)
def test_floored_pdwis_matches_the_naive_routine_on_both_kinds_of_step(
    policy: FiniteStateController,
) -> None:
    # tiger: a reward at every step. The target is far from the behaviour policies, so some
    # steps' weights sum below N (the floor: PDIS around the step's mean reward) and some above
    thetas, exp = make_data(policy, 5, 2, 5, seed=8, env_name="tiger")
    data = [(th, ep.ret, ep) for th, ep in zip(thetas, exp, strict=True)]
    floored, plain = Proxy(policy, "pdwis-floor"), Proxy(policy, "pdwis")
    for proxy in (floored, plain):
        proxy.extend(np.array(thetas), exp)
    target = policy.random_params(np.random.default_rng(1))
    n = len(thetas)
    prefix = log_likelihood_matrix(policy, target[None], encode(policy, exp), prefix=True)[:, 0]
    sums = np.exp(prefix - floored.log_denominators_prefix).sum(axis=0)  # (T,)
    assert sums.min() < n < sums.max(), sums  # both branches are exercised
    est = floored.evaluate(target)
    value, grad = naive_evaluate(policy, data, target, "pdwis-floor")
    np.testing.assert_allclose(est.value, value, rtol=1e-9)
    np.testing.assert_allclose(est.gradient, grad, rtol=1e-8, atol=1e-10 * np.abs(grad).max())
    assert abs(est.value - plain.value(target)) > 1e-6  # the floor changed the estimate
    # the lower bound's gradient on the same mixed steps, against finite differences
    lam = 1.5

    def bound(x: np.ndarray) -> float:
        e = floored.evaluate(x, gradient=False)
        return e.value - lam * e.se

    if isinstance(policy, ReactivePolicy):
        return  # reactive policies have no per-decision standard error
    h = 1e-5
    fd = np.array(
        [(bound(target + h * e) - bound(target - h * e)) / (2 * h) for e in np.eye(policy.n_params)]
    )
    g = floored.evaluate(target, lcb=lam).gradient
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


# ------------------------------------------------------------------ window


@pytest.mark.parametrize("window", [1, 2, 3])
@pytest.mark.parametrize("estimator", ["pdis", "pdwis", "pdwis-floor"])
@three_policies(3, 3)
def test_windowed_estimators_match_their_definition(
    policy: FiniteStateController, estimator: str, window: int
) -> None:
    # each step's reward weighed by the ratio of its last `window` decisions only,
    # variable lengths included (a trial's weight past its end: its decisions run out)
    full, data = short_then_long(policy, estimator, "tiger", (2, 4), seed=21)
    proxy = Proxy(policy, estimator, window=window)
    proxy.extend(full.behaviour_thetas, full.experience)
    target = policy.random_params(np.random.default_rng(22))
    est = proxy.evaluate(target)
    value, grad = naive_evaluate(policy, data, target, estimator, window=window)
    np.testing.assert_allclose(est.value, value, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.gradient, grad, rtol=1e-8, atol=1e-10 * np.abs(grad).max())


@pytest.mark.parametrize("window", [1, 3])
@three_policies(3, 3)
def test_windowed_pdwis_dr_matches_its_definition(
    policy: FiniteStateController, window: int
) -> None:
    proxy, data = short_then_long(policy, "pdwis-dr", "tiger", (2, 4), seed=23)
    windowed = Proxy(policy, "pdwis-dr", window=window)
    windowed.extend(proxy.behaviour_thetas, proxy.experience)
    target = policy.random_params(np.random.default_rng(24))
    value = naive_dr(policy, data, target, window=window)
    np.testing.assert_allclose(windowed.value(target), value, rtol=1e-9, atol=1e-12)
    assert abs(value - proxy.value(target)) > 1e-6  # the window changes the estimate


@pytest.mark.parametrize("estimator", ["pdis", "pdwis", "pdwis-dr"])
def test_window_longer_than_the_trials_is_the_full_estimator(estimator: str) -> None:
    # the numpy pieces (window) against the compiled call (none): value, se and gradient
    policy = FiniteStateController(3, 3, 2)
    thetas, exp = make_data(policy, 4, 3, 6, seed=25, env_name="tiger")
    full, windowed = Proxy(policy, estimator), Proxy(policy, estimator, window=6)
    for proxy in (full, windowed):
        proxy.extend(np.array(thetas), exp)
    target = policy.random_params(np.random.default_rng(26))
    a, b = full.evaluate(target), windowed.evaluate(target)
    np.testing.assert_allclose([b.value, b.se], [a.value, a.se], rtol=1e-10)
    np.testing.assert_allclose(b.gradient, a.gradient, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("estimator", ["pdwis", "pdwis-dr"])
@three_policies(5, 2)
def test_windowed_gradient_matches_finite_differences(
    policy: FiniteStateController, estimator: str
) -> None:
    thetas, exp = make_data(policy, 10, 4, 30, seed=27)
    proxy = Proxy(policy, estimator, window=4)
    proxy.extend(np.array(thetas), exp)
    assert_gradient_matches_finite_differences(
        proxy, policy.random_params(np.random.default_rng(28))
    )


def test_window_denominators_follow_new_trials_and_longer_ones() -> None:
    # the cached window denominators are recomputed when trials arrive, also when a longer
    # trial widens the step axis: the proxy grown trial by trial equals one built at once
    policy = FiniteStateController(3, 3, 2)
    rng = np.random.default_rng(29)
    grown = Proxy(policy, "pdwis-dr", window=2)
    target = policy.random_params(rng)
    thetas, parts = [], []
    for horizon in (2, 3, 5):
        th = policy.random_params(rng)
        part = rollouts(scarce.make("tiger", horizon=horizon), policy, th, 2, rng)
        grown.extend(th, part)
        grown.value(target)  # fills the cache before the next trials
        thetas += [th, th]
        parts.append(part)
    once = Proxy(policy, "pdwis-dr", window=2)
    once.extend(np.array(thetas), scarce.Experience.concatenate(parts))
    np.testing.assert_allclose(grown.value(target), once.value(target), rtol=1e-12)


@pytest.mark.parametrize(
    ("estimator", "window", "message"),
    [
        ("pdwis", 0, "window must be None or a positive number of decisions, got 0"),
        ("pdwis", -2, "window must be None or a positive number of decisions, got -2"),
        ("pdwis", 1.5, "window must be None or a positive number of decisions, got 1.5"),
        ("pdwis", True, "window must be None or a positive number of decisions, got True"),
        ("wis", 3, "window weighs each step by its last decisions, so it needs a per-decision"),
    ],
)
def test_window_refuses_what_it_cannot_be(estimator: str, window: object, message: str) -> None:
    policy = FiniteStateController(3, 3, 2)
    with pytest.raises(ValueError, match=message):
        Proxy(policy, estimator, window=window)  # type: ignore[arg-type]


def test_windowed_proxy_keeps_its_window_and_refuses_what_it_cannot_do() -> None:
    policy = FiniteStateController(3, 3, 2)
    thetas, exp = make_data(policy, 3, 2, 4, seed=30, env_name="tiger")
    proxy = Proxy(policy, "pdwis", window=2)
    proxy.extend(np.array(thetas), exp)
    assert proxy.keep([0, 2]).window == 2
    theta = policy.random_params(np.random.default_rng(31))
    with pytest.raises(ValueError, match="lcb is not available with a window"):
        proxy.evaluate(theta, lcb=1.0)
    with pytest.raises(ValueError, match="needs a per-decision estimator"):
        proxy.use("wis")
    proxy.use("pdwis-dr")  # per-decision: fine
    assert np.isfinite(proxy.value(theta))
    with pytest.raises(ValueError, match="positive number of decisions, got 0"):
        proxy.window = 0
    proxy.window = None  # every decision again: the full estimator on the same trials
    full = Proxy(policy, "pdwis-dr")
    full.extend(np.array(thetas), exp)
    np.testing.assert_allclose(proxy.value(theta), full.value(theta), rtol=1e-12)


def test_trial_influences_match_finite_differences_of_the_definition() -> None:
    # phi_j = d/du_j of the gradient, u_j trial j's weight in pdwis-dr's weighted sums:
    # mixed central differences of the naive routine, 2 behaviour policies x 3 trials
    policy = FiniteStateController(3, 3, 2)
    thetas, exp = make_data(policy, 2, 3, 3, seed=41, env_name="tiger")
    proxy = Proxy(policy, "pdwis-dr")
    proxy.extend(np.array(thetas), exp)
    data = [(th, e.ret, e) for th, e in zip(thetas, exp, strict=True)]
    target = policy.random_params(np.random.default_rng(42))
    phi = proxy.trial_influences(target)
    assert phi.shape == (6, policy.n_params)
    h, eps = 1e-4, 1e-4
    dirs = np.random.default_rng(47).normal(size=(3, policy.n_params))  # phi along 3 directions
    naive = np.empty((6, 3))
    for j in range(6):
        du = eps * np.eye(6)[j]
        for k, d in enumerate(dirs):
            vals = [
                naive_dr(policy, data, target + a * h * d, u=1 + b * du)
                for a, b in ((1, 1), (-1, 1), (1, -1), (-1, -1))
            ]
            naive[j, k] = (vals[0] - vals[1] - vals[2] + vals[3]) / (4 * h * eps)
    np.testing.assert_allclose(phi @ dirs.T, naive, rtol=1e-4, atol=1e-5 * np.abs(naive).max())
    assert np.abs(phi).max() > 1e-2  # the influences are not all 0


def test_gradient_noise_estimates_the_trace_of_the_influences() -> None:
    # E over random signs of (sum_j s_j phi_j)^2 = sum_j phi_j^2 per coordinate: the trace of
    # 2000 draws within 8 % (the draws' relative sd here is about 2 %), the diagonal within
    # 5 % of the largest entry; the gradient is evaluate's
    policy = FiniteStateController(3, 3, 2)
    thetas, exp = make_data(policy, 3, 4, 5, seed=43, env_name="tiger")
    proxy = Proxy(policy, "pdwis-dr")
    proxy.extend(np.array(thetas), exp)
    target = policy.random_params(np.random.default_rng(44))
    diagonal = (proxy.trial_influences(target) ** 2).sum(axis=0)
    exact = float(diagonal.sum())
    noise = proxy.gradient_noise(target, np.random.default_rng(45), draws=2000)
    assert noise.draws == 2000 and noise.variance.shape == (policy.n_params,)
    np.testing.assert_allclose(noise.variance, diagonal, atol=0.05 * diagonal.max())
    np.testing.assert_allclose(noise.gradient, proxy.evaluate(target).gradient, rtol=1e-12)
    assert abs(noise.trace - exact) <= 0.08 * exact, (noise.trace, exact)
    # along(d) estimates d' Sigma d = sum_j (phi_j . d)^2 from the same draws: along a
    # coordinate it is that coordinate's variance, along a random direction within 8 %
    phi = proxy.trial_influences(target)
    d = np.random.default_rng(48).normal(size=policy.n_params)
    quad = float(np.sum((phi @ d) ** 2))
    assert abs(noise.along(d) - quad) <= 0.08 * quad, (noise.along(d), quad)
    k = int(np.argmax(diagonal))
    assert noise.along(np.eye(policy.n_params)[k]) == pytest.approx(noise.variance[k], rel=1e-12)
    with pytest.raises(ValueError, match=r"direction must have shape \(36,\), got \(3,\)"):
        noise.along(np.ones(3))


@pytest.mark.parametrize(
    ("estimator", "draws", "message"),
    [
        ("pdwis", 8, "gradient_noise is for estimator='pdwis-dr', not 'pdwis'; call proxy.use"),
        ("pdwis-dr", 0, "draws must be a positive integer"),
    ],
)
def test_gradient_noise_refuses_bad_input(estimator: str, draws: int, message: str) -> None:
    policy = FiniteStateController(3, 3, 2)
    thetas, exp = make_data(policy, 1, 2, 3, seed=46, env_name="tiger")
    proxy = Proxy(policy, estimator)
    proxy.extend(np.array(thetas), exp)
    with pytest.raises(ValueError, match=message):
        proxy.gradient_noise(thetas[0], np.random.default_rng(0), draws=draws)


def test_gradient_noise_needs_trials() -> None:
    proxy = Proxy(FiniteStateController(3, 3, 2), "pdwis-dr")
    with pytest.raises(ValueError, match="the proxy holds no trials yet"):
        proxy.gradient_noise(np.zeros(proxy.policy.n_params), np.random.default_rng(0))
