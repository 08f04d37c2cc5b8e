r"""The paper's problems as :class:`TabularPOMDP` models (DESIGN §4, paper §4.1, §5.2)."""

from __future__ import annotations

import numpy as np

from scarce.envs.model import TabularPOMDP

__all__ = ["bandit_hf", "bandit_ht", "load_unload"]


def _bandit(
    name: str, payoffs: list[list[tuple[float, float]]], action_names: tuple[str, str]
) -> TabularPOMDP:
    """One start state; each action moves to payoff states with their own rewards.

    ``payoffs[a]`` lists ``(probability, reward)`` pairs for action ``a``.
    States: ``start`` and one per (action, outcome); payoff states are terminal.
    """
    outcomes = [(a, p, r) for a, pairs in enumerate(payoffs) for p, r in pairs]
    n_s = 1 + len(outcomes)
    n_a = len(payoffs)
    start = np.zeros(n_s)
    start[0] = 1.0
    transitions = np.zeros((n_a, n_s, n_s))
    rewards = np.zeros((n_a, n_s, n_s, 1))
    for s in range(1, n_s):
        transitions[:, s, s] = 1.0
    for k, (a, p, r) in enumerate(outcomes, start=1):
        transitions[a, 0, k] = p
        rewards[a, 0, k, 0] = r
    states = ("start", *(f"a{a + 1}:{r:+g}" for a, _, r in outcomes))
    return TabularPOMDP(
        start=start,
        transitions=transitions,
        observations=np.ones((n_a, n_s, 1)),
        rewards=rewards,
        initial_observations=np.ones((n_s, 1)),
        discount=1.0,
        horizon=1,
        state_names=states,
        action_names=action_names,
        observation_names=("none",),
        name=name,
        terminal=np.arange(n_s) > 0,
    )


def bandit_ht() -> TabularPOMDP:
    """Hidden treasure: a1 pays −10 w.p. .99 and +1090 w.p. .01 (mean 1); a2 pays 0.

    The value of the policy with P(a1) = p is p.
    """
    return _bandit("bandit-ht", [[(0.99, -10.0), (0.01, 1090.0)], [(1.0, 0.0)]], ("a1", "a2"))


def bandit_hf() -> TabularPOMDP:
    """Hidden failure: a1 always pays 1; a2 pays 10 w.p. .99 and −990 w.p. .01 (mean 0).

    The value of the policy with P(a1) = p is p.
    """
    return _bandit("bandit-hf", [[(1.0, 1.0)], [(0.99, 10.0), (0.01, -990.0)]], ("a1", "a2"))


def load_unload(horizon: int = 100, length: int = 5) -> TabularPOMDP:
    r"""The load-unload cart (paper Figure 4).

    Positions ``0..length-1`` on a line; the agent observes only its position.
    Arriving at position 0 loads the cart; arriving at the last position while
    loaded unloads it and pays 1. Actions ``left``/``right`` (blocked at the ends:
    the cart stays put). Start at position 0, loaded. State index is
    ``2 * position + unloaded``. With 5 positions and 100 steps deliveries can
    happen at steps 4, 12, …, 100: the optimal return is 13.
    """
    if length < 2:
        raise ValueError(f"length must be >= 2, got {length}")
    n_s = 2 * length
    last = length - 1
    transitions = np.zeros((2, n_s, n_s))
    rewards = np.zeros((2, n_s, n_s, length))
    observations = np.zeros((2, n_s, length))
    for pos in range(length):
        for unloaded in (0, 1):
            s = 2 * pos + unloaded
            for a, step in ((0, -1), (1, +1)):
                new = min(max(pos + step, 0), last)
                new_unloaded = 0 if new == 0 else (1 if new == last else unloaded)
                s2 = 2 * new + new_unloaded
                transitions[a, s, s2] = 1.0
                if new == last and unloaded == 0:
                    rewards[a, s, s2, :] = 1.0
    for s in range(n_s):
        observations[:, s, s // 2] = 1.0
    initial = np.zeros((n_s, length))
    for s in range(n_s):
        initial[s, s // 2] = 1.0
    start = np.zeros(n_s)
    start[0] = 1.0
    states = tuple(f"{p}{'u' if u else 'l'}" for p in range(length) for u in (0, 1))
    return TabularPOMDP(
        start=start,
        transitions=transitions,
        observations=observations,
        rewards=rewards,
        initial_observations=initial,
        discount=1.0,
        horizon=horizon,
        state_names=states,
        action_names=("left", "right"),
        observation_names=tuple(f"pos{p}" for p in range(length)),
        name="load-unload",
    )
