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
    # naive relevance on the 13 trials, under the last 4 policies: the largest share of a
    # policy's summed weight ("share") or the largest log weight ("weight")
    full, _ = _fill(KeepRelevant(cap=10**6), env, fsc2, 13)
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
    with pytest.raises(ValueError, match="rule must be 'share' or 'weight', got 'newest'"):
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
