"""The evidence gate and challenger trials (issue 15, part 2)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController
from scarce.learning import (
    ChallengeExplore,
    CoordinateExplore,
    EvidenceGate,
    FullOptimizer,
    LearnConfig,
    trial_noise,
)


def _naive_noise(thetas: np.ndarray, returns: np.ndarray) -> float:
    groups: dict[bytes, list[float]] = {}
    for t, r in zip(thetas, returns, strict=True):
        if np.all(np.isfinite(t)):
            groups.setdefault(t.tobytes(), []).append(float(r))
    ss = sum(sum((x - np.mean(g)) ** 2 for x in g) for g in groups.values())
    dof = sum(len(g) - 1 for g in groups.values())
    return float(np.sqrt(ss / dof))


def test_trial_noise_pools_repeated_policies(rng: np.random.Generator) -> None:
    base = rng.normal(size=(4, 3))
    pick = rng.integers(0, 4, size=30)
    thetas = base[pick]
    thetas[5] = np.nan  # a logged trial: no parameters
    returns = 10 * pick + rng.normal(scale=2.0, size=30)
    assert trial_noise(thetas, returns) == pytest.approx(_naive_noise(thetas, returns), rel=1e-12)
    # between-policy differences do not count: the spread of all returns is far larger
    assert trial_noise(thetas, returns) < 0.3 * np.std(returns)


def test_trial_noise_without_repeats_and_bad_shapes(rng: np.random.Generator) -> None:
    thetas, returns = rng.normal(size=(5, 2)), rng.normal(size=5)
    assert trial_noise(thetas, returns) == pytest.approx(np.std(returns, ddof=1))
    assert trial_noise(thetas[:1], returns[:1]) == float("inf")
    with pytest.raises(ValueError, match=r"thetas must be \(N, P\) and returns \(N,\)"):
        trial_noise(thetas, returns[:3])


def test_gate_zero_is_the_inner_optimiser(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    plain = scarce.learn(short_env, fsc2, 10, algorithm="proxy", seed=0, estimator="wis", gate=0.0)
    same = scarce.learn(
        short_env,
        fsc2,
        10,
        seed=0,
        algorithm="proxy",
        estimator="wis",
        optimize=EvidenceGate(FullOptimizer(), z=0.0),
        pick_sample=ChallengeExplore(CoordinateExplore(), EvidenceGate(FullOptimizer(), 0.0)),
    )
    for a, b in zip(plain.records, same.records, strict=True):
        assert np.array_equal(a.theta_star, b.theta_star) and a.ret == b.ret


def test_gate_keeps_theta_star_on_one_lucky_return() -> None:
    """Tiger: a policy that reproduces one good trial (ESS 1) must not replace θ* at z = 2.

    θ* was tried four times (returns spread ≈ 245 about their mean); the best
    trial beats θ*'s estimate by ≈ 330 < 2·245·√(1 + 1/4).
    """
    env = scarce.make("tiger")
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(0)
    proxy = scarce.Proxy(policy, "wis")
    star = policy.random_params(rng)
    for _ in range(4):  # θ* tried four times: tiger's returns are noisy
        proxy.add(star, scarce.sample(env, policy, star, rng))
    other = policy.random_params(rng)
    episodes = [scarce.sample(env, policy, other, rng) for _ in range(40)]
    lucky = max(episodes, key=lambda e: e.ret)
    proxy.add(other, lucky)
    inner = FullOptimizer(restarts=0)
    moved, _ = inner(proxy, star, 5, np.random.default_rng(1))
    assert not np.array_equal(moved, star)  # the plain optimiser adopts the lucky trial
    gate = EvidenceGate(FullOptimizer(restarts=0), z=2.0)
    kept, est = gate(proxy, star, 5, np.random.default_rng(1))
    assert np.array_equal(kept, star)
    assert gate.challenger is not None and np.array_equal(gate.challenger, moved)
    assert est.value == proxy.evaluate(star).value
    # the challenger (or θ*, whichever has fewer effective trials) is tried next
    pick = ChallengeExplore(CoordinateExplore(), gate, p_challenge=1.0)
    theta, exploit = pick(policy, proxy, star, 6, np.random.default_rng(2))
    ess_challenger, ess_star = gate.duel_ess
    assert np.array_equal(theta, star if ess_star < ess_challenger else moved)
    assert exploit == (ess_star < ess_challenger)
    gate.reset()
    assert gate.challenger is None


def test_gate_opens_on_a_deterministic_problem(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    """Load-unload's returns do not vary for a fixed policy: the gate must not stall learning."""
    plain = scarce.learn(short_env, fsc2, 40, algorithm="proxy", seed=1, estimator="wis", gate=0.0)
    gated = scarce.learn(short_env, fsc2, 40, algorithm="proxy", seed=1, estimator="wis", gate=1.0)
    assert gated.exact_value is not None and plain.exact_value is not None
    assert gated.exact_value >= plain.exact_value - 1.0


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"gate": -1.0}, "gate must be >= 0"),
        ({"p_challenge": 1.5}, "p_challenge must be in"),
        (
            {"algorithm": "proxy-gradient", "gate": 1.0},
            r"gate=1.0 applies to algorithm='proxy' only \(the full optimiser\); proxy-gradient "
            r"takes no gate: leave it unset or pass algorithm='proxy'",
        ),
        ({"algorithm": "reinforce", "lcb": 0.5}, r"lcb=0.5 applies to algorithm='proxy' only"),
    ],
)
def test_bad_gate_options(options: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        LearnConfig(**options)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="z must be >= 0"):
        EvidenceGate(FullOptimizer(), z=-0.5)


def test_trial_noise_groups_near_deterministic_policies_by_skeleton() -> None:
    """Two versions of a saturated θ* (rounding apart) are one policy; soft ones are not."""
    sure = np.array([9.0, -9.0, -9.0, 9.0])  # two rules, two choices each, p ≈ 1 − 1.5e-8
    nudged = sure + np.array([0.3, 0.0, -0.2, 0.1])
    soft = np.array([0.5, -0.5, 0.2, 0.0])
    thetas = np.stack([sure, nudged, soft, soft + 0.01])
    returns = np.array([1.0, 3.0, 10.0, 20.0])
    # skeleton groups {sure, nudged}; the soft two differ: one group of two, dof 1
    assert trial_noise(thetas, returns, n_choices=2) == pytest.approx(np.sqrt(2.0))
    # exact parameters only: no repeats, the spread of all returns
    assert trial_noise(thetas, returns) == pytest.approx(np.std(returns, ddof=1))


def test_a_per_decision_proxy_switches_estimators_exactly(rng: np.random.Generator) -> None:
    env = scarce.make("tiger")
    policy = FiniteStateController(3, 3, 2)
    wis, pd = scarce.Proxy(policy, "wis"), scarce.Proxy(policy, "pdwis")
    for _ in range(12):
        theta = policy.random_params(rng)
        episode = scarce.sample(env, policy, theta, rng)
        wis.add(theta, episode)
        pd.add(theta, episode)
    theta = policy.random_params(rng)
    before = pd.evaluate(theta)
    pd.use("wis")
    a, b = wis.evaluate(theta), pd.evaluate(theta)
    assert a.value == pytest.approx(b.value, rel=1e-12) and a.ess == pytest.approx(b.ess)
    assert np.allclose(a.gradient, b.gradient, rtol=1e-10, atol=1e-12)
    pd.use("pdwis")
    assert pd.evaluate(theta).value == before.value
    with pytest.raises(ValueError, match="keeps no prefix denominators"):
        wis.use("pdwis")


def test_noise_switch_picks_wis_on_deterministic_returns(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    from scarce.learning import NoiseSwitch

    rng = np.random.default_rng(3)
    proxy = scarce.Proxy(fsc2, "pdwis")
    theta = fsc2.random_params(rng)
    episode = scarce.sample(short_env, fsc2, theta, rng)
    proxy.add(theta, episode)
    proxy.add(theta, episode)  # the same policy, the same return: no noise
    switch = NoiseSwitch(FullOptimizer(restarts=0))
    switch(proxy, theta, 2, np.random.default_rng(0))
    assert proxy.estimator == "wis"
    other = scarce.Episode.from_arrays(
        episode.observations, episode.actions, episode.rewards + 1.0, episode.memories
    )
    proxy.add(theta, other)  # now one policy returned two different values
    switch(proxy, theta, 3, np.random.default_rng(0))
    assert proxy.estimator == "pdwis"
    auto = scarce.learn(short_env, fsc2, 15, algorithm="proxy", seed=0, estimator="auto", gate=1.0)
    assert len(auto.records) == 15
    with pytest.raises(ValueError, match=r"unknown estimator 'pd'; choose one of .*auto"):
        LearnConfig(estimator="pd")  # type: ignore[arg-type]


def test_offline_learning_is_not_gated(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    """Before any trial θ* is a random start: the first optimisation must adopt its result."""
    rng = np.random.default_rng(2)
    proxy = scarce.Proxy(fsc2, "pdwis")
    for _ in range(20):
        theta = fsc2.random_params(rng)
        proxy.add(theta, scarce.sample(short_env, fsc2, theta, rng))
    gated = scarce.learn(short_env, fsc2, 0, algorithm="proxy", seed=0, proxy=proxy, gate=50.0)
    learner = scarce.Learner(fsc2, seed=0, algorithm="proxy")  # the same random start θ*
    assert not np.array_equal(gated.theta, learner.theta_star)
    plain = scarce.learn(short_env, fsc2, 0, algorithm="proxy", seed=0, proxy=proxy, gate=0.0)
    assert np.array_equal(gated.theta, plain.theta)


def _naive_policy_noise(
    thetas: np.ndarray, returns: np.ndarray, query: np.ndarray, strength: float
) -> np.ndarray:
    groups: dict[bytes, list[float]] = {}
    for t, r in zip(thetas, returns, strict=True):
        groups.setdefault(t.tobytes(), []).append(float(r))
    variances = [np.var(g, ddof=1) for g in groups.values() if len(g) >= 2]
    prior = float(np.mean(variances))
    out = []
    for q in query:
        g = groups.get(q.tobytes(), [])
        dof = max(len(g) - 1, 0)
        ss = sum((x - np.mean(g)) ** 2 for x in g) if g else 0.0
        out.append(np.sqrt((ss + strength * prior) / (dof + strength)))
    return np.array(out)


@pytest.mark.parametrize("strength", [0.5, 2.0, 10.0])
def test_policy_noise_shrinks_each_policy_towards_the_typical_one(
    rng: np.random.Generator, strength: float
) -> None:
    base = rng.normal(size=(4, 3))
    pick = np.array([0] * 12 + [1] * 3 + [2] * 2 + [3])  # policy 3 tried once
    scale = np.array([0.0, 5.0, 1.0, 9.0])[pick]  # policy 0 never varies
    returns = 10 * pick + scale * rng.normal(size=len(pick))
    query = np.vstack([base, rng.normal(size=(1, 3))])  # the four, and one never tried
    got = scarce.policy_noise(base[pick], returns, query, strength=strength)
    assert got == pytest.approx(_naive_policy_noise(base[pick], returns, query, strength))
    # the policy tried once and the one never tried get the typical policy's noise
    typical = np.mean([0.0, np.var(returns[12:15], ddof=1), np.var(returns[15:17], ddof=1)])
    assert got[3] == got[4] == pytest.approx(np.sqrt(typical))
    # one pooled sigma is dominated by the policy tried most (zero spread)
    assert trial_noise(base[pick], returns) < got[3]
    with pytest.raises(ValueError, match="strength must be > 0"):
        scarce.policy_noise(base[pick], returns, query, strength=0.0)


def test_gate_judges_a_challenger_tried_once_by_a_typical_policys_noise() -> None:
    """Tiger: θ* (always listen) never varies; one lucky trial of a door-opener must not win.

    One pooled σ is θ*'s zero spread diluted by two noisy trials of another
    policy, small enough to let the lucky trial through; the challenger's own
    noise (a typical policy's) keeps θ*.
    """
    env = scarce.make("tiger", horizon=4)
    policy = FiniteStateController(env.observation_space.n, env.action_space.n, 1)
    rng = np.random.default_rng(3)
    listen = np.zeros((policy.n_obs, 3))
    listen[:, 0] = 1.0
    star = policy.params(listen)
    opener = listen.copy()
    opener[1] = [0.0, 1.0, 0.0]  # open the left door on hearing the tiger on the right
    challenger = policy.params(opener)
    proxy = scarce.Proxy(policy, "wis")
    for _ in range(40):
        proxy.add(star, scarce.sample(env, policy, star, rng))
    uniform = policy.uniform_params()
    for _ in range(3):
        proxy.add(uniform, scarce.sample(env, policy, uniform, rng))
    tries = [scarce.sample(env, policy, challenger, rng) for _ in range(30)]
    proxy.add(challenger, max(tries, key=lambda e: e.ret))  # mean of the 30 returns: -32
    assert proxy.evaluate(challenger).value > proxy.evaluate(star).value + 20

    def propose(
        p: scarce.Proxy, theta_star: np.ndarray, i: int, g: np.random.Generator
    ) -> tuple[np.ndarray, scarce.Estimate]:
        return challenger.copy(), p.evaluate(challenger)

    pooled = EvidenceGate(propose, z=1.0, noise="pooled")
    adopted, _ = pooled(proxy, star, 44, np.random.default_rng(0))
    assert np.array_equal(adopted, challenger)
    own = EvidenceGate(propose, z=1.0, noise="policy")
    kept, _ = own(proxy, star, 44, np.random.default_rng(0))
    assert np.array_equal(kept, star) and own.challenger is not None
    var_challenger, var_star = own.duel_variance
    assert var_challenger > var_star  # the challenger is the one to try again
    with pytest.raises(ValueError, match="noise must be 'policy' or 'pooled'"):
        EvidenceGate(propose, noise="per-trial")  # type: ignore[arg-type]


def test_offline_learning_needs_the_full_optimiser(
    short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    """proxy-gradient (the default) takes one Adam step per call: offline, it is refused."""
    rng = np.random.default_rng(2)
    proxy = scarce.Proxy(fsc2, "pdwis")
    theta = fsc2.random_params(rng)
    proxy.add(theta, scarce.sample(short_env, fsc2, theta, rng))
    with pytest.raises(
        ValueError,
        match=r"offline learning \(n_samples=0\) optimises the logged trials fully: pass "
        r"algorithm='proxy' \(proxy-gradient would take one Adam step on them\)",
    ):
        scarce.learn(short_env, fsc2, 0, seed=0, proxy=proxy)
