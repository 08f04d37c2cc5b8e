from __future__ import annotations

import copy
import itertools
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, ReactivePolicy
from scarce.learning import (
    FullOptimizer,
    GridSearch,
    LocalExplore,
    MixedExplore,
    MixtureExplore,
    ScheduledExplore,
    UniformExplore,
    explorer,
    iter_learn,
    keep_last,
    learn,
    trial_rng,
)
from tests.helpers import add_random_trials, known_model_proxy, random_trials_proxy


def test_same_seed_same_theta_bit_for_bit(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    a = learn(short_env, policy, 12, seed=3)
    b = learn(short_env, policy, 12, seed=3)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.curve, b.curve)
    c = learn(short_env, policy, 12, seed=4)
    assert not np.array_equal(a.theta, c.theta)


def test_records_describe_every_trial(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    result = learn(short_env, policy, 8, seed=0)
    assert [r.i for r in result.records] == list(range(1, 9))
    model = short_env.unwrapped.model  # type: ignore[attr-defined]
    for r in result.records:
        assert r.theta.shape == r.theta_star.shape == (policy.n_params,)
        assert r.exact_value == pytest.approx(
            scarce.exact_value(model, policy.probabilities(r.theta_star))
        )
        assert 0 < r.ess <= r.i + 1e-9
    assert result.exact_value == result.records[-1].exact_value
    assert result.curve.shape == (8,)


def test_iter_learn_is_a_generator_that_can_stop_early(short_env: gym.Env[Any, Any]) -> None:
    policy = ReactivePolicy(5, 2)
    gen = iter_learn(short_env, policy, 1000, seed=0)
    first = [next(gen) for _ in range(3)]
    gen.close()
    assert [r.i for r in first] == [1, 2, 3]


@pytest.mark.parametrize(("p_star", "expected"), [(0.0, False), (1.0, True)])
def test_p_star_extremes(p_star: float, expected: bool, short_env: gym.Env[Any, Any]) -> None:
    result = learn(
        short_env, ReactivePolicy(5, 2), 6, p_star=p_star, seed=1, explore="uniform", gate=0.0
    )
    assert all(r.exploit is expected for r in result.records)
    if expected:  # pure exploitation: every trial tries the previous θ*
        for prev, rec in zip(result.records, result.records[1:], strict=False):
            np.testing.assert_array_equal(rec.theta, prev.theta_star)


def test_uniform_explore_frequency() -> None:
    pick = UniformExplore(0.3)
    policy = ReactivePolicy(5, 2)
    rng = np.random.default_rng(0)
    star = policy.uniform_params()
    hits = sum(pick(policy, scarce.Proxy(policy), star, 1, rng)[1] for _ in range(4000))
    assert abs(hits / 4000 - 0.3) < 4 * np.sqrt(0.3 * 0.7 / 4000)


def test_mixture_explore_mixes_tables() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    star = policy.random_params(rng)
    theta, _ = MixtureExplore(0.75)(policy, scarce.Proxy(policy), star, 1, rng)
    rand = policy.random_params(np.random.default_rng(0).spawn(1)[0])  # not the same draw
    mixed = policy.probabilities(theta)
    assert np.all(mixed >= 0.75 * policy.probabilities(star) - 1e-12)
    assert not np.allclose(mixed, policy.probabilities(rand))


def test_reinforce_keeps_only_the_newest_trial(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    proxy = scarce.Proxy(policy)
    rng = np.random.default_rng(0)
    for _ in range(3):
        th = policy.random_params(rng)
        proxy = keep_last(proxy, th, scarce.sample(short_env, policy, th, rng))
    assert len(proxy) == 1


@pytest.mark.parametrize("algorithm", ["reinforce", "reinforce-explore"])
def test_reinforce_variants_move_theta(algorithm: str, short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    result = learn(short_env, policy, 10, algorithm=algorithm, lr=0.5, seed=0)
    assert len(result.records) == 10
    assert not np.array_equal(result.records[0].theta_star, result.theta)


def test_reinforce_step_is_the_likelihood_ratio_gradient(short_env: gym.Env[Any, Any]) -> None:
    # One REINFORCE step without baseline moves θ by lr * R * ∇log Φ(h|θ).
    policy = ReactivePolicy(5, 2)
    env = short_env
    rng = np.random.default_rng(5)
    records = list(
        iter_learn(env, policy, 1, algorithm="reinforce", lr=0.2, baseline=False, seed=rng)
    )
    r = records[0]
    # replay the trial from the same generator stream: θ0, pick_sample's draw, the episode
    rng2 = np.random.default_rng(5)
    theta0 = policy.random_params(rng2)
    rng2.random()
    episode = scarce.sample(env, policy, theta0, rng2)
    np.testing.assert_array_equal(r.theta, theta0)  # REINFORCE tries θ* itself
    assert r.ret == episode.ret
    proxy = scarce.Proxy(policy, "is")
    proxy.add(theta0, episode)
    grad = scarce.weighted_score(policy, theta0, proxy.experience, np.array([episode.ret]))
    np.testing.assert_allclose(r.theta_star, theta0 + 0.2 * grad, rtol=1e-12, atol=1e-12)


def test_full_optimizer_never_returns_worse_than_warm_start(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    proxy = scarce.Proxy(policy)
    add_random_trials(proxy, short_env, 6, rng)
    warm = policy.random_params(rng)
    theta, est = FullOptimizer(restarts=1)(proxy, warm, 6, rng)
    assert est.value >= proxy.value(warm) - 1e-12
    assert est.value == pytest.approx(proxy.value(theta))


def test_min_ess_blocks_single_trajectory_jumps(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(1)
    proxy = scarce.Proxy(policy)
    add_random_trials(proxy, short_env, 10, rng)
    warm = policy.uniform_params()
    base = proxy.evaluate(warm)
    _, guarded = FullOptimizer(restarts=2, min_ess=base.ess)(proxy, warm, 10, rng)
    assert guarded.ess >= base.ess - 1e-9


def test_grid_search_finds_the_bandit_endpoint() -> None:
    policy = ReactivePolicy(1, 2, floor=0.2)
    proxy = scarce.Proxy(policy)
    rng = np.random.default_rng(0)
    env = scarce.make("bandit-hf")
    add_random_trials(proxy, env, 20, rng)
    theta, est = GridSearch()(proxy, policy.uniform_params(), 20, rng)
    p = policy.probabilities(theta)[0, 0, 0, 0]
    assert p == pytest.approx(0.1) or p == pytest.approx(0.9)
    grid = np.linspace(0.1, 0.9, 17)
    values = [proxy.value(policy.params(np.array([[q, 1 - q]]))) for q in grid]
    assert est.value >= max(values) - 1e-12


def test_hidden_treasure_blind_beats_greedy() -> None:
    # Paper §4.1: on HT, p* = 0 (blind sampling) learns a better policy than p* = 1.
    # bandit_curve is learn's exact O(1)-per-trial form (tests/test_sweep.py checks it).
    from scarce.experiments.bandit import bandit_curve

    model = scarce.get_model("bandit-ht")
    policy = ReactivePolicy(1, 2, floor=0.2)
    values = {}
    for p_star in (0.0, 1.0):
        values[p_star] = np.array(
            [
                bandit_curve(model, policy, 100, p_star, np.random.default_rng(s))[-1]
                for s in range(200)
            ]
        )
    diff = values[0.0].mean() - values[1.0].mean()
    se = np.sqrt(values[0.0].var(ddof=1) / 200 + values[1.0].var(ddof=1) / 200)
    assert diff > 3 * se, (values[0.0].mean(), values[1.0].mean(), se)


def test_model_free_env_reports_no_exact_value(short_env: gym.Env[Any, Any]) -> None:
    class Hidden(gym.Wrapper):  # type: ignore[type-arg]
        @property
        def unwrapped(self):  # type: ignore[no-untyped-def]
            return self

    env = Hidden(short_env)
    result = learn(env, ReactivePolicy(5, 2), 3, seed=0)
    assert result.exact_value is None and np.all(np.isnan(result.curve))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"p_star": 1.5}, r"p_star must be in \[0, 1\], got 1.5"),
        ({"n_samples": -1}, r"n_samples must be a non-negative integer, got -1"),
        ({"n_samples": 0}, r"n_samples must be >= 1"),
        (
            {"algorithm": "ppo"},
            r"unknown algorithm 'ppo'; choose one of proxy, proxy-gradient, reinforce",
        ),
        ({"estimator": "xx"}, r"unknown estimator 'xx'"),
        ({"explore": "greedy"}, r"unknown explore strategy 'greedy'; choose one of uniform, local"),
        ({"explore": "local", "explore_scale": 0.0}, r"scale must be > 0, got 0.0"),
        ({"lcb": -1.0}, r"lcb must be >= 0, got -1.0"),
        ({"explore_bonus": -1.0}, r"explore_bonus must be >= 0 or None \(random order\), got -1"),
        ({"tol": 0.0}, r"tol must be in \(0, 1\), got 0.0"),
        ({"restarts": -1}, r"restarts must be a non-negative integer, got -1"),
        ({"policy": FiniteStateController(4, 2, 2)}, r"policy sizes \(O=4, A=2\) do not match"),
        ({"window": -1}, r"window must be a number of decisions >= 0 \(0: all of them\), got -1"),
        ({"window": 2.5}, r"window must be a number of decisions >= 0 \(0: all of them\), got 2.5"),
        (
            {"window": 3, "estimator": "wis"},
            r"window weighs each step by its last decisions, so it needs a per-decision "
            r"estimator \(pdis, pdwis, pdwis-floor or pdwis-dr\), not 'wis'",
        ),
        ({"window": 3, "estimator": "auto"}, r"needs a per-decision estimator .* not 'auto'"),
        ({"window": 3, "algorithm": "reinforce"}, r"window=3 applies to the proxy's estimators"),
        ({"control": "fitted"}, r"unknown control 'fitted'; choose one of table, model"),
        (
            {"control": "model", "estimator": "pdwis"},
            r"control='model' is pdwis-dr's control variate: pass estimator='pdwis-dr' "
            r"\(algorithm proxy or proxy-gradient\), or control='table'",
        ),
        ({"control": "model", "algorithm": "reinforce"}, r"control='model' is pdwis-dr's"),
        ({"control": "model", "model_states": 0}, r"model_states must be a positive int"),
        ({"model_restarts": -1}, r"model_restarts must be a non-negative int"),
        ({"model_lean": 1.0}, r"model_lean must be in \[0, 1\) \(0: plain random starts"),
        ({"model_history": -1}, r"model_history must be an int >= 0 \(0: random starts"),
        (
            {"model_history": 1, "model_lean": 0.5},
            r"model_history=1 starts EM from the trials' histories, which lean=0.5 does not",
        ),
        ({"model_gradient": 1.5}, r"model_gradient must be in \[0, 1\], got 1.5"),
        (
            {"model_gradient": 0.5, "control": "table"},
            r"model_gradient=0.5 blends the fitted model's gradient into proxy-gradient's "
            r"Adam steps: it needs algorithm='proxy-gradient' with control='model' "
            r"\(estimator pdwis-dr\); pass model_gradient=0 otherwise",
        ),
        (
            {"model_gradient": 0.5, "algorithm": "proxy", "estimator": "pdwis-dr"},
            r"model_gradient=0.5 blends",
        ),
        ({"snr": -1.0}, r"snr must be >= 0, got -1.0"),
        (
            {"init_scale": 0.0},
            r"init_scale must be a positive number, got 0.0 \(the uniform controller, 0, is a "
            r"saddle: its memory states cannot be told apart\)",
        ),
        ({"init_scale": float("inf")}, r"init_scale must be a positive number, got inf"),
        (
            {"snr": 3.0, "estimator": "pdwis"},
            r"snr=3.0 weighs proxy-gradient's Adam steps by the pdwis-dr gradient's noise: it "
            r"needs algorithm='proxy-gradient' with estimator='pdwis-dr'; pass snr=0 otherwise",
        ),
        ({"snr": 3.0, "algorithm": "proxy", "estimator": "pdwis-dr"}, r"snr=3.0 weighs"),
        ({"beta2": 1.0}, r"beta2 must be in \[0, 1\), got 1.0"),
        (
            {"beta2": 0.9, "algorithm": "proxy"},
            r"beta2=0.9 is the decay of proxy-gradient's Adam steps; proxy takes no Adam "
            r"steps: leave it unset",
        ),
        ({"model_test": -1.0}, r"model_test must be >= 0, got -1.0"),
        ({"noise_draws": 0}, r"noise_draws must be a positive integer, got 0"),
        ({"noise_draws": 0, "algorithm": "proxy"}, r"noise_draws must be a positive integer"),
        ({"model_test": float("nan")}, r"model_test must be >= 0, got nan"),
        (
            {"model_test": 3.0, "control": "table"},
            r"model_test=3.0 tests the fitted model's gradient in proxy-gradient's Adam steps: "
            r"it needs algorithm='proxy-gradient' with control='model' \(estimator pdwis-dr\); "
            r"pass model_test=0 otherwise",
        ),
        (
            {"model_test": 3.0, "algorithm": "proxy", "estimator": "pdwis-dr"},
            r"model_test=3.0 tests",
        ),
        (
            {"model_test": 3.0, "snr": 3.0},
            r"model_test chooses between the model's step and the estimate's: pass "
            r"model_gradient, model_shrink and snr as 0 with it",
        ),
        ({"model_fallback": -1.0}, r"model_fallback must be >= 0, got -1.0"),
        ({"model_fallback": float("nan")}, r"model_fallback must be >= 0, got nan"),
        (
            {"model_fallback": 1.0, "model_test": 0.0},
            r"model_fallback takes the model's step where model_test cannot confirm it: "
            r"pass model_test > 0 with it, or model_fallback=0",
        ),
        (
            {"model_fallback": 1.0, "control": "table"},
            r"model_fallback=1.0 takes the fitted model's untested gradient in "
            r"proxy-gradient's Adam steps: it needs algorithm='proxy-gradient' with "
            r"control='model' \(estimator pdwis-dr\); pass model_fallback=0 otherwise",
        ),
        ({"stall_restarts": -1}, r"stall_restarts must be a non-negative integer, got -1"),
        ({"stall_judge": "mean"}, r"unknown stall_judge 'mean'; choose one of returns, estimate"),
        ({"stall_restarts": 1.5}, r"stall_restarts must be a non-negative integer, got 1.5"),
        (
            {"trial_seed": -1},
            r"trial_seed must be None or an integer >= 0 \(the seed of each trial's own "
            r"noise\), got -1",
        ),
        ({"trial_seed": 1.5}, r"trial_seed must be None or an integer >= 0 .*got 1.5"),
        ({"trial_seed": True}, r"trial_seed must be None or an integer >= 0 .*got True"),
        (
            {"stall_restarts": 2, "algorithm": "proxy"},
            r"stall_restarts=2 restarts proxy-gradient's Adam climb; proxy takes no Adam "
            r"steps: pass stall_restarts=0 or algorithm='proxy-gradient'",
        ),
        (
            {"model_plans": "25"},
            r"model_plans must be a tuple of trial counts such as \(25, 40, 60\), got '25'",
        ),
        (
            {"model_plans": (25, 0)},
            r"model_plans must hold positive integers \(the trial count at which to plan\), "
            r"got 0 in \(25, 0\)",
        ),
        ({"model_plans": (2.5,)}, r"model_plans must hold positive integers .*got 2.5"),
        (
            {"model_plans": (5,), "control": "table"},
            r"model_plans=\(5,\) plans in the fitted model of proxy-gradient's control "
            r"variate: pass algorithm='proxy-gradient' with control='model' \(and "
            r"estimator='pdwis-dr'\), or model_plans=\(\)",
        ),
        ({"model_plans": (5,), "algorithm": "proxy"}, r"model_plans=\(5,\) plans in the fitted"),
        (
            {"model_plan_restarts": -1},
            r"model_plan_restarts must be a non-negative integer, got -1",
        ),
        (
            {"model_plan_restarts": 3, "control": "table"},
            r"model_plan_restarts=3 fits the model that proxy-gradient's plans are made in: it "
            r"needs algorithm='proxy-gradient' with control='model' \(estimator pdwis-dr\); "
            r"pass model_plan_restarts=0 otherwise",
        ),
        ({"model_plan_restarts": 3, "algorithm": "proxy"}, r"model_plan_restarts=3 fits the"),
        ({"model_plan_iter": 0}, r"model_plan_iter must be a positive integer, got 0"),
        ({"model_plan_history": -1}, r"model_plan_history must be an int >= 0 \(0: random"),
    ],
)
def test_bad_input(kwargs: dict[str, Any], message: str, short_env: gym.Env[Any, Any]) -> None:
    args: dict[str, Any] = {"policy": ReactivePolicy(5, 2), "n_samples": 2}
    args.update(kwargs)
    policy = args.pop("policy")
    n = args.pop("n_samples")
    with pytest.raises(ValueError, match=message):
        learn(short_env, policy, n, **args)


def test_trial_seed_gives_every_trial_its_own_noise(short_env: gym.Env[Any, Any]) -> None:
    # common random numbers: trial i's episode is sample(θ_i, trial_rng(seed, i)), whatever
    # the learner drew; without trial_seed the trials draw from the learner's stream
    policy = FiniteStateController(5, 2, 2)
    for options in ({}, {"algorithm": "proxy"}):
        result = learn(short_env, policy, 8, seed=3, trial_seed=11, **options)
        for i, record in enumerate(result.records, 1):
            again = scarce.sample(short_env, policy, record.theta, trial_rng(11, i))
            assert again.ret == record.ret, (options, i)
    plain = learn(short_env, policy, 8, seed=3)
    crn = learn(short_env, policy, 8, seed=3, trial_seed=11)
    assert np.array_equal(plain.records[0].theta, crn.records[0].theta)  # the learner's draw
    assert [r.ret for r in plain.records] != [r.ret for r in crn.records]
    with pytest.raises(ValueError, match="i must be a non-negative integer, got -1"):
        trial_rng(0, -1)


def test_iter_learn_checks_arguments_when_called(short_env: gym.Env[Any, Any]) -> None:
    with pytest.raises(ValueError, match=r"p_star must be in \[0, 1\]"):
        iter_learn(short_env, ReactivePolicy(5, 2), 3, p_star=-0.1)  # no next() needed


def test_local_explore_perturbs_theta_star_by_the_stated_scale() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    star = policy.random_params(rng)
    proxy = scarce.Proxy(policy)
    draws = [LocalExplore(p_star=0.0, scale=0.7)(policy, proxy, star, 1, rng) for _ in range(400)]
    noise = np.array([th - star for th, exploit in draws if not exploit])
    assert len(noise) == 400
    # 400 × 40 normal draws: the sample sd is within 3 % of 0.7, the mean near 0
    assert np.std(noise) == pytest.approx(0.7, rel=0.03)
    assert abs(np.mean(noise)) < 4 * 0.7 / np.sqrt(noise.size)


def test_mixed_explore_frequencies() -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(1)
    star = np.full(policy.n_params, 3.0)
    proxy = scarce.Proxy(policy)
    pick = MixedExplore(p_star=0.2, p_local=0.5, scale=0.1)
    kinds = {"star": 0, "local": 0, "uniform": 0}
    n = 4000
    for _ in range(n):
        th, exploit = pick(policy, proxy, star, 1, rng)
        if exploit:
            kinds["star"] += 1
        elif np.max(np.abs(th - star)) < 1.0:
            kinds["local"] += 1
        else:
            kinds["uniform"] += 1
    for kind, p in (("star", 0.2), ("local", 0.4), ("uniform", 0.4)):
        assert abs(kinds[kind] / n - p) < 4 * np.sqrt(p * (1 - p) / n), kinds


def test_schedule_rises_from_start_to_end() -> None:
    sched = ScheduledExplore(start=0.1, end=0.9, ramp=5)
    assert [round(sched.p_star_at(i), 10) for i in (1, 3, 5, 50)] == [0.1, 0.5, 0.9, 0.9]
    assert isinstance(explorer("schedule", p_star=0.5), ScheduledExplore)
    assert explorer("uniform", p_star=0.3) == UniformExplore(0.3)
    assert explorer("local", p_star=0.3, scale=2.0) == LocalExplore(0.3, 2.0)


@pytest.mark.parametrize("explore", ["local", "rows", "coordinate", "mixture", "schedule"])
def test_new_strategies_store_their_behaviour_policies_and_are_reproducible(
    explore: str, short_env: gym.Env[Any, Any]
) -> None:
    policy = FiniteStateController(5, 2, 2)
    seen: list[np.ndarray] = []

    def remember(proxy: scarce.Proxy, theta: np.ndarray, episode: scarce.Episode) -> scarce.Proxy:
        seen.append(theta)
        proxy.add(theta, episode)
        return proxy

    config = scarce.LearnConfig(algorithm="proxy", explore=explore, lcb=1.0)
    a = learn(short_env, policy, 8, config, seed=3, add_data=remember)
    b = learn(short_env, policy, 8, config, seed=3)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(np.array([r.theta for r in a.records]), np.array(seen))


def test_lcb_optimizer_prefers_well_supported_policies(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(4)
    proxy = scarce.Proxy(policy)
    add_random_trials(proxy, short_env, 12, rng)
    warm = policy.uniform_params()
    plain_theta, plain = FullOptimizer(restarts=2)(proxy, warm, 12, np.random.default_rng(5))
    _, bounded = FullOptimizer(restarts=2, lcb=2.0)(proxy, warm, 12, np.random.default_rng(5))
    # the plain optimiser maximises V; the LCB one trades some V for a larger ESS
    assert plain.value >= bounded.value - 1e-9
    assert bounded.lower_bound(2.0) >= proxy.evaluate(plain_theta).lower_bound(2.0) - 1e-9
    assert bounded.ess >= plain.ess - 1e-9


def test_row_explore_changes_one_or_two_decision_rules() -> None:
    from scarce.learning import RowExplore

    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(2)
    star = policy.random_params(rng)
    proxy = scarce.Proxy(policy)
    pick = RowExplore(p_star=0.0, p_two=0.3)
    changed = []
    for _ in range(2000):
        th, exploit = pick(policy, proxy, star, 1, rng)
        assert not exploit
        diff = (th != star).reshape(policy.n_memory * policy.n_obs, -1)
        rows = diff.any(axis=1)
        # a changed row is redrawn whole; the others are θ*'s exactly
        assert np.all(diff[rows].all(axis=1))
        changed.append(int(rows.sum()))
    counts = np.bincount(changed, minlength=3)
    assert counts[0] == 0 and counts[1] + counts[2] == 2000
    assert abs(counts[2] / 2000 - 0.3) < 4 * np.sqrt(0.3 * 0.7 / 2000)
    assert explorer("rows", p_star=0.4) == RowExplore(0.4)


def test_coordinate_explore_tries_each_one_rule_neighbour_once(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import CoordinateExplore

    env = short_env
    policy = FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(7)
    star = policy.random_params(rng)
    proxy = scarce.Proxy(policy)
    pick = CoordinateExplore(bound=10.0)
    theta, exploit = pick(policy, proxy, star, 1, rng)
    assert exploit and np.array_equal(theta, star)
    episode = scarce.sample(env, policy, theta, rng)
    proxy.add(theta, episode)
    used = set((episode.memories[:-1] * 5 + episode.observations).tolist())
    best = star.reshape(-1, policy.n_choices).argmax(axis=1)
    seen = set()
    for _ in range(len(used) * (policy.n_choices - 1)):
        th, exploit = pick(policy, proxy, star, 2, rng)
        assert not exploit
        rows = np.flatnonzero((th != star).reshape(-1, policy.n_choices).any(axis=1))
        assert rows.size == 1 and int(rows[0]) in used
        row = th.reshape(-1, policy.n_choices)[rows[0]]
        choice = int(np.argmax(row))
        assert choice != best[rows[0]] and row[choice] == 10.0 and np.sum(row == -10.0) == 3
        seen.add((int(rows[0]), choice))
    assert len(seen) == len(used) * (policy.n_choices - 1)  # no neighbour twice
    th, exploit = pick(policy, proxy, star, 3, rng)  # then random redraws of a row
    assert not exploit and (th != star).any()
    changed = star + 1.0
    assert pick(policy, proxy, changed, 4, rng) == (pytest.approx(changed), True)


def test_the_package_face_has_the_strategies_and_learn_is_the_function() -> None:
    from scarce import CoordinateExplore, FullOptimizer, LearnConfig, keep_all  # noqa: F401

    assert callable(scarce.learn) and scarce.learn is scarce.learning.learn
    assert scarce.learning.FullOptimizer is FullOptimizer
    # the routines and their wrappers are on the package face too (types and helpers need not be)
    interfaces = {"AddData", "LearnOptions", "Optimize", "PickSample", "Routines", "Stateful"}
    helpers = {"first_near_max", "fitted_model_gradient", "fitted_model_plan", "ModelPlan"}
    helpers.add("fitted_value")
    helpers.add("is_one_dimensional")
    missing = set(scarce.learning.__all__) - set(scarce.__all__) - interfaces - helpers
    assert not missing, f"on scarce.learning but not on scarce: {sorted(missing)}"


def test_learn_options_list_every_config_field() -> None:
    from scarce.learning.config import CONFIG_FIELDS, LearnOptions

    assert set(LearnOptions.__annotations__) == set(CONFIG_FIELDS)
    doc = scarce.iter_learn.__doc__ or ""
    unnamed = [f for f in CONFIG_FIELDS if f"``{f}``" not in doc]
    assert not unnamed, f"iter_learn's docstring does not name {unnamed}"


def test_config_or_keywords_give_the_same_run_and_typos_fail(short_env: gym.Env[Any, Any]) -> None:
    env, policy = short_env, FiniteStateController(5, 2, 2)
    config = scarce.LearnConfig(explore="uniform", p_star=0.3, restarts=1)
    a = learn(env, policy, 6, config, seed=2)
    b = learn(env, policy, 6, explore="uniform", p_star=0.3, restarts=1, seed=2)
    assert np.array_equal(a.theta, b.theta) and a.estimate == b.estimate
    with pytest.raises(TypeError, match="p_sta"):
        learn(env, policy, 2, p_sta=0.5)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="pass either config or keyword options, not both"):
        learn(env, policy, 2, config, lcb=1.0)


def test_a_stateful_routine_reused_across_runs_starts_afresh(short_env: gym.Env[Any, Any]) -> None:
    # GradientStep remembers the returns of its run (its baseline); the loop resets it
    from scarce.learning import GradientStep

    env, policy = short_env, FiniteStateController(5, 2, 2)
    shared = GradientStep(0.1)
    learn(env, policy, 8, seed=1, optimize=shared, algorithm="reinforce")
    again = learn(env, policy, 8, seed=5, optimize=shared, algorithm="reinforce")
    new = learn(env, policy, 8, seed=5, optimize=GradientStep(0.1), algorithm="reinforce")
    assert np.array_equal(again.theta, new.theta)


def test_per_decision_learning_with_a_lower_bound(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    result = learn(short_env, policy, 12, algorithm="proxy", estimator="pdwis", lcb=1.0, seed=3)
    assert len(result.records) == 12 and np.isfinite(result.estimate)
    assert all(r.ess > 0 for r in result.records)


def test_coordinate_explore_with_kappa_tries_the_most_promising_neighbour_first(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import CoordinateExplore

    rng = np.random.default_rng(11)
    proxy = random_trials_proxy(short_env, 12, rng)  # so the neighbours' estimates differ
    policy = proxy.policy
    star = proxy.behaviour_thetas[-1].copy()
    kappa = 0.5
    pick = CoordinateExplore(kappa=kappa)
    assert pick(policy, proxy, star, 1, rng)[1]  # the new θ* first
    proxy.add(star, scarce.sample(short_env, policy, star, rng))
    spread = float(np.std(proxy.experience.returns, ddof=1))
    tried: set[bytes] = set()
    for i in range(2, 6):
        theta, exploit = pick(policy, proxy, star, i, rng)
        assert not exploit
        # the naive score of every neighbour not yet tried: estimate + κ·s/√ESS
        n_rows = policy.n_memory * policy.n_obs
        used = np.unique(
            proxy.experience.memories[-1, : int(proxy.experience.lengths[-1])] * 5
            + proxy.experience.observations[-1, : int(proxy.experience.lengths[-1])]
        )
        best = star.reshape(n_rows, -1).argmax(axis=1)
        scores = {}
        for r in used:
            for c in range(policy.n_choices):
                if c == best[r]:
                    continue
                nb = star.reshape(n_rows, -1).copy()
                nb[r], nb[r, c] = -10.0, 10.0
                key = nb.reshape(-1).tobytes()
                if key in tried:
                    continue
                est = proxy.evaluate(nb.reshape(-1), gradient=False)
                scores[key] = est.value + kappa * spread / np.sqrt(est.ess)
        assert scores[theta.tobytes()] == pytest.approx(max(scores.values()), rel=1e-12)
        tried.add(theta.tobytes())
    # asked ahead, before any trial is told: nothing to rank by yet, random order, no error
    empty, ahead = scarce.Proxy(policy), CoordinateExplore(kappa=1.0)
    assert ahead(policy, empty, star, 1, rng)[1]
    theta, exploit = ahead(policy, empty, star, 2, rng)
    assert not exploit and (theta != star).any()
    with pytest.raises(ValueError, match="kappa"):
        CoordinateExplore(kappa=-1.0)


def test_adam_step_climbs_the_proxy_gradient_as_adam_by_hand(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import AdamStep
    from scarce.policies.likelihood import action_entropy

    rng = np.random.default_rng(2)
    proxy = random_trials_proxy(short_env, 10, rng)
    policy = proxy.policy
    step = AdamStep(lr=0.2, steps=3, bound=4.0)
    theta = policy.random_params(rng).clip(-4.0, 4.0)
    m = v = np.zeros_like(theta)
    expected, got, t = theta.copy(), theta.copy(), 0
    for call in range(2):  # the moments carry over from one call to the next
        got, est = step(proxy, got, call + 1, rng)
        for _ in range(3):
            g = proxy.evaluate(expected).gradient
            t += 1
            m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g**2
            update = 0.2 * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-12)
            expected = np.clip(expected + update, -4.0, 4.0)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        assert est.value == proxy.evaluate(got).value
    assert np.abs(got).max() <= 4.0 and np.any(np.abs(got) == 4.0)  # the box binds
    step.reset()  # a new run: the moments start from zero again
    fresh = AdamStep(lr=0.2, steps=3, bound=4.0)
    assert np.array_equal(step(proxy, theta, 1, rng)[0], fresh(proxy, theta, 1, rng)[0])
    one, _ = AdamStep(lr=0.2, bound=4.0)(proxy, theta, 1, rng)
    g = proxy.evaluate(theta).gradient
    sign = np.clip(theta + 0.2 * np.sign(g), -4.0, 4.0)  # t = 1: a step of lr · sign(g)
    np.testing.assert_allclose(one, sign, rtol=0, atol=1e-9)
    # an entropy bonus: the gradient of V + tau * sd(returns) * H, H the mean action entropy
    bonus, _ = AdamStep(lr=0.2, bound=4.0, entropy=0.5)(proxy, theta, 1, rng)
    tau = 0.5 * np.std(proxy.experience.returns)
    g_h = g + tau * action_entropy(policy, theta)[1]
    assert not np.array_equal(np.sign(g_h), np.sign(g))  # the bonus matters here
    np.testing.assert_allclose(bonus, np.clip(theta + 0.2 * np.sign(g_h), -4.0, 4.0), atol=1e-9)
    for bad, match in [
        ({"lr": 0.0}, "lr"),
        ({"steps": 0}, "steps"),
        ({"bound": -1.0}, "bound"),
        ({"entropy": -0.1}, r"entropy must be >= 0, got -0.1"),
    ]:
        with pytest.raises(ValueError, match=match):
            AdamStep(**bad)  # type: ignore[arg-type]


def test_adam_step_blends_the_model_gradient_into_the_estimate_gradient(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import AdamStep, fitted_model_gradient
    from scarce.planning import exact_value_and_gradient

    rng = np.random.default_rng(3)
    proxy = known_model_proxy(short_env, FiniteStateController(5, 2, 2), 8, rng)
    model = proxy.control.model if isinstance(proxy.control, scarce.ModelControl) else None
    assert model is not None
    policy = proxy.policy
    theta = policy.random_params(rng).clip(-4.0, 4.0)
    # with a known model: the exact gradient over the trials' 12 steps, not the estimate's
    exact = exact_value_and_gradient(model, policy, theta, 12)[1]
    np.testing.assert_allclose(fitted_model_gradient(proxy, theta), exact, rtol=1e-12)
    g = proxy.evaluate(theta).gradient
    for a in (0.0, 0.5, 1.0):  # the first Adam step is lr · b / |b| of the blend b
        got, est = AdamStep(lr=0.2, bound=4.0, model_gradient=a)(proxy, theta, 1, rng)
        b = (1 - a) * g + a * exact
        step = 0.2 * b / (np.abs(b) + 1e-12)
        np.testing.assert_allclose(got, np.clip(theta + step, -4.0, 4.0), atol=1e-9)
        assert est.value == proxy.evaluate(got).value  # the estimate stays the proxy's
    assert not np.array_equal(np.sign(g), np.sign(exact))  # the blend matters here
    # a fitted model: the gradient in the proxy's current fit
    fitted = scarce.Proxy(
        policy, estimator="pdwis-dr", control=scarce.ModelControl(states=3, restarts=1)
    )
    add_random_trials(fitted, short_env, 5, rng)
    grad = fitted_model_gradient(fitted, theta)
    fit = fitted.fitted_model
    assert fit is not None
    np.testing.assert_allclose(grad, exact_value_and_gradient(fit.model, policy, theta, 12)[1])
    table = scarce.Proxy(policy, estimator="pdwis-dr")
    add_random_trials(table, short_env, 2, rng)
    with pytest.raises(ValueError, match=r"model_gradient needs the proxy's model control"):
        AdamStep(model_gradient=0.5)(table, theta, 1, rng)
    with pytest.raises(ValueError, match=r"model_gradient must be in \[0, 1\], got -0.1"):
        AdamStep(model_gradient=-0.1)
    # LearnConfig: off by default, and reaches proxy-gradient's Adam step when given
    assert scarce.LearnConfig().model_gradient == 0.0
    assert scarce.LearnConfig(algorithm="proxy").model_gradient == 0.0
    step = _adam_of(scarce.LearnConfig(model_gradient=0.25), policy)
    assert isinstance(step, AdamStep) and step.model_gradient == 0.25
    assert scarce.LearnConfig().snr == 0.0
    step = _adam_of(scarce.LearnConfig(snr=3.0), policy)
    assert isinstance(step, AdamStep) and step.snr == 3.0
    step = _adam_of(scarce.LearnConfig(beta2=0.5), policy)
    assert isinstance(step, AdamStep) and step.beta2 == 0.5
    assert scarce.LearnConfig(algorithm="proxy", beta2=0.999).beta2 == 0.999  # Adam's: allowed
    step = _adam_of(scarce.LearnConfig(model_test=3.0), policy)
    assert isinstance(step, AdamStep) and step.model_test == 3.0
    own = scarce.learning.config.ALGORITHM_DEFAULTS["proxy-gradient"].model_test
    assert scarce.LearnConfig().model_test == own
    # off wherever the model's test cannot run: no model, or a blend of it asked for
    assert scarce.LearnConfig(control="table").model_test == 0.0
    assert scarce.LearnConfig(algorithm="proxy").model_test == 0.0
    assert scarce.LearnConfig(snr=3.0).model_test == 0.0
    step = _adam_of(scarce.LearnConfig(noise_draws=3), policy)
    assert isinstance(step, AdamStep) and step.noise_draws == 3
    # the fallback: the algorithm's own with the test, off without it
    own_c = scarce.learning.config.ALGORITHM_DEFAULTS["proxy-gradient"].model_fallback
    assert own_c > 0 and scarce.LearnConfig().model_fallback == own_c
    assert scarce.LearnConfig(model_test=0.0).model_fallback == 0.0
    assert scarce.LearnConfig(control="table").model_fallback == 0.0
    assert scarce.LearnConfig(algorithm="proxy").model_fallback == 0.0
    step = _adam_of(scarce.LearnConfig(model_fallback=2.5), policy)
    assert isinstance(step, AdamStep) and step.model_fallback == 2.5
    step = _adam_of(scarce.LearnConfig(model_fallback=0.0), policy)
    assert isinstance(step, AdamStep) and (step.model_test, step.model_fallback) == (3.0, 0.0)


def _adam_of(config: scarce.LearnConfig, policy: FiniteStateController) -> Any:
    """The AdamStep of ``config``'s routines (inside the default StallRestart)."""
    from scarce.learning import StallRestart

    step = config.routines(policy).optimize
    return step.inner if isinstance(step, StallRestart) else step


def _true_model_proxy(env: gym.Env[Any, Any], k: int, rng: np.random.Generator) -> scarce.Proxy:
    """A pdwis-dr proxy of an FSC-2 with the true model as its control, ``k`` random trials."""
    model = scarce.envs.registry.model_of(env)
    assert model is not None
    proxy = scarce.Proxy(
        FiniteStateController(5, 2, 2),
        estimator="pdwis-dr",
        control=scarce.ModelControl(model=model),
    )
    add_random_trials(proxy, env, k, rng)
    return proxy


def test_adam_step_weighs_each_step_by_the_gradient_noise(short_env: gym.Env[Any, Any]) -> None:
    from scarce.learning import AdamStep, fitted_model_gradient

    rng = np.random.default_rng(4)
    proxy = _true_model_proxy(short_env, 8, rng)
    policy = proxy.policy
    theta = policy.random_params(rng).clip(-4.0, 4.0)
    noise = proxy.gradient_noise(theta, np.random.default_rng(9), draws=8)
    g, var = noise.gradient, noise.variance
    # snr = c: the first step is lr · sign(g) · g² / (g² + c·var), the same sign draws
    step = AdamStep(lr=0.2, bound=4.0, snr=2.0)
    got, _ = step(proxy, theta, 1, np.random.default_rng(9))
    share = g * g / (g * g + 2.0 * var)
    assert share.min() < 0.1 and share.max() > 0.5  # some coordinates are mostly noise here
    adam = 0.2 * share * g / (np.abs(g) + 1e-12)  # t = 1: Adam's m / sqrt(v) is g / |g|
    np.testing.assert_allclose(got, np.clip(theta + adam, -4, 4), atol=1e-9)
    floored, _ = AdamStep(lr=0.2, bound=4.0, snr=2.0, snr_floor=0.25)(
        proxy, theta, 1, np.random.default_rng(9)
    )  # at least a quarter of every step
    adam = 0.2 * (0.25 + 0.75 * share) * g / (np.abs(g) + 1e-12)
    np.testing.assert_allclose(floored, np.clip(theta + adam, -4, 4), atol=1e-9)
    # model_shrink = c: alpha = min(1, c·tr(var) / |g - g_M|²) toward the model's gradient
    g_model = fitted_model_gradient(proxy, theta)
    gap = float(np.sum((g - g_model) ** 2))
    for c in (0.1, 1e6):
        shrink = AdamStep(lr=0.2, bound=4.0, model_shrink=c)
        got, _ = shrink(proxy, theta, 1, np.random.default_rng(9))
        a = min(1.0, c * noise.trace / gap)
        assert shrink.alphas == (a,)
        b = g + a * (g_model - g)
        np.testing.assert_allclose(
            got, np.clip(theta + 0.2 * b / (np.abs(b) + 1e-12), -4, 4), atol=1e-9
        )
        shrink.reset()
        assert shrink.alphas == ()
    assert 0.0 < min(1.0, 0.1 * noise.trace / gap) < 1.0  # c = 0.1 blends, 1e6 takes the model
    for bad, match in [
        ({"snr": -1.0}, r"snr must be >= 0, got -1.0"),
        ({"model_shrink": -1.0}, r"model_shrink must be >= 0, got -1.0"),
        (
            {"model_shrink": 1.0, "model_gradient": 0.5},
            r"model_gradient fixes the model's share and model_shrink chooses it",
        ),
        ({"noise_draws": 0}, r"noise_draws must be a positive integer, got 0"),
        ({"snr_floor": 1.5}, r"snr_floor must be in \[0, 1\], got 1.5"),
    ]:
        with pytest.raises(ValueError, match=match):
            AdamStep(**bad)  # type: ignore[arg-type]


def test_adam_step_model_test_takes_the_models_step_only_when_the_trials_confirm_it(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import AdamStep, fitted_model_gradient

    rng = np.random.default_rng(6)
    proxy = _true_model_proxy(short_env, 12, rng)
    theta = proxy.policy.random_params(rng).clip(-4.0, 4.0)
    g_model = fitted_model_gradient(proxy, theta)  # the true model's: the exact gradient
    noise = proxy.gradient_noise(theta, np.random.default_rng(9), draws=8)
    # the model's direction at the estimate's length; t = 1: Adam's step along g is sign(g)
    g_model = g_model * np.linalg.norm(noise.gradient) / np.linalg.norm(g_model)
    d = g_model / (np.abs(g_model) + 1e-12)
    z = float(noise.gradient @ d) / np.sqrt(noise.along(d))
    assert z > 0.5  # the trials agree with the exact gradient here
    plain, _ = AdamStep(lr=0.2, bound=4.0)(proxy, theta, 1, np.random.default_rng(9))
    for z0, expect, share in ((z / 2, np.clip(theta + 0.2 * d, -4, 4), 1.0), (2 * z, plain, 0.0)):
        step = AdamStep(lr=0.2, bound=4.0, model_test=z0)
        got, _ = step(proxy, theta, 1, np.random.default_rng(9))
        np.testing.assert_allclose(got, expect, atol=1e-9)
        assert step.alphas == (share,)
    assert not np.allclose(plain, np.clip(theta + 0.2 * d, -4, 4))  # the two steps differ
    for bad, match in [
        ({"model_test": -1.0}, r"model_test must be >= 0, got -1.0"),
        ({"beta2": 1.0}, r"beta2 must be in \[0, 1\), got 1.0"),
        ({"beta1": -0.1}, r"beta1 must be in \[0, 1\), got -0.1"),
        ({"model_test": 2.0, "snr": 1.0}, r"model_test chooses between the model's step"),
    ]:
        with pytest.raises(ValueError, match=match):
            AdamStep(**bad)  # type: ignore[arg-type]


def test_adam_step_model_fallback_takes_the_models_step_where_the_test_lacks_power(
    short_env: gym.Env[Any, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    import scarce.learning.optimize as optimize
    from scarce.learning import AdamStep, fitted_model_gradient

    rng = np.random.default_rng(6)
    proxy = _true_model_proxy(short_env, 12, rng)
    theta = proxy.policy.random_params(rng).clip(-4.0, 4.0)
    g_model = fitted_model_gradient(proxy, theta)
    noise = proxy.gradient_noise(theta, np.random.default_rng(9), draws=8)
    g_model = g_model * np.linalg.norm(noise.gradient) / np.linalg.norm(g_model)
    d = g_model / (np.abs(g_model) + 1e-12)  # t = 1: Adam's step along the model is sign(g)
    z = float(noise.gradient @ d) / np.sqrt(noise.along(d))
    ratio = float(noise.gradient @ noise.gradient) / noise.trace  # the estimate's length
    assert z > 0.5
    plain, _ = AdamStep(lr=0.2, bound=4.0)(proxy, theta, 1, np.random.default_rng(9))
    model_step = np.clip(theta + 0.2 * d, -4, 4)
    assert not np.allclose(plain, model_step)
    # the test (z0 = 2z) fails; the fallback takes the model's step iff ‖g‖² <= c tr Σ
    for c, expect, share in ((2 * ratio, model_step, 0.5), (ratio / 2, plain, 0.0)):
        step = AdamStep(lr=0.2, bound=4.0, model_test=2 * z, model_fallback=c)
        got, _ = step(proxy, theta, 1, np.random.default_rng(9))
        np.testing.assert_allclose(got, expect, atol=1e-9)
        assert step.alphas == (share,)
    # a model whose step the estimate slopes against is not taken, however weak the estimate
    flipped = lambda p, t: -fitted_model_gradient(p, t)  # noqa: E731
    monkeypatch.setattr(optimize, "fitted_model_gradient", flipped)
    step = AdamStep(lr=0.2, bound=4.0, model_test=2 * z, model_fallback=2 * ratio)
    got, _ = step(proxy, theta, 1, np.random.default_rng(9))
    np.testing.assert_allclose(got, plain, atol=1e-9)
    assert step.alphas == (0.0,)
    for bad, match in [
        ({"model_test": 1.0, "model_fallback": -0.5}, r"model_fallback must be >= 0, got -0.5"),
        ({"model_fallback": 1.0}, r"model_fallback takes the model's step where model_test"),
    ]:
        with pytest.raises(ValueError, match=match):
            AdamStep(**bad)  # type: ignore[arg-type]


def test_adam_step_without_memory_is_a_sign_step(short_env: gym.Env[Any, Any]) -> None:
    # beta1 = beta2 = 0: m = g and v = g^2 at every step, so each step is lr * sign(g);
    # with the defaults the second step already differs
    from scarce.learning import AdamStep

    rng = np.random.default_rng(7)
    proxy = scarce.Proxy(FiniteStateController(5, 2, 2), estimator="pdwis-dr")
    add_random_trials(proxy, short_env, 8, rng)
    theta = proxy.policy.random_params(rng).clip(-4.0, 4.0)
    sign_step, adam = AdamStep(lr=0.2, bound=4.0, beta1=0.0, beta2=0.0), AdamStep(lr=0.2, bound=4.0)
    x, y = theta, theta
    for _ in range(2):
        g = proxy.evaluate(x).gradient
        expect = np.clip(x + 0.2 * g / (np.abs(g) + 1e-12), -4.0, 4.0)
        x, _ = sign_step(proxy, x, 1, rng)
        np.testing.assert_allclose(x, expect, atol=1e-9)
        y, _ = adam(proxy, y, 1, rng)
    assert not np.allclose(x, y)


def test_proxy_gradient_tries_theta_star_and_learns_load_unload() -> None:
    env = scarce.make("load-unload")
    policy = FiniteStateController(5, 2, 2)
    # proxy-gradient, the default, without the planned challenger (its duel from trial 25)
    config = scarce.LearnConfig(model_plans=())
    values = []
    for seed in range(3):
        result = learn(env, policy, 40, config, seed=seed)
        assert all(r.exploit for r in result.records)
        assert all(np.abs(r.theta_star).max() <= 5.0 for r in result.records)
        assert all(
            np.array_equal(a.theta, b.theta_star)
            for a, b in zip(result.records[1:], result.records[:-1], strict=True)
        )  # each trial runs the θ* of the trial before
        values.append(result.records[-1].exact_value)
    uniform = scarce.exact_value(
        scarce.envs.registry.model_of(env), policy.probabilities(policy.uniform_params()), 100
    )
    # the uniform controller is worth 2.67; after 40 trials θ* delivers twice as often, on average
    assert np.mean(values) > 2 * uniform, values
    again = learn(env, policy, 40, config, seed=0)
    assert again.records[-1].exact_value == values[0]  # same seed, same run
    routines = config.routines(policy)
    assert config.algorithm == "proxy-gradient" and config.lr == 0.15
    assert routines.estimator == "pdwis-dr" and isinstance(routines.optimize, scarce.StallRestart)
    assert isinstance(routines.optimize.inner, scarce.AdamStep)


def test_init_scale_shrinks_the_first_theta_star_toward_uniform() -> None:
    # the first trial runs s · random_params(rng) of the learner's own stream
    env = scarce.make("load-unload")
    policy = FiniteStateController(5, 2, 2)
    drawn = policy.random_params(np.random.default_rng(7))
    for s in (1.0, 0.3):
        result = learn(env, policy, 2, scarce.LearnConfig(init_scale=s), seed=7)
        np.testing.assert_allclose(result.records[0].theta, s * drawn, rtol=1e-12)
    # the algorithm's own: 0.3 for proxy-gradient (the default), the draw itself otherwise
    assert scarce.LearnConfig().init_scale == 0.3
    assert scarce.LearnConfig(algorithm="proxy").init_scale == 1.0
    assert scarce.LearnConfig(algorithm="reinforce").init_scale == 1.0


def test_model_control_reaches_the_proxy_and_changes_the_run(
    short_env: gym.Env[Any, Any],
) -> None:
    # control="model": the learner's proxy fits a model of model_states states; the same
    # seed gives the same run, and other steps than the table's control variate
    policy = FiniteStateController(5, 2, 2)
    config = scarce.LearnConfig(control="model", model_states=3)
    learner = scarce.Learner(policy, config, seed=0)
    assert learner.data.control == scarce.ModelControl(states=3, restarts=3)
    once = scarce.Learner(policy, scarce.LearnConfig(model_restarts=0), seed=0)
    assert once.data.control == scarce.ModelControl(restarts=0)
    recall = scarce.Learner(policy, scarce.LearnConfig(model_history=2), seed=0)
    assert recall.data.control == scarce.ModelControl(history=2)
    # the default with pdwis-dr; the table where the model cannot apply
    assert scarce.LearnConfig().control == "model"
    assert scarce.LearnConfig(estimator="pdwis").control == "table"
    assert scarce.LearnConfig(algorithm="proxy").control == "table"
    assert scarce.LearnConfig(estimator="pdwis-dr", algorithm="proxy").control == "table"
    table = learn(short_env, policy, 6, seed=4, control="table")
    model = learn(short_env, policy, 6, seed=4, control="model", model_states=3)
    again = learn(short_env, policy, 6, seed=4, control="model", model_states=3)
    warm = learn(short_env, policy, 6, seed=4, control="model", model_states=3, model_restarts=0)
    assert not np.array_equal(table.theta, model.theta)
    assert not np.array_equal(warm.theta, model.theta)  # the restarts change the fit
    np.testing.assert_array_equal(model.theta, again.theta)


def test_window_reaches_the_proxy_and_changes_the_run(short_env: gym.Env[Any, Any]) -> None:
    # the config's window is the learner's proxy's; the same seed with another window
    # gives other steps (the estimate and its gradient differ), with none the full estimator
    policy = FiniteStateController(5, 2, 2)
    learner = scarce.Learner(policy, scarce.LearnConfig(window=3), seed=0)
    assert learner.data.window == 3 and learner.config.window == 3
    # the default: every decision
    assert scarce.Learner(policy, seed=0).data.window is None
    assert scarce.LearnConfig().window == 0
    assert scarce.LearnConfig(control="table").window == 0
    assert scarce.LearnConfig(estimator="pdwis").window == 0
    assert scarce.LearnConfig(algorithm="proxy").window == 0
    assert scarce.LearnConfig(control="table", window=4).window == 4  # one given is kept
    full = learn(short_env, policy, 6, seed=4, window=0)
    windowed = learn(short_env, policy, 6, seed=4, window=2)
    assert not np.array_equal(full.theta, windowed.theta)


class _Bowl:
    """A stand-in proxy for :class:`StallRestart`: stored returns as given, and an estimate
    of -|θ - centre|² (its gradient exact) with a fixed standard error."""

    def __init__(self, returns: list[float], n_params: int, se: float = 0.1) -> None:
        self.policy = FiniteStateController(2, 2, 2)
        assert self.policy.n_params == n_params
        self.experience = type("Stored", (), {"returns": returns})()
        self.centre = np.linspace(-1.0, 1.0, n_params)
        self.se = se

    def __len__(self) -> int:
        return len(self.experience.returns)

    def evaluate(self, theta: Any, *, gradient: bool = True) -> scarce.Estimate:
        d = np.asarray(theta, dtype=np.float64) - self.centre
        g = -2.0 * d if gradient else np.empty(0)
        return scarce.Estimate(float(-d @ d), g, 1.0, len(self.experience.returns), se=self.se)


def test_stall_restart_climbs_a_challenger_beside_theta_star_and_drops_a_worse_one() -> None:
    from scarce.learning import AdamStep, StallRestart

    n_params = FiniteStateController(2, 2, 2).n_params
    theta = np.full(n_params, 0.5)
    stalled = [-3.0, 1.0, -2.0, *([-1.5] * 5)]  # alike, and short of the 1.0 before them
    wrapped = StallRestart(AdamStep(lr=0.2), scale=0.3, limit=1, hold=True)
    # θ* went some way first: the moments it keeps
    proxy = _Bowl(stalled[:3], n_params)
    theta, _ = wrapped(proxy, theta, 0, np.random.default_rng(0))
    moments = copy.deepcopy(wrapped.inner)
    assert wrapped.challenger is None
    proxy.experience.returns = list(stalled)
    same, estimate = wrapped(proxy, theta, 1, np.random.default_rng(1))
    np.testing.assert_array_equal(same, theta)  # θ* waits
    assert estimate.value == proxy.evaluate(theta).value
    fresh = 0.3 * proxy.policy.random_params(np.random.default_rng(1))
    expect, _ = AdamStep(lr=0.2)(proxy, fresh, 1, np.random.default_rng(1))
    assert wrapped.challenger is not None
    np.testing.assert_allclose(wrapped.challenger, expect)  # one fresh Adam step
    assert wrapped.challengers == 1
    # the challenger's first trial: not judged yet (early = 2), climbed again
    proxy.experience.returns.append(-1.0)
    twin = AdamStep(lr=0.2)
    twin(proxy, fresh, 1, np.random.default_rng(1))
    expect, _ = twin(proxy, expect, 2, np.random.default_rng(2))
    same, _ = wrapped(proxy, theta, 2, np.random.default_rng(2))
    np.testing.assert_array_equal(same, theta)
    np.testing.assert_allclose(wrapped.challenger, expect)
    # its second, with θ*'s estimate far above it: dropped, θ* steps on with its own moments
    proxy.experience.returns.append(-1.2)
    wrapped._challenger = (proxy.centre + 5.0, wrapped._challenger[1])  # far from the top
    back, _ = wrapped(proxy, theta, 3, np.random.default_rng(3))
    expect, _ = moments(proxy, theta, 3, np.random.default_rng(3))
    np.testing.assert_allclose(back, expect)
    assert wrapped.challenger is None
    # the limit is spent: five more alike returns start nothing
    proxy.experience.returns.extend([-1.5] * 6)
    twin = copy.deepcopy(wrapped.inner)
    again, _ = wrapped(proxy, back, 4, np.random.default_rng(4))
    np.testing.assert_allclose(again, twin(proxy, back, 4, np.random.default_rng(4))[0])
    assert wrapped.challengers == 1 and wrapped.challenger is None
    wrapped.reset()
    assert wrapped.challengers == 0 and wrapped.alphas == ()


def test_stall_restart_adopts_a_challenger_the_estimate_prefers_and_leaves_optima() -> None:
    from scarce.learning import AdamStep, StallRestart

    n_params = FiniteStateController(2, 2, 2).n_params
    wrapped = StallRestart(AdamStep(lr=0.2), scale=0.3, trials=3, z=float("inf"), hold=True)
    proxy = _Bowl([-3.0, 1.0, -2.0, *([-1.5] * 5)], n_params)
    far = proxy.centre + 3.0  # the stalled θ*, well below the challenger near the top
    star, _ = wrapped(proxy, far, 0, np.random.default_rng(0))
    for i in (1, 2):  # the challenger's first two trials: θ* waits
        proxy.experience.returns.append(-1.0 - i)
        star, _ = wrapped(proxy, star, i, np.random.default_rng(i))
        np.testing.assert_array_equal(star, far)
    # after its third the higher estimate, the challenger's, is θ*, with the challenger's
    # moments
    proxy.experience.returns.append(-4.0)
    challenger = wrapped.challenger
    assert challenger is not None
    twin = copy.deepcopy(wrapped._challenger[1])  # type: ignore[index]
    star, _ = wrapped(proxy, far, 3, np.random.default_rng(3))
    np.testing.assert_allclose(star, twin(proxy, challenger, 3, np.random.default_rng(3))[0])
    assert wrapped.challenger is None and wrapped.challengers == 1
    # alike returns that are the best so far (a deterministic problem's optimum): no
    # challenger; nor after `until` trials
    for returns, until in (([-3.0, -2.0, *([1.0] * 5)], 50), ([-3.0, 1.0, *([-1.5] * 5)], 7)):
        quiet = StallRestart(AdamStep(lr=0.2), until=until)
        theta = np.full(n_params, 0.5)
        got, _ = quiet(_Bowl(returns, n_params), theta, 0, np.random.default_rng(0))
        expect, _ = AdamStep(lr=0.2)(_Bowl(returns, n_params), theta, 0, np.random.default_rng(0))
        np.testing.assert_allclose(got, expect)
        assert quiet.challengers == 0


def test_stall_restart_judged_by_the_stalled_returns_adopts_what_theta_stars_estimate_hides() -> (
    None
):
    # θ* at the top of the estimate (0) whose own stalled trials returned -1.5, a challenger
    # estimated at -0.16: judged by θ*'s estimate it loses, by θ*'s returns it wins
    from scarce.learning import AdamStep, StallRestart

    n_params = FiniteStateController(2, 2, 2).n_params
    for judge, adopted in (("estimate", False), ("returns", True)):
        wrapped = StallRestart(AdamStep(lr=0.2), trials=3, z=float("inf"), hold=True, judge=judge)
        proxy = _Bowl([-3.0, 1.0, -2.0, *([-1.5] * 5)], n_params)
        star, _ = wrapped(proxy, proxy.centre, 0, np.random.default_rng(0))
        assert wrapped.challenger is not None
        wrapped._challenger = (proxy.centre + 0.1, wrapped._challenger[1])  # type: ignore[index]
        for i in (1, 2):
            proxy.experience.returns.append(-1.0)
            star, _ = wrapped(proxy, star, i, np.random.default_rng(i))
        challenger = wrapped.challenger
        assert challenger is not None and -1.5 < proxy.evaluate(challenger).value < 0.0
        proxy.experience.returns.append(-1.0)
        twin = copy.deepcopy(wrapped._challenger[1])  # type: ignore[index]
        star, _ = wrapped(proxy, star, 3, np.random.default_rng(3))
        assert wrapped.challenger is None
        # adopted: the challenger's next step; kept: θ* at the top, where the gradient is 0
        expect = (
            twin(proxy, challenger, 3, np.random.default_rng(3))[0] if adopted else proxy.centre
        )
        np.testing.assert_allclose(star, expect)
        assert adopted == (not np.allclose(star, proxy.centre))


def test_stall_restart_without_hold_steps_theta_star_beside_the_challenger() -> None:
    from scarce.learning import AdamStep, StallRestart

    n_params = FiniteStateController(2, 2, 2).n_params
    proxy = _Bowl([-3.0, 1.0, -2.0, *([-1.5] * 5)], n_params)
    theta = np.full(n_params, 0.5)
    for hold in (True, False):
        wrapped = StallRestart(AdamStep(lr=0.2), hold=hold)
        twin = copy.deepcopy(wrapped.inner)
        star, _ = wrapped(proxy, theta, 0, np.random.default_rng(0))
        assert wrapped.challenger is not None
        if hold:
            np.testing.assert_array_equal(star, theta)
        else:  # its own step beside the challenger's (the bowl's steps draw nothing)
            expect, _ = twin(proxy, theta, 0, np.random.default_rng(0))
            assert not np.allclose(star, theta)
            np.testing.assert_allclose(star, expect)


def test_stall_explore_runs_the_challengers_trials_and_draws_as_its_inner() -> None:
    from scarce.learning import AdamStep, StallExplore, StallRestart, UniformExplore

    policy = FiniteStateController(2, 2, 2)
    restart = StallRestart(AdamStep(lr=0.2))
    pick = StallExplore(UniformExplore(0.5), restart)
    theta = np.full(policy.n_params, 0.5)
    proxy: Any = _Bowl([0.0], policy.n_params)
    rngs = [np.random.default_rng(7) for _ in range(3)]
    alone = UniformExplore(0.5)(policy, proxy, theta, 0, rngs[0])
    got = pick(policy, proxy, theta, 0, rngs[1])
    np.testing.assert_array_equal(got[0], alone[0])
    assert got[1] == alone[1]
    restart._challenger = (np.full(policy.n_params, -1.0), AdamStep())
    tried, exploit = pick(policy, proxy, theta, 0, rngs[2])
    np.testing.assert_array_equal(tried, np.full(policy.n_params, -1.0))
    assert not exploit
    assert rngs[2].random() == rngs[1].random()  # the same draws with and without it


def test_stall_restarts_in_learn_run_the_challenger_beside_theta_star() -> None:
    from scarce.learning import AdamStep, StallExplore, StallRestart

    env = scarce.make("4x3")
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    routines = scarce.LearnConfig(stall_restarts=2).routines(policy)
    assert isinstance(routines.optimize, StallRestart)
    assert isinstance(routines.optimize.inner, AdamStep)
    assert isinstance(routines.pick_sample, StallExplore)
    assert routines.pick_sample.restart is routines.optimize
    assert (routines.optimize.limit, routines.optimize.scale) == (2, 0.3)
    # the challenger held against θ*'s own stalled returns, unless told θ*'s estimate
    assert routines.optimize.judge == "returns" == scarce.LearnConfig().stall_judge
    assert scarce.LearnConfig(algorithm="proxy").stall_judge == "estimate"
    told = scarce.LearnConfig(stall_judge="estimate").routines(policy).optimize
    assert isinstance(told, StallRestart) and told.judge == "estimate"
    off = scarce.LearnConfig(stall_restarts=0, model_plans=()).routines(policy)
    assert isinstance(off.optimize, AdamStep) and not isinstance(off.pick_sample, StallExplore)
    # a 4x3 run that stalls by trial 20 (seed 6, the table control: fast)
    runs = [
        scarce.learn(env, policy, 30, stall_restarts=2, seed=6, control="table") for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].curve, runs[1].curve)  # same seed, same run
    records = runs[0].records
    tried = [k for k, r in enumerate(records) if not r.exploit]
    assert len(tried) >= 2 and tried == list(range(tried[0], tried[0] + len(tried)))
    # the stall is seen after trial `first` (0-based index first - 1): from there the
    # challenger's trials run in θ*'s place while θ* climbs on, and until then the run is
    # the plain one
    first, last = tried[0], tried[-1]
    for k in range(first - 1, last):
        assert not np.allclose(records[k + 1].theta, records[k].theta_star)
    stars = [records[k].theta_star for k in range(first - 1, last)]
    assert any(not np.array_equal(a, b) for a, b in itertools.pairwise(stars))
    plain = scarce.learn(env, policy, 30, seed=6, control="table", stall_restarts=0)
    np.testing.assert_array_equal(plain.curve[: first - 1], runs[0].curve[: first - 1])
    assert not np.array_equal(plain.curve, runs[0].curve)


def test_fitted_model_plan_climbs_the_fit_from_theta_star_and_fresh_starts(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import ModelPlan, fitted_model_plan
    from scarce.planning import exact_value_and_gradient

    rng = np.random.default_rng(5)
    policy = FiniteStateController(5, 2, 2)
    known = known_model_proxy(short_env, policy, 4, rng)
    model = known.control.model if isinstance(known.control, scarce.ModelControl) else None
    assert model is not None
    theta = 0.3 * policy.random_params(rng)
    starts = [policy.random_params(rng) for _ in range(2)]
    plan = fitted_model_plan(known, theta, starts, bound=4.0, max_iter=200)
    assert isinstance(plan, ModelPlan)
    # load-unload is undiscounted: the value over the longest stored trial's 12 steps
    assert plan.incumbent == pytest.approx(exact_value_and_gradient(model, policy, theta, 12)[0])
    assert plan.value == pytest.approx(exact_value_and_gradient(model, policy, plan.theta, 12)[0])
    assert np.abs(plan.theta).max() <= 4.0 + 1e-12
    best = scarce.exact_optimum(model, policy, horizon=12, restarts=4, logit_bound=4.0)
    assert plan.incumbent < plan.value <= best.value + 1e-9
    assert plan.value > plan.incumbent + 0.5 * (best.value - plan.incumbent)
    # away from θ*'s hill: the climbs from the fresh starts alone, θ* still the incumbent
    from scarce.planning import climb

    away = fitted_model_plan(known, theta, starts, bound=4.0, max_iter=200, from_theta=False)
    end, ends = climb(model, policy, starts, 12, 4.0, 200)
    assert away.incumbent == plan.incumbent and ends.max() > away.incumbent
    np.testing.assert_array_equal(away.theta, end)
    assert away.value == pytest.approx(ends.max())
    with pytest.raises(ValueError, match="a plan away from theta needs at least one fresh start"):
        fitted_model_plan(known, theta, [], bound=4.0, from_theta=False)
    with pytest.raises(ValueError, match=r"plan_from_star=False climbs from fresh starts only"):
        scarce.learning.StallRestart(scarce.AdamStep(), plan_starts=0, plan_from_star=False)
    # a discounted fit: the infinite-horizon value, whatever the trials' length
    tiger = scarce.get_model("tiger")
    small = FiniteStateController(tiger.n_observations, tiger.n_actions, 2)
    fitted = scarce.Proxy(small, estimator="pdwis-dr", control=scarce.ModelControl(model=tiger))
    add_random_trials(fitted, scarce.make("tiger"), 2, rng)
    start = 0.3 * small.random_params(rng)
    planned = fitted_model_plan(fitted, start, [], bound=5.0, max_iter=50)
    assert planned.incumbent == pytest.approx(scarce.exact_value(tiger, small.probabilities(start)))
    table = scarce.Proxy(policy, estimator="pdwis-dr")
    add_random_trials(table, short_env, 2, rng)
    with pytest.raises(ValueError, match=r"planning needs the proxy's model control"):
        fitted_model_plan(table, theta, [], bound=4.0)


def _proxy_with_fit(
    env: gym.Env[Any, Any], trials: int, seed: int, history: int = 0
) -> scarce.Proxy:
    """A pdwis-dr proxy on a 2-memory FSC of load-unload, its model control's fit of 3
    states after two EM steps from one start (``history``: the control's), holding
    ``trials`` random trials."""
    policy = FiniteStateController(5, 2, 2)
    control = scarce.ModelControl(states=3, restarts=1, first_iterations=2, history=history)
    proxy = scarce.Proxy(policy, estimator="pdwis-dr", control=control)
    add_random_trials(proxy, env, trials, np.random.default_rng(seed))
    return proxy


def test_a_plan_with_its_own_fit_plans_in_the_likelier_model(short_env: gym.Env[Any, Any]) -> None:
    from scarce.learning import StallRestart

    # the proxy's own fit after two EM steps; the plan's from four starts of 30 steps
    proxy = _proxy_with_fit(short_env, 6, 2)
    own = StallRestart(scarce.AdamStep(), plan_at=(6,))
    assert own._plan_models(proxy) == [None]  # the proxy's own fit
    wider = StallRestart(scarce.AdamStep(), plan_at=(6,), plan_fit_restarts=4, plan_fit_iter=30)
    (model,) = wider._plan_models(proxy)
    fit = proxy.fitted_model
    assert model is not None and fit is not None and model.n_states == 3
    fresh = scarce.fit_model(
        proxy.experience, 5, 2, n_states=3, iterations=30,
        rng=np.random.default_rng([0, 6, 7]), restarts=4,
    )  # fmt: skip
    assert fresh.log_likelihood > fit.log_likelihood  # the wider search finds a likelier fit
    np.testing.assert_array_equal(model.transitions, fresh.model.transitions)
    (again,) = wider._plan_models(proxy)  # the same draws again: the same model
    assert again is not None
    np.testing.assert_array_equal(again.transitions, model.transitions)
    # three models: the likeliest three of the proxy's fit and the four fresh ones, in order
    three = StallRestart(
        scarce.AdamStep(), plan_at=(6,), plan_fit_restarts=4, plan_fit_iter=30, plan_models=3
    )
    models = three._plan_models(proxy)
    fits = sorted(
        (fit, *scarce.fit_models(
            proxy.experience, 5, 2, n_states=3, iterations=30,
            rng=np.random.default_rng([0, 6, 7]), restarts=4,
        )),
        key=lambda f: f.log_likelihood, reverse=True,
    )  # fmt: skip
    assert len(models) == 3 and models[0] is not None
    np.testing.assert_array_equal(models[0].transitions, model.transitions)
    for got, want in zip(models, fits[:3], strict=True):
        assert got is not None
        np.testing.assert_array_equal(got.transitions, want.model.transitions)
    with pytest.raises(ValueError, match="plan_models=6 needs as many fits"):
        StallRestart(scarce.AdamStep(), plan_fit_restarts=4, plan_models=6)


def test_the_plans_fits_may_have_their_own_size_and_their_starts_their_own_scale(
    short_env: gym.Env[Any, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    import scarce.learning.stall as stall
    from scarce.learning import AdamStep, ModelPlan, StallRestart

    proxy = _proxy_with_fit(short_env, 6, 3)
    policy = proxy.policy
    # fits of 2 states: the fresh fits alone (the proxy's 3-state fit is likelier, not better)
    small = StallRestart(AdamStep(), plan_fit_restarts=3, plan_fit_iter=20, plan_fit_states=2)
    (model,) = small._plan_models(proxy)
    want = scarce.fit_model(
        proxy.experience, 5, 2, n_states=2, iterations=20,
        rng=np.random.default_rng([0, 6, 7]), restarts=3,
    )  # fmt: skip
    assert model is not None and model.n_states == 2
    np.testing.assert_array_equal(model.transitions, want.model.transitions)
    # the plan's fresh starts: plan_scale times the learner's random controllers, the same
    # draws as at the learner's own scale
    # (and the annealing weights in the returns' units)
    seen: list[list[Any]] = []
    weights: list[tuple[float, ...]] = []

    def plan(proxy, theta, starts, bound, max_iter, model, from_theta, anneal):  # type: ignore[no-untyped-def]
        seen.append(starts)
        weights.append(anneal)
        return ModelPlan(theta, 0.0, 0.0)  # no gain: no challenger

    monkeypatch.setattr(stall, "fitted_model_plan", plan)
    theta = np.zeros(policy.n_params)
    for scale, anneal in ((None, ()), (2.5, (0.2, 0.1))):
        restart = StallRestart(
            AdamStep(), scale=0.3, limit=0, plan_at=(6,), plan_scale=scale, plan_anneal=anneal
        )
        restart(proxy, theta, 0, np.random.default_rng(9))
    sd = float(np.std(proxy.experience.returns))
    assert sd > 0 and weights[0] == () and weights[1] == pytest.approx((0.2 * sd, 0.1 * sd))
    draws = np.random.default_rng(9)
    raw = [policy.random_params(draws) for _ in range(3)]
    for got, want_scale in zip(seen, (0.3, 2.5), strict=True):
        assert len(got) == 3
        for start, r in zip(got, raw, strict=True):
            np.testing.assert_allclose(start, want_scale * r)
    for bad, message in (
        ({"plan_scale": 0.0}, "plan_scale must be > 0"),
        ({"plan_fit_states": 0}, "plan_fit_states must be a positive integer"),
        ({"plan_anneal": (0.1, 0.0)}, r"plan_anneal must hold L2 weights > 0"),
        ({"plan_trials": 0}, "plan_trials must be a positive integer"),
        ({"plan_z_final": -0.5}, r"plan_z_final must be >= 0 \(standard errors the plan"),
        ({"plan_z_final": float("nan")}, r"plan_z_final must be >= 0 .* got nan"),
    ):
        with pytest.raises(ValueError, match=message):
            StallRestart(AdamStep(), **bad)  # type: ignore[arg-type]


def test_a_pessimistic_plan_is_made_in_fits_whose_rewards_fall_where_they_saw_little(
    short_env: gym.Env[Any, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    import scarce.learning.stall as stall
    from scarce.learning import AdamStep, ModelPlan, StallRestart

    proxy = _proxy_with_fit(short_env, 6, 3)
    proxy.model_action_values()  # the control's fit, made when first needed
    fit = proxy.fitted_model
    assert fit is not None and fit.visits is not None
    low = stall.pessimistic(fit, 0.5)
    drop = np.asarray(fit.model.rewards) - np.asarray(low.rewards)  # (A, S, S', O)
    want = 0.5 / np.sqrt(fit.visits + 1.0)
    np.testing.assert_allclose(drop, np.broadcast_to(want[:, :, None, None], drop.shape))
    np.testing.assert_array_equal(low.transitions, fit.model.transitions)
    with pytest.raises(ValueError, match="a pessimistic plan needs the fit's visits"):
        stall.pessimistic(fit._replace(visits=None), 0.5)
    # in the loop: the proxy's own fit (or the plan's fits) lowered by λ times the rewards' range
    seen: list[Any] = []

    def plan(proxy, theta, starts, bound, max_iter, model, from_theta, anneal):  # type: ignore[no-untyped-def]
        seen.append(model)
        return ModelPlan(theta, 0.0, 0.0)

    monkeypatch.setattr(stall, "fitted_model_plan", plan)
    exp = proxy.experience
    live = np.arange(exp.rewards.shape[1])[None, :] < exp.lengths[:, None]
    spread = float(np.ptp(exp.rewards[live]))
    assert spread > 0
    theta = np.zeros(proxy.policy.n_params)
    for options in ({}, {"plan_pessimism": 0.2}, {"plan_pessimism": 0.2, "plan_fit_restarts": 2}):
        restart = StallRestart(AdamStep(), limit=0, plan_at=(6,), **options)  # type: ignore[arg-type]
        restart(proxy, theta, 0, np.random.default_rng(9))
    plain, own, wider = seen
    assert plain is None  # no pessimism: the proxy's fit as it is
    np.testing.assert_allclose(own.rewards, stall.pessimistic(fit, 0.2 * spread).rewards)
    fits = StallRestart(AdamStep(), plan_fit_restarts=2)._fits(proxy)
    assert fits[0] is not None
    np.testing.assert_allclose(wider.rewards, stall.pessimistic(fits[0], 0.2 * spread).rewards)
    with pytest.raises(ValueError, match=r"plan_pessimism must be a finite number .* got nan"):
        StallRestart(AdamStep(), plan_pessimism=float("nan"))


def test_plan_fits_resample_the_trials_with_plan_bootstrap_and_lean_with_plan_lean(
    short_env: gym.Env[Any, Any],
) -> None:
    # each of plan_models fits: the likeliest of plan_fit_restarts starts on its own resample
    # (indices drawn with replacement), the draws of the resamples and of the fits' starts
    # from one generator seeded by the control and the trial count; the proxy's fit, to all
    # the trials, does not compete
    from scarce.learning import AdamStep, StallRestart

    proxy = _proxy_with_fit(short_env, 8, 4)
    boot = StallRestart(AdamStep(), plan_fit_restarts=2, plan_fit_iter=5, plan_bootstrap=True,
                        plan_models=2)  # fmt: skip
    got = boot._plan_models(proxy)
    draws = np.random.default_rng([0, 8, 7])
    for model in got:
        index = draws.integers(0, 8, size=8)
        assert len(np.unique(index)) < 8  # a resample, not the trials themselves
        want = scarce.fit_models(
            proxy.experience.subset(index), 5, 2, n_states=3, iterations=5, rng=draws, restarts=2
        )[0]
        assert model is not None
        np.testing.assert_array_equal(model.transitions, want.model.transitions)
    assert got[0] is not None and got[1] is not None
    assert not np.array_equal(got[0].transitions, got[1].transitions)
    # without the bootstrap: the fits to all the trials, as before
    plain = StallRestart(AdamStep(), plan_fit_restarts=2, plan_fit_iter=5)
    (model,) = plain._plan_models(proxy)
    fits = scarce.fit_models(
        proxy.experience, 5, 2, n_states=3, iterations=5,
        rng=np.random.default_rng([0, 8, 7]), restarts=2,
    )  # fmt: skip
    own = proxy.fitted_model
    assert own is not None and model is not None
    best = max((own, *fits), key=lambda fit: fit.log_likelihood)
    np.testing.assert_array_equal(model.transitions, best.model.transitions)
    # plan_lean: the fresh fits' starts lean (the proxy's fit, from plain starts, competes)
    leaning = StallRestart(AdamStep(), plan_fit_restarts=2, plan_fit_iter=5, plan_lean=0.5)
    (model,) = leaning._plan_models(proxy)
    fits = scarce.fit_models(
        proxy.experience, 5, 2, n_states=3, iterations=5,
        rng=np.random.default_rng([0, 8, 7]), restarts=2, lean=0.5,
    )  # fmt: skip
    best = max((own, *fits), key=lambda fit: fit.log_likelihood)
    assert model is not None
    np.testing.assert_array_equal(model.transitions, best.model.transitions)
    with pytest.raises(ValueError, match=r"plan_lean must be in \[0, 1\)"):
        StallRestart(AdamStep(), plan_lean=1.0)
    with pytest.raises(ValueError, match=r"plan_bootstrap fits fresh models .* plan_fit_restarts"):
        StallRestart(AdamStep(), plan_bootstrap=True)
    # as many resamples as models: plan_models is not bounded by the starts with the bootstrap
    StallRestart(AdamStep(), plan_fit_restarts=1, plan_models=3, plan_bootstrap=True)


def test_plan_fits_start_from_the_histories_of_the_control_or_of_plan_history(
    short_env: gym.Env[Any, Any],
) -> None:
    # the plan's fresh fits: history starts when the model control's are (history=1), or
    # when plan_history says so; an explicit plan_lean or plan_history replaces both of the
    # control's (the proxy's own fit competes in each case)
    from scarce.learning import AdamStep, StallRestart

    def plan_fit(proxy: scarce.Proxy, **fit: Any) -> np.ndarray:
        fits = scarce.fit_models(
            proxy.experience, 5, 2, n_states=3, iterations=5,
            rng=np.random.default_rng([0, 8, 7]), restarts=2, **fit,
        )  # fmt: skip
        own = proxy.fitted_model
        assert own is not None
        return max((own, *fits), key=lambda f: f.log_likelihood).model.transitions

    recall = _proxy_with_fit(short_env, 8, 4, history=1)
    plans = {"plan_fit_restarts": 2, "plan_fit_iter": 5}
    cases = (
        (recall, {}, {"history": 1}),
        (recall, {"plan_lean": 0.5}, {"lean": 0.5}),
        (recall, {"plan_history": 0}, {}),
        (_proxy_with_fit(short_env, 8, 4), {"plan_history": 2}, {"history": 2}),
    )
    got = []
    for proxy, own, fit in cases:
        (model,) = StallRestart(AdamStep(), **plans, **own)._plan_models(proxy)
        assert model is not None
        np.testing.assert_array_equal(model.transitions, plan_fit(proxy, **fit))
        got.append(model.transitions)
    assert not np.array_equal(got[0], got[2])  # the history start made a difference
    with pytest.raises(ValueError, match=r"plan_history must be an int >= 0"):
        StallRestart(AdamStep(), plan_history=-1)
    with pytest.raises(ValueError, match=r"plan_history=1 starts EM .* lean=0.5 does not"):
        StallRestart(AdamStep(), plan_history=1, plan_lean=0.5)


def test_the_agreed_plan_is_the_one_whose_least_gain_across_the_fits_is_largest(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # two fits, each planning its own controller: plan A gains 5 in fit 1 and loses 1 in
    # fit 2, plan B gains 0.5 in both; B is the plan both fits agree on, and a margin of
    # 0.6 leaves no plan at all
    import scarce.learning.stall as stall
    from scarce.learning import ModelPlan, StallRestart

    plan_a, plan_b, star = np.array([1.0]), np.array([2.0]), np.array([0.0])
    value = {("m1", 1.0): 5.0, ("m2", 1.0): -1.0, ("m1", 2.0): 0.5, ("m2", 2.0): 0.5}

    def fake_plan(proxy, theta, starts, bound, max_iter, model, from_theta, anneal):  # type: ignore[no-untyped-def]
        return ModelPlan(plan_a if model == "m1" else plan_b, 0.0, 0.0)

    def fake_value(proxy, model, theta):  # type: ignore[no-untyped-def]
        return 0.0 if theta[0] == 0.0 else value[(model, float(theta[0]))]

    monkeypatch.setattr(stall, "fitted_model_plan", fake_plan)
    monkeypatch.setattr(stall, "fitted_value", fake_value)
    restart = StallRestart(scarce.AdamStep(), plan_fit_restarts=1, plan_models=2)
    chosen = restart._agreed_plan(None, star, [], ["m1", "m2"], margin=0.1)  # type: ignore[arg-type, list-item]
    np.testing.assert_array_equal(chosen, plan_b)  # type: ignore[arg-type]
    assert restart._agreed_plan(None, star, [], ["m1", "m2"], margin=0.6) is None  # type: ignore[arg-type, list-item]
    # optimism instead: A, which one fit rates 5 above θ*, even at a margin of 0.6
    bold = StallRestart(scarce.AdamStep(), plan_fit_restarts=1, plan_models=2, plan_pick="most")
    chosen = bold._agreed_plan(None, star, [], ["m1", "m2"], margin=0.6)  # type: ignore[arg-type, list-item]
    np.testing.assert_array_equal(chosen, plan_a)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"plan_pick must be 'least' \(the plan every fit"):
        StallRestart(scarce.AdamStep(), plan_pick="best")


def test_a_planned_challenger_takes_turns_with_theta_star_and_wins_only_clearly(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import scarce.learning.stall as stall
    from scarce.learning import AdamStep, ModelPlan, StallRestart

    n_params = FiniteStateController(2, 2, 2).n_params
    planned = np.full(n_params, -2.0)
    calls: list[int] = []

    def plan(
        proxy: Any,
        theta: Any,
        starts: Any,
        bound: float,
        max_iter: int,
        model: Any,
        from_theta: bool,
        anneal: tuple[float, ...],
    ) -> ModelPlan:
        assert model is None and from_theta  # the proxy's own fit (plan_fit_restarts 0)
        assert anneal == ()  # no annealing unless asked
        calls.append(len(proxy.experience.returns))
        assert len(starts) == 3 and bound == 3.0
        return ModelPlan(planned.copy(), value=1.0, incumbent=0.0)

    monkeypatch.setattr(stall, "fitted_model_plan", plan)
    theta = np.full(n_params, 0.5)
    # the returns' spread 0.5: the fit's gain of 1 passes half of it (plan_margin 0.5)
    base = [0.0, 1.0, 0.5, 0.0]
    for mine, theirs, adopted in (
        ([3.0, 3.2, 2.9], [1.0, 1.1, 0.9], True),  # a clear win after three each
        ([1.0, 1.1, 0.9], [3.0, 3.2, 2.9], False),  # a clear loss
        ([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], False),  # the two say exactly the same
    ):
        wrapped = StallRestart(AdamStep(lr=0.2), limit=0, plan_at=(4, 40))
        proxy = _Bowl(list(base), n_params)
        star, _ = wrapped(proxy, theta, 0, np.random.default_rng(0))
        assert calls[-1] == 4 and wrapped.challenger is not None
        # turn about, the challenger's trial first
        assert np.array_equal(wrapped.runs(4), wrapped.challenger)
        assert wrapped.runs(5) is None
        assert np.array_equal(wrapped.runs(6), wrapped.challenger)
        for k in range(3):
            proxy.experience.returns += [mine[k], theirs[k]]
            before = wrapped.challenger
            twin = copy.deepcopy(wrapped._challenger[1])  # type: ignore[index]
            star, _ = wrapped(proxy, star, k + 1, np.random.default_rng(k + 1))
            if k < 2:
                assert wrapped.challenger is not None  # fewer than three each: no verdict
        assert wrapped.challenger is None
        assert before is not None
        expect = twin(proxy, before, 3, np.random.default_rng(3))[0]
        assert adopted == np.allclose(star, expect)
        assert wrapped.challengers == 0  # a plan is not a stall restart
    # ahead, but by less than two standard errors (0.60 against 0.89): dropped after
    # `trials` of the duel (or `plan_trials`, the duel's own limit), θ* kept — unless
    # `plan_z_final` asks for a smaller lead at the limit (0.60 is 0.67 of them)
    noisy = np.random.default_rng(9).normal(1.0, 1.0, 6)
    for limits, ends, adopted in (
        ({"trials": 6}, True, False),
        ({"trials": 15, "plan_trials": 6}, True, False),
        ({"trials": 6, "plan_trials": 15}, False, False),
        ({"trials": 6, "plan_z_final": 0.7}, True, False),
        ({"trials": 6, "plan_z_final": 0.5}, True, True),
        ({"trials": 6, "plan_z_final": 0.0}, True, True),
    ):
        wrapped = StallRestart(AdamStep(lr=0.2), limit=0, plan_at=(4,), **limits)  # type: ignore[arg-type]
        proxy = _Bowl(list(base), n_params)
        star, _ = wrapped(proxy, theta, 0, np.random.default_rng(0))
        for k in range(3):
            proxy.experience.returns += [noisy[2 * k + 1] + 0.01, noisy[2 * k]]
            kept = copy.deepcopy(wrapped.inner)
            star_before, before = star, wrapped.challenger
            twin = copy.deepcopy(wrapped._challenger[1])  # type: ignore[index]
            star, _ = wrapped(proxy, star, k + 1, np.random.default_rng(k + 1))
        assert (wrapped.challenger is None) == ends
        if ends and not adopted:
            np.testing.assert_allclose(
                star, kept(proxy, star_before, 3, np.random.default_rng(3))[0]
            )
        if adopted:  # the challenger is θ*, with its own moments
            np.testing.assert_allclose(star, twin(proxy, before, 3, np.random.default_rng(3))[0])
    # a plan the fit does not rate above θ* by the margin: no challenger
    monkeypatch.setattr(
        stall,
        "fitted_model_plan",
        lambda proxy, theta, starts, bound, max_iter, model, from_theta, anneal: ModelPlan(
            planned, 0.1, 0.0
        ),
    )
    quiet = StallRestart(AdamStep(lr=0.2), limit=0, plan_at=(4,))
    quiet(_Bowl(list(base), n_params), theta, 0, np.random.default_rng(0))
    assert quiet.challenger is None


def test_model_plans_in_learn_duel_theta_star_on_alternate_trials(
    short_env: gym.Env[Any, Any],
) -> None:
    from scarce.learning import StallRestart

    policy = FiniteStateController(5, 2, 2)
    config = scarce.LearnConfig(model_plans=(4,), stall_restarts=0, model_restarts=1)
    routines = config.routines(policy)
    assert isinstance(routines.optimize, StallRestart)
    assert routines.optimize.plan_at == (4,) and routines.optimize.limit == 0
    assert scarce.LearnConfig().model_plans == (25, 40, 60, 70, 80)  # chosen on the tuning seeds
    assert scarce.LearnConfig(control="table").model_plans == ()
    assert scarce.LearnConfig(algorithm="proxy").model_plans == ()
    only = scarce.LearnConfig(stall_restarts=0).routines(policy).optimize
    assert isinstance(only, StallRestart) and only.limit == 0
    assert only.plan_at == (25, 40, 60, 70, 80)
    runs = [scarce.learn(short_env, policy, 12, config, seed=1) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].curve, runs[1].curve)  # same seed, same run
    exploit = [r.exploit for r in runs[0].records]
    assert exploit[:4] == [True] * 4  # the plan after four trials
    assert exploit[4] is False and exploit[5] is True  # its trial, then θ*'s
    plain = scarce.learn(short_env, policy, 12, replace(config, model_plans=()), seed=1)
    np.testing.assert_array_equal(plain.curve[:4], runs[0].curve[:4])


def test_model_plan_restarts_reach_the_plans_fit() -> None:
    from scarce.learning import StallRestart

    policy = FiniteStateController(5, 2, 2)
    assert scarce.LearnConfig().model_plan_restarts == 10  # chosen on the tuning seeds
    assert scarce.LearnConfig(model_plans=()).model_plan_restarts == 0  # no plan, no fit
    assert replace(scarce.LearnConfig(), model_plans=()).model_plans == ()  # inert then
    assert scarce.LearnConfig(control="table").model_plan_restarts == 0
    wider = scarce.LearnConfig().routines(policy).optimize
    assert isinstance(wider, StallRestart)
    assert wider.plan_fit_restarts == 10 and wider.plan_at == (25, 40, 60, 70, 80)
    own = scarce.LearnConfig(model_plan_restarts=0).routines(policy).optimize
    assert isinstance(own, StallRestart) and own.plan_fit_restarts == 0
    # the EM steps of each of the plan's fresh fits
    assert wider.plan_fit_iter == scarce.LearnConfig().model_plan_iter
    longer = scarce.LearnConfig(model_plan_iter=300).routines(policy).optimize
    assert isinstance(longer, StallRestart) and longer.plan_fit_iter == 300
    # the plan's fits from the trials' histories (0: the control's starts, plan_history None),
    # the last two steps for proxy-gradient (chosen on the tuning seeds), none for the others
    assert wider.plan_history == 2 == scarce.LearnConfig().model_plan_history
    assert scarce.LearnConfig(algorithm="proxy").model_plan_history == 0
    recall = scarce.LearnConfig(model_plan_history=2).routines(policy).optimize
    assert isinstance(recall, StallRestart) and recall.plan_history == 2
    plain = scarce.LearnConfig(model_plan_history=0).routines(policy).optimize
    assert isinstance(plain, StallRestart) and plain.plan_history is None


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"inner": "adam"}, TypeError, r"StallRestart wraps an AdamStep \(proxy-gradient's "),
        (
            {"plan_at": (10, 0)},
            ValueError,
            r"plan_at must hold positive integers \(the trial count at which to plan\), got 0 "
            r"in \(10, 0\)",
        ),
        ({"plan_starts": -1}, ValueError, r"plan_starts must be a non-negative integer, got -1"),
        (
            {"plan_fit_restarts": -1},
            ValueError,
            r"plan_fit_restarts must be a non-negative integer, got -1",
        ),
        ({"plan_fit_iter": 0}, ValueError, r"plan_fit_iter must be a positive integer, got 0"),
        ({"plan_margin": -0.5}, ValueError, r"plan_margin must be >= 0, got -0.5"),
        ({"plan_iter": 0}, ValueError, r"plan_iter must be a positive integer, got 0"),
        ({"plan_bound": 0.0}, ValueError, r"plan_bound must be > 0, got 0.0"),
        (
            {"plan_z": -1.0},
            ValueError,
            r"plan_z must be >= 0 \(a number of standard errors\), got -1.0",
        ),
        (
            {"plan_early": 1},
            ValueError,
            r"plan_early must be an integer >= 2 \(trials each before a duel's verdict: a "
            r"standard error needs two\), got 1",
        ),
        ({"scale": 0.0}, ValueError, r"scale must be > 0, got 0.0"),
        ({"limit": -1}, ValueError, r"limit must be a non-negative integer, got -1"),
        ({"alike": 0}, ValueError, r"alike must be a positive integer, got 0"),
        ({"z": -1.0}, ValueError, r"z must be >= 0 \(a number of standard errors\), got -1.0"),
        (
            {"judge": "mean"},
            ValueError,
            r"judge must be 'estimate' \(θ\*'s estimate now\) or 'returns' \(the mean of the "
            r"stalled returns\), got 'mean'",
        ),
        (
            {"early": 5, "trials": 3},
            ValueError,
            r"early=5 must not exceed trials=3: the challenger is judged at the latest after "
            r"its trials",
        ),
    ],
)
def test_stall_restart_bad_input(kwargs: dict[str, Any], error: type, message: str) -> None:
    from scarce.learning import AdamStep, StallRestart

    args: dict[str, Any] = {"inner": AdamStep()}
    args.update(kwargs)
    with pytest.raises(error, match=message):
        StallRestart(**args)
