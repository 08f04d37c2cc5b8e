"""Bounded memory: KeepRelevant forgets the trials that weigh least (issue 17, part 3)."""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController
from scarce.learning import KeepRelevant, LearnConfig
from tests.naive import naive_evaluate


def _fill(
    keep: KeepRelevant, env: gym.Env[Any, Any], policy: FiniteStateController, k: int
) -> tuple[scarce.Proxy, list[np.ndarray]]:
    rng = np.random.default_rng(4)
    proxy = scarce.Proxy(policy, "wis")
    thetas = []
    for _ in range(k):
        theta = policy.random_params(rng)
        thetas.append(theta)
        proxy = keep(proxy, theta, scarce.sample(env, policy, theta, rng))
    return proxy, thetas


def test_the_store_is_cut_back_to_the_cap_in_batches(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    keep = KeepRelevant(cap=8, slack=0.5, recent=3)
    sizes = []
    rng = np.random.default_rng(0)
    proxy = scarce.Proxy(fsc2, "wis")
    for _ in range(30):
        theta = fsc2.random_params(rng)
        episode = scarce.sample(short_env, fsc2, theta, rng)
        proxy = keep(proxy, theta, episode)
        sizes.append(len(proxy))
        assert np.array_equal(proxy.behaviour_thetas[-1], theta)  # the newest trial stays
    assert max(sizes) == 12 and sizes[:12] == list(range(1, 13)) and sizes[12] == 8


@pytest.mark.parametrize("rule", ["share", "weight"])
def test_the_cut_keeps_the_most_relevant_and_a_valid_mixture(
    fsc2: FiniteStateController, rule: Literal["share", "weight"]
) -> None:
    env = scarce.make("load-unload", horizon=6)
    keep = KeepRelevant(cap=10, slack=0.2, recent=4, rule=rule)
    after, thetas = _fill(keep, env, fsc2, 13)  # the 13th trial triggers the cut
    assert len(after) == 10
    full, _ = _fill(KeepRelevant(cap=10**6), env, fsc2, 13)
    # naive relevance on the 13 trials, under the last 4 policies: the largest share of a
    # policy's summed weight ("share") or the largest log weight ("weight")
    recent = full.behaviour_thetas[-4:]
    relevance = np.full(13, -np.inf)
    for t in recent:
        w = np.exp(full.log_weights(t))
        r = w / w.sum() if rule == "share" else w
        relevance = np.maximum(relevance, np.log(r))
    relevance[-1] = np.inf
    kept = np.sort(np.argsort(-relevance, kind="stable")[:10])
    assert np.array_equal(after.behaviour_thetas, full.behaviour_thetas[kept])
    # the mixture denominator is over exactly the kept trials: the paper's double loop agrees
    exp = full.experience
    data = [(full.behaviour_thetas[i], float(exp.returns[i]), exp.episode(int(i))) for i in kept]
    value, grad = naive_evaluate(fsc2, data, thetas[3])
    est = after.evaluate(thetas[3])
    assert est.value == pytest.approx(value, rel=1e-9)
    assert np.allclose(est.gradient, grad, rtol=1e-7, atol=1e-10)


def test_learning_with_a_cap_and_bad_caps(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    result = scarce.learn(short_env, fsc2, 30, seed=0, max_trials=10)
    assert result.n_trials <= 12 and len(result.records) == 30
    with pytest.raises(ValueError, match="max_trials must be a positive integer"):
        LearnConfig(max_trials=0)
    with pytest.raises(ValueError, match="slack must be"):
        KeepRelevant(cap=5, slack=0.0)
    with pytest.raises(ValueError, match="rule must be 'share', 'weight' or 'policy', got 'new"):
        KeepRelevant(cap=5, rule="newest")  # type: ignore[arg-type]


def test_logged_trials_are_not_dropped(fsc2: FiniteStateController) -> None:
    proxy = scarce.Proxy(fsc2, "wis")
    rng = np.random.default_rng(1)
    env = scarce.make("load-unload", horizon=6)
    exp = scarce.rollouts(env, fsc2, fsc2.random_params(rng), 3, rng)
    proxy.extend_logged(exp, np.log(np.full(exp.actions.shape, 0.5)) * (exp.actions >= 0))
    keep = KeepRelevant(cap=1, slack=0.5)
    with pytest.raises(ValueError, match="cannot drop logged trials"):
        keep(proxy, fsc2.random_params(rng), scarce.sample(env, fsc2, fsc2.random_params(rng), rng))


def test_the_cut_forgets_no_noise() -> None:
    """The dropped trials' returns stay in proxy.forgotten: the noise of a trial is unchanged.

    Without them the kept trials (mostly the recent policies') would set the
    evidence gate's σ alone.
    """
    env = scarce.make("tiger", horizon=5)
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(1)
    pool = [policy.random_params(rng) for _ in range(4)]  # few policies: many repeats
    keep, full = KeepRelevant(cap=12, slack=0.25, recent=2), scarce.Proxy(policy, "wis")
    proxy = scarce.Proxy(policy, "wis")
    for k in range(40):
        theta = pool[int(rng.integers(4))] if k % 3 else policy.random_params(rng)
        episode = scarce.sample(env, policy, theta, rng)
        full.add(theta, episode)
        proxy = keep(proxy, theta, episode)
    assert len(proxy) < 40 and proxy.forgotten.n_trials + len(proxy) == 40
    n = policy.n_choices
    everything = scarce.trial_noise(full.behaviour_thetas, full.experience.returns, n)
    kept_only = scarce.trial_noise(proxy.behaviour_thetas, proxy.experience.returns, n)
    remembered = scarce.trial_noise(
        proxy.behaviour_thetas, proxy.experience.returns, n, forgotten=proxy.forgotten
    )
    assert remembered == pytest.approx(everything, rel=1e-12)
    assert kept_only != pytest.approx(everything, rel=1e-3)  # the cut alone would move it
    query = np.stack([*pool, policy.random_params(rng)])
    assert scarce.policy_noise(
        proxy.behaviour_thetas, proxy.experience.returns, query, n, forgotten=proxy.forgotten
    ) == pytest.approx(
        scarce.policy_noise(full.behaviour_thetas, full.experience.returns, query, n), rel=1e-12
    )


def test_keep_restores_the_kept_trials_and_checks_its_index(fsc2: FiniteStateController) -> None:
    env = scarce.make("load-unload", horizon=6)
    rng = np.random.default_rng(2)
    proxy = scarce.Proxy(fsc2, "pdwis")
    thetas = [fsc2.random_params(rng) for _ in range(9)]
    for t in thetas:
        proxy.add(t, scarce.sample(env, fsc2, t, rng))
    proxy.use("wis")
    kept = proxy.keep(np.array([7, 1, 4]))
    assert kept.estimator == "wis" and kept.store.per_decision  # the same kind of store
    fresh = scarce.Proxy(fsc2, "wis")
    fresh.extend(proxy.behaviour_thetas[[1, 4, 7]], proxy.experience.subset([1, 4, 7]))
    assert kept.evaluate(thetas[0]).value == fresh.evaluate(thetas[0]).value
    assert kept.forgotten.n_trials == 6 and proxy.forgotten.n_trials == 0
    again = kept.keep(np.array([2]))  # forgetting accumulates
    assert again.forgotten.n_trials == 8
    assert np.array_equal(again.behaviour_thetas[0], thetas[7])
    for bad, message in [
        (np.array([1, 1]), r"distinct trial numbers in \[0, 9\)"),
        (np.array([9]), r"distinct trial numbers in \[0, 9\)"),
        (np.array([0.5]), "1-D array of integers"),
        (np.array([[0]]), "1-D array of integers"),
    ]:
        with pytest.raises(ValueError, match=message):
            proxy.keep(bad)


def test_return_groups_merge_like_the_pooled_trials(rng: np.random.Generator) -> None:
    base = rng.normal(size=(5, 3))
    pick = rng.integers(0, 5, size=50)
    returns = np.where(pick == 0, 7.0, rng.normal(size=50) * (1 + pick))  # policy 0 never varies
    a = scarce.ReturnGroups.of(base[pick[:20]], returns[:20])
    b = scarce.ReturnGroups.of(base[pick[20:]], returns[20:])
    merged, direct = a.merge(b), scarce.ReturnGroups.of(base[pick], returns)
    assert np.array_equal(merged.thetas, direct.thetas)
    assert np.array_equal(merged.counts, direct.counts) and merged.n_trials == 50
    assert np.allclose(merged.means, direct.means, rtol=1e-12)
    assert np.allclose(merged.squares, direct.squares, rtol=1e-10, atol=1e-12)
    zero = np.flatnonzero(np.all(merged.thetas == base[0], axis=1))
    assert merged.squares[zero] == 0.0  # returns that never vary stay exactly at 0
    assert a.merge(scarce.ReturnGroups.empty(3)) is a
    with pytest.raises(ValueError, match=r"thetas must be \(N, P\) and returns \(N,\)"):
        scarce.ReturnGroups.of(base, returns)


def _twins(rule: Literal["share", "weight", "policy"]) -> list[np.ndarray]:
    """Kept behaviour parameters of two runs with the same policies but other histories."""
    env = scarce.make("tiger", horizon=6)
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    thetas = [policy.random_params(np.random.default_rng(k % 7)) for k in range(16)]
    kept = []
    for world in (0, 1):
        rng = np.random.default_rng(100 + world)
        keep, proxy = KeepRelevant(cap=8, slack=0.5, recent=3, rule=rule), scarce.Proxy(policy)
        for t in thetas[:13]:  # the 13th trial triggers the cut
            proxy = keep(proxy, t, scarce.sample(env, policy, t, rng))
        kept.append(proxy.behaviour_thetas)
    return kept


def test_the_policy_rule_is_blind_to_the_histories() -> None:
    """rule="policy" keeps the same trials whatever they saw; the weight rule does not."""
    a, b = _twins("policy")
    assert len(a) == 8 and np.array_equal(a, b)
    a, b = _twins("weight")
    assert not np.array_equal(a, b)


def test_the_policy_rule_keeps_the_policies_nearest_the_recent_ones(
    fsc2: FiniteStateController,
) -> None:
    env = scarce.make("load-unload", horizon=6)
    keep = KeepRelevant(cap=10, slack=0.2, recent=4, rule="policy")
    after, thetas = _fill(keep, env, fsc2, 13)
    n_rows = fsc2.n_memory * fsc2.n_obs

    def rules(theta: np.ndarray) -> np.ndarray:
        return fsc2.probabilities(theta).reshape(n_rows, -1)

    distance = [
        min(
            np.mean([0.5 * np.abs(a - b).sum() for a, b in zip(rules(r), rules(t), strict=True)])
            for r in thetas[-4:]
        )
        for t in thetas
    ]
    relevance = -np.array(distance)
    relevance[-1] = np.inf
    kept = np.sort(np.argsort(-relevance, kind="stable")[:10])
    assert np.array_equal(after.behaviour_thetas, np.array(thetas)[kept])
