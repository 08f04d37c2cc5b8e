"""A POMDP fitted to trials (scarce.fitting), the action values after each history in a model
(scarce.planning.history_action_values), and pdwis-dr with that model as its control variate."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, ModelControl, Proxy, fit_model
from scarce.envs.registry import model_of
from scarce.planning import exact_value_and_gradient, history_action_values
from tests.naive import naive_dr, naive_em_step
from tests.test_proxy import assert_gradient_matches_finite_differences, short_then_long


def tiger_trials(
    n: int, horizon: int, seed: int
) -> tuple[FiniteStateController, scarce.Experience]:
    env = scarce.make("tiger", horizon=horizon)
    policy = FiniteStateController(3, 3, 2)
    rng = np.random.default_rng(seed)
    episodes = [scarce.sample(env, policy, policy.random_params(rng), rng) for _ in range(n)]
    return policy, scarce.Experience.from_episodes(episodes)


def test_em_never_lowers_the_likelihood_and_fits_a_valid_model() -> None:
    # Baum-Welch with inputs: each EM step raises the trials' log-likelihood (up to the
    # pseudo-counts and the variance floor, which can only cost a little), and the fit is
    # a proper POMDP with an exact value and gradient
    policy, exp = tiger_trials(20, 12, seed=5)
    fit = fit_model(exp, 3, 3, n_states=4, iterations=1, rng=np.random.default_rng(5))
    lls = [fit.log_likelihood]
    for _ in range(14):
        fit = fit_model(exp, 3, 3, iterations=1, start=fit)
        lls.append(fit.log_likelihood)
    assert all(b >= a - 1e-6 * abs(a) for a, b in itertools.pairwise(lls)), lls
    assert lls[-1] > lls[0] + 1.0
    assert fit.model.n_states == 4 and fit.model.horizon == 12 and fit.reward_variance > 0
    value, grad = exact_value_and_gradient(fit.model, policy, policy.uniform_params(), 12)
    assert np.isfinite(value) and grad.shape == (policy.n_params,)


def test_one_em_step_matches_enumerating_every_hidden_path() -> None:
    # the scaled forward-backward pass with its counts gathered per distinct (reward,
    # action, next observation), against the posterior of every hidden path written out,
    # on trials of unequal lengths (one ends early) whose rewards repeat
    env = scarce.make("tiger", horizon=4)
    policy = FiniteStateController(3, 3, 2)
    rng = np.random.default_rng(8)
    episodes = [scarce.sample(env, policy, policy.random_params(rng), rng) for _ in range(5)]
    short = episodes[0]
    episodes.append(
        scarce.Episode.from_arrays(short.observations[:2], short.actions[:2], short.rewards[:2])
    )
    exp = scarce.Experience.from_episodes(episodes)
    start = fit_model(exp, 3, 3, n_states=3, iterations=1, rng=np.random.default_rng(9))
    step = fit_model(exp, 3, 3, iterations=1, start=start)
    model, var, loglik, visits = naive_em_step(start.model, start.reward_variance, episodes, 1e-3)
    assert step.log_likelihood == pytest.approx(loglik, rel=1e-10)
    # the visits of each (action, state) under the model before the step: every step once
    assert step.visits is not None and step.visits.shape == (3, 3)
    np.testing.assert_allclose(step.visits, visits, atol=1e-10)
    assert step.visits.sum() == pytest.approx(sum(len(e) for e in episodes))
    assert step.reward_variance == pytest.approx(max(var, 0.0), rel=1e-9)
    for name in ("start", "initial_observations", "transitions", "observations", "rewards"):
        np.testing.assert_allclose(
            np.asarray(getattr(step.model, name)), np.asarray(getattr(model, name)), atol=1e-10
        )


def test_fit_models_keeps_every_start_likeliest_first_and_fit_model_the_first() -> None:
    _, exp = tiger_trials(10, 8, seed=3)
    fits = scarce.fit_models(
        exp, 3, 3, n_states=3, iterations=4, rng=np.random.default_rng(4), restarts=3
    )
    lls = [f.log_likelihood for f in fits]
    assert len(fits) == 3 and lls == sorted(lls, reverse=True)
    best = fit_model(exp, 3, 3, n_states=3, iterations=4, rng=np.random.default_rng(4), restarts=3)
    assert best.log_likelihood == lls[0]
    np.testing.assert_array_equal(best.model.transitions, fits[0].model.transitions)


def test_warm_start_continues_the_same_fit() -> None:
    # 3 steps then 2 from there are 5 steps from the same random start
    _, exp = tiger_trials(6, 8, seed=1)
    five = fit_model(exp, 3, 3, n_states=3, iterations=5, rng=np.random.default_rng(2))
    three = fit_model(exp, 3, 3, n_states=3, iterations=3, rng=np.random.default_rng(2))
    again = fit_model(exp, 3, 3, iterations=2, start=three)
    np.testing.assert_allclose(again.model.transitions, five.model.transitions, rtol=1e-12)
    assert again.log_likelihood == pytest.approx(five.log_likelihood, rel=1e-12)


def test_restarts_keep_the_likeliest_of_the_random_starts() -> None:
    # restarts=3 draws three starts from rng in turn: the same as three single fits from one
    # generator, of which it keeps the likeliest
    _, exp = tiger_trials(10, 8, seed=3)
    best = fit_model(exp, 3, 3, n_states=3, iterations=4, rng=np.random.default_rng(4), restarts=3)
    rng = np.random.default_rng(4)
    singles = [fit_model(exp, 3, 3, n_states=3, iterations=4, rng=rng) for _ in range(3)]
    lls = [fit.log_likelihood for fit in singles]
    assert len(set(lls)) == 3  # three different local fits
    assert best.log_likelihood == max(lls)
    np.testing.assert_array_equal(
        best.model.transitions, singles[int(np.argmax(lls))].model.transitions
    )


def test_a_leaning_start_tilts_each_state_to_one_observation_and_draws_no_more() -> None:
    # lean 0.6: each state's observation rows (after every action, and the first
    # observation's) are 0.4 times the plain start's plus 0.6 on observation s mod O; the
    # other tables and the generator's next draw are the plain start's
    from scarce.fitting import _random_start

    plain_rng, lean_rng = np.random.default_rng(3), np.random.default_rng(3)
    plain = _random_start(5, 3, 2, plain_rng, 2.0)
    lean = _random_start(5, 3, 2, lean_rng, 2.0, lean=0.6)
    peak = np.eye(3)[[0, 1, 2, 0, 1]]
    np.testing.assert_allclose(lean[1], 0.4 * plain[1] + 0.6 * peak)
    np.testing.assert_allclose(lean[3], 0.4 * plain[3] + 0.6 * peak[None])
    np.testing.assert_allclose(lean[3].sum(axis=-1), 1.0)
    for k in (0, 2, 4, 5):
        np.testing.assert_array_equal(lean[k], plain[k])
    assert plain_rng.random() == lean_rng.random()
    _, exp = tiger_trials(6, 8, seed=1)
    same = [
        fit_model(exp, 3, 3, n_states=3, iterations=3, rng=np.random.default_rng(2), lean=x)
        for x in (0, 0.0)
    ]
    np.testing.assert_array_equal(same[0].model.transitions, same[1].model.transitions)


def test_leaning_starts_fit_the_4x3_trials_better_than_plain_random_starts() -> None:
    # the pilot of issue 15 on a small scale: 4x3's EM from plain random starts stays in
    # local optima; starts whose states lean to one observation each end likelier on the
    # same trials (40 trials of random FSC-2s at 0.3 scale, six 11-state fits of 30 EM
    # steps, three seeds: each seed's best leaning fit above its best plain one)
    env = scarce.make("4x3")
    model = model_of(env)
    assert model is not None
    policy = FiniteStateController(model.n_observations, model.n_actions, 2)
    for seed in range(3):
        rng = np.random.default_rng([seed, 1])
        episodes = [
            scarce.sample(model, policy, 0.3 * policy.random_params(rng), rng) for _ in range(40)
        ]
        exp = scarce.Experience.from_episodes(episodes)
        o, a = model.n_observations, model.n_actions
        plain, lean = (
            fit_model(
                exp,
                o,
                a,
                n_states=11,
                iterations=30,
                restarts=6,
                lean=x,
                rng=np.random.default_rng([seed, 2]),
            )
            for x in (0.0, 0.5)
        )
        assert lean.log_likelihood > plain.log_likelihood, seed


def test_weighted_kmeans_finds_separated_clusters_and_weights_pull_the_centres() -> None:
    # three blobs far apart: every seeding of k-means++ labels them as three clusters (the
    # labels' names aside); one heavy point among two light ones claims its cluster's centre
    from scarce.fitting import _weighted_kmeans

    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    truth = np.repeat(np.arange(3), 20)
    points = centres[truth] + 0.1 * rng.standard_normal((60, 2))
    for seed in range(5):
        label = _weighted_kmeans(points, np.ones(60), 3, np.random.default_rng(seed))
        assert len(set(zip(truth, label, strict=True))) == 3, seed
    pair = np.array([[0.0], [1.0], [10.0]])
    label = _weighted_kmeans(pair, np.array([1.0, 98.0, 1.0]), 2, np.random.default_rng(1))
    assert label[0] == label[1] != label[2]


def test_a_history_start_counts_its_tables_from_the_labelled_suffixes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # with the noise off and the clustering fixed (each suffix key its own state, mod S),
    # the start's tables are the counts of the hard states, step by step as a loop counts
    # them; the suffix of depth 1 is (o_t, a_{t-1}, o_{t-1}), (o_0, none) at the start
    from scarce import fitting

    _, exp = tiger_trials(6, 5, seed=4)
    s = 5
    monkeypatch.setattr(fitting, "HISTORY_NOISE", 0.0)
    monkeypatch.setattr(fitting, "_weighted_kmeans", lambda f, w, k, rng: np.arange(len(w)) % s)
    valid = np.arange(exp.observations.shape[1])[None, :] < exp.lengths[:, None]
    (start,) = fitting._history_starts(exp, valid, s, 3, 3, np.random.default_rng(0), 1.0, 1, 1)
    first, first_obs, trans, emit, reward, var = start
    keys: dict[tuple[int, ...], int] = {}
    for i in range(len(exp.lengths)):
        for t in range(exp.lengths[i]):
            o, a = exp.observations[i], exp.actions[i]
            keys[(o[t], a[t - 1] + 1, o[t - 1]) if t else (o[t], 0, -1)] = 0
    index = {k: j for j, k in enumerate(sorted(keys, key=lambda k: (k[0], k[1] * 3 + k[2])))}
    c_first, c_obs0 = np.full(s, fitting.PSEUDO), np.full((s, 3), fitting.PSEUDO)
    c_trans, c_emit = np.full((3, s, s), fitting.PSEUDO), np.full((3, s, 3), fitting.PSEUDO)
    for i in range(len(exp.lengths)):
        o, a = exp.observations[i], exp.actions[i]
        z = [
            index[(o[t], a[t - 1] + 1, o[t - 1]) if t else (o[t], 0, -1)] % s
            for t in range(exp.lengths[i])
        ]
        c_first[z[0]] += 1
        c_obs0[z[0], o[0]] += 1
        for t in range(exp.lengths[i] - 1):
            c_trans[a[t], z[t], z[t + 1]] += 1
            c_emit[a[t], z[t + 1], o[t + 1]] += 1
    np.testing.assert_allclose(first, c_first / c_first.sum())
    np.testing.assert_allclose(first_obs, c_obs0 / c_obs0.sum(axis=1, keepdims=True))
    np.testing.assert_allclose(trans, c_trans / c_trans.sum(axis=2, keepdims=True))
    np.testing.assert_allclose(emit, c_emit / c_emit.sum(axis=2, keepdims=True))
    assert reward.shape == (3, s, s) and var > 0


def test_history_starts_fit_the_4x3_trials_better_than_random_starts_and_repeat() -> None:
    # the pilot of issue 15 on a small scale (the trials of the leaning test above): fits
    # started from the trials' histories clustered by their last step end likelier than fits
    # from plain random starts, on each of three seeds; the same generator gives the same fit
    env = scarce.make("4x3")
    model = model_of(env)
    assert model is not None
    policy = FiniteStateController(model.n_observations, model.n_actions, 2)
    o, a = model.n_observations, model.n_actions
    for seed in range(3):
        rng = np.random.default_rng([seed, 1])
        episodes = [
            scarce.sample(model, policy, 0.3 * policy.random_params(rng), rng) for _ in range(40)
        ]
        exp = scarce.Experience.from_episodes(episodes)
        plain, history, again = (
            fit_model(
                exp, o, a, n_states=11, iterations=30, restarts=6, history=d,
                rng=np.random.default_rng([seed, 2]),
            )
            for d in (0, 1, 1)
        )  # fmt: skip
        assert history.log_likelihood > plain.log_likelihood, seed
        np.testing.assert_array_equal(history.model.transitions, again.model.transitions)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_states": 4}, "fit_model needs rng for its random start"),
        ({"n_states": 0, "rng": np.random.default_rng(0)}, "n_states must be a positive int"),
        ({"iterations": 0, "rng": np.random.default_rng(0)}, "iterations must be a positive int"),
        ({"restarts": 0, "rng": np.random.default_rng(0)}, "restarts must be a positive int"),
        ({"lean": 1.0, "rng": np.random.default_rng(0)}, r"lean must be in \[0, 1\) \(0: plain"),
        ({"lean": -0.1, "rng": np.random.default_rng(0)}, r"lean must be in \[0, 1\)"),
        ({"lean": True, "rng": np.random.default_rng(0)}, r"lean must be in \[0, 1\)"),
        (
            {"history": -1, "rng": np.random.default_rng(0)},
            r"history must be an int >= 0 \(0: random starts; d: the trials' histories "
            r"clustered by their last d steps\), got -1",
        ),
        ({"history": True, "rng": np.random.default_rng(0)}, "history must be an int >= 0"),
        ({"history": 1.0, "rng": np.random.default_rng(0)}, "history must be an int >= 0"),
        (
            {"history": 2, "lean": 0.5, "rng": np.random.default_rng(0)},
            r"history=2 starts EM from the trials' histories, which lean=0.5 does not apply "
            r"to: set one of them to 0",
        ),
    ],
)
def test_fit_model_refuses_bad_input(kwargs: dict[str, object], message: str) -> None:
    _, exp = tiger_trials(2, 4, seed=0)
    with pytest.raises(ValueError, match=message):
        fit_model(exp, 3, 3, **kwargs)  # type: ignore[arg-type]


def test_fit_model_refuses_trials_that_do_not_fit_the_sizes() -> None:
    _, exp = tiger_trials(2, 4, seed=0)
    with pytest.raises(ValueError, match="do not fit 2 observations and 3 actions"):
        fit_model(exp, 2, 3, rng=np.random.default_rng(0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"states": 0}, "states must be a positive int"),
        ({"iterations": 1.5}, "iterations must be a positive int"),
        ({"seed": "a"}, "seed must be an int"),
        ({"weight": 1.5}, r"weight must be in \[0, 1\]"),
        ({"restarts": -1}, "restarts must be a non-negative int"),
        ({"lean": 1.5}, r"lean must be in \[0, 1\)"),
        ({"history": -2}, "history must be an int >= 0"),
        ({"history": 1, "lean": 0.2}, "history=1 starts EM from the trials' histories"),
    ],
)
def test_model_control_refuses_bad_fields(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ModelControl(**kwargs)  # type: ignore[arg-type]


def test_history_action_values_start_from_the_exact_value() -> None:
    # before the first action the history is o_0 alone: sum_a pi(a | o_0) Q_0(a) = V(theta)
    env = scarce.make("4x3")
    model = model_of(env)
    assert model is not None and model.horizon is not None
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 2)  # type: ignore[attr-defined]
    rng = np.random.default_rng(3)
    theta = policy.random_params(rng)
    exp = scarce.rollouts(env, policy, theta, 5, rng)
    pi = policy.probabilities(theta)
    q = history_action_values(model, pi, exp.observations, exp.actions, exp.lengths)
    assert q.shape == (*exp.observations.shape, policy.n_actions)
    first = pi[0, exp.observations[:, 0]].sum(axis=-1)  # (N, A): memory starts in 0
    np.testing.assert_allclose(
        (first * q[:, 0]).sum(axis=1),
        scarce.exact_value(model, pi, model.horizon),
        rtol=1e-10,
    )
    live = np.arange(q.shape[1])[None, :] < exp.lengths[:, None]
    assert np.all(q[~live] == 0.0)


def test_history_action_values_predict_the_return_to_go() -> None:
    # Monte Carlo: on trials of theta itself, the return-to-go after (h_s, a_s) minus
    # Q_s(a_s) has mean 0 at each step and after each (o_s, a_s), within 4 standard errors
    env = scarce.make("tiger", horizon=6)
    model = model_of(env)
    assert model is not None
    policy = FiniteStateController(3, 3, 2)
    rng = np.random.default_rng(7)
    theta = policy.random_params(rng)
    exp = scarce.rollouts(env, policy, theta, 4000, rng)
    q = history_action_values(
        model, policy.probabilities(theta), exp.observations, exp.actions, exp.lengths
    )
    taken = np.take_along_axis(q, exp.actions[..., None], axis=2)[..., 0]
    togo = np.zeros_like(exp.rewards)
    acc = np.zeros(len(togo))
    for t in range(togo.shape[1] - 1, -1, -1):
        acc = exp.rewards[:, t] + exp.discount * acc
        togo[:, t] = acc
    resid = togo - taken
    plain = togo - togo.mean(axis=0)
    for t in range(6):
        se = resid[:, t].std() / np.sqrt(len(resid))
        assert abs(resid[:, t].mean()) < 4 * se, (t, resid[:, t].mean(), se)
        for o, a in itertools.product(range(3), range(3)):
            part = resid[(exp.observations[:, t] == o) & (exp.actions[:, t] == a), t]
            if len(part) > 30:
                assert abs(part.mean()) < 4 * part.std() / np.sqrt(len(part)) + 1e-9, (t, o, a)
    assert resid[:, 1:].var() < 0.9 * plain[:, 1:].var()  # what was heard explains some spread


def test_history_action_values_refuse_mismatched_shapes() -> None:
    model = model_of(scarce.make("tiger"))
    assert model is not None
    pi = FiniteStateController(3, 3, 2).probabilities(np.zeros(36))
    with pytest.raises(ValueError, match="observations and actions must share a shape"):
        history_action_values(model, pi, np.zeros((2, 3)), np.zeros((2, 4)), np.array([3, 3]))


def model_rows_per_trial(proxy: Proxy) -> np.ndarray:
    """The model control's β·Q̂ per *trial* (not per distinct history), by its definition."""
    assert isinstance(proxy.control, ModelControl) and proxy._fit is not None
    exp = proxy.experience
    pi = proxy.policy.probabilities(proxy.behaviour_thetas[-1])
    return proxy.control.weight * history_action_values(
        proxy._fit.model, pi, exp.observations, exp.actions, exp.lengths
    )


def test_pdwis_dr_with_a_model_control_matches_its_definition() -> None:
    policy = FiniteStateController(3, 3, 2)
    table, data = short_then_long(policy, "pdwis-dr", "tiger", (2, 4), seed=5)
    proxy = Proxy(policy, "pdwis-dr", control=ModelControl(states=3, weight=0.8))
    proxy.extend(np.array([th for th, _, _ in data]), table.experience)
    target = policy.random_params(np.random.default_rng(6))
    value = proxy.value(target)  # fits the model
    rows = model_rows_per_trial(proxy)
    np.testing.assert_allclose(
        value,
        naive_dr(policy, data, target, q_of=lambda i, t: rows[i, t]),
        rtol=1e-9,
        atol=1e-12,
    )
    assert abs(value - table.value(target)) > 1e-3  # a different control variate
    assert_gradient_matches_finite_differences(proxy, target)


def test_model_control_refits_when_trials_are_added_and_is_reproducible() -> None:
    policy, exp = tiger_trials(8, 6, seed=2)
    thetas = np.zeros((8, policy.n_params))
    one, two = (Proxy(policy, "pdwis-dr", control=ModelControl(states=3)) for _ in range(2))
    for proxy in (one, two):
        proxy.extend(thetas[:4], exp.subset(np.arange(4)))
    target = policy.random_params(np.random.default_rng(1))
    assert one.value(target) == two.value(target)  # same seed, same fit
    first = one.model_action_values().copy()
    one.extend(thetas[4:], exp.subset(np.arange(4, 8)))
    assert one.model_action_values().shape[0] == one.n_distinct_histories
    assert not np.array_equal(one.model_action_values()[: len(first)], first)


def test_the_model_control_fits_afresh_as_the_trials_grow() -> None:
    # restarts=0 is the warm-started chain alone (first fit: one start from seed). With
    # restarts=2 the first fit tries two starts, and the proxy fits afresh from two random
    # starts whenever the trials have grown by half since the last fresh fit (2, 3, 5, 8
    # trials), keeping the likelier of that and its warm refit; in between it refits warm.
    policy, exp = tiger_trials(8, 6, seed=7)
    thetas = np.zeros((8, policy.n_params))
    chain, fresh = (
        Proxy(policy, "pdwis-dr", control=ModelControl(states=3, restarts=r)) for r in (0, 2)
    )
    warm = mine = None
    chose_fresh = False
    for n in range(1, 9):
        for proxy in (chain, fresh):
            proxy.extend(thetas[n - 1 : n], exp.subset(np.arange(n - 1, n)))
            proxy.model_action_values()
        sub = exp.subset(np.arange(n))
        if warm is None or mine is None:
            warm, mine = (
                fit_model(sub, 3, 3, n_states=3, rng=np.random.default_rng(0), restarts=r)
                for r in (1, 2)
            )
        else:
            warm = fit_model(sub, 3, 3, iterations=10, start=warm)
            mine = fit_model(sub, 3, 3, iterations=10, start=mine)
            if n in (2, 3, 5, 8):
                anew = fit_model(
                    sub, 3, 3, n_states=3, rng=np.random.default_rng([0, n]), restarts=2
                )
                chose_fresh |= anew.log_likelihood > mine.log_likelihood
                mine = max(mine, anew, key=lambda fit: fit.log_likelihood)
        assert chain.fitted_model is not None and fresh.fitted_model is not None
        assert chain.fitted_model.log_likelihood == pytest.approx(warm.log_likelihood, rel=1e-12)
        assert fresh.fitted_model.log_likelihood == pytest.approx(mine.log_likelihood, rel=1e-12)
    assert chose_fresh  # a fresh fit won at least once: the restarts do something here
    assert fresh.fitted_model.log_likelihood > chain.fitted_model.log_likelihood


@pytest.mark.parametrize(
    ("estimator", "control", "message"),
    [
        ("pdwis", ModelControl(), "a model control variate needs estimator='pdwis-dr'"),
        ("pdwis-dr", "model", "control must be 'table' or a scarce.ModelControl"),
    ],
)
def test_proxy_refuses_a_control_it_cannot_use(
    estimator: str, control: object, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        Proxy(FiniteStateController(3, 3, 2), estimator, control=control)  # type: ignore[arg-type]


def test_model_action_values_need_a_model_control() -> None:
    proxy = Proxy(FiniteStateController(3, 3, 2), "pdwis-dr")
    with pytest.raises(ValueError, match=r"model_action_values needs control=ModelControl"):
        proxy.model_action_values()


def test_a_known_model_control_uses_that_model_and_a_new_control_refits() -> None:
    # ModelControl(model=truth): no fit; the rows are the truth's action values under the
    # newest behaviour policy. Setting another control drops the cached rows.
    policy = FiniteStateController(3, 3, 2)
    table, data = short_then_long(policy, "pdwis-dr", "tiger", (2, 4), seed=5)
    truth = model_of(scarce.make("tiger", horizon=4))
    assert truth is not None
    proxy = Proxy(policy, "pdwis-dr", control=ModelControl(model=truth))
    proxy.extend(np.array([th for th, _, _ in data]), table.experience)
    target = policy.random_params(np.random.default_rng(6))
    exp = proxy.experience
    rows = history_action_values(
        truth,
        policy.probabilities(proxy.behaviour_thetas[-1]),
        exp.observations,
        exp.actions,
        exp.lengths,
    )
    np.testing.assert_allclose(
        proxy.value(target),
        naive_dr(policy, data, target, q_of=lambda i, t: rows[i, t]),
        rtol=1e-9,
        atol=1e-12,
    )
    assert proxy.fitted_model is None  # nothing was fitted
    known = proxy.model_action_values()
    proxy.control = ModelControl(states=2)
    assert not np.array_equal(proxy.model_action_values(), known)
    proxy.control = "table"
    assert proxy.value(target) == pytest.approx(table.value(target), rel=1e-12)
