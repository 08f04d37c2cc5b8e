r"""A constant-time-per-trial ``learn`` for one-step, one-observation, two-action problems.

For the paper's bandits (§4.1) every trial is one action, and the proxy's
mixture denominator of a trial depends only on that action:
:math:`\Phi'_i = \frac1N\sum_j P_{\theta_j}(a_i)`, i.e. :math:`S_1/N` for
:math:`a_1` and :math:`S_2/N` for :math:`a_2` with :math:`S_a = \sum_j P_{\theta_j}(a)`.
The WIS estimate of the policy with :math:`P(a_1) = p` is then

.. math:: \hat V(p) = \frac{p\,\bar R_1 n_1/S_1 + (1-p)\,\bar R_2 n_2/S_2}
                           {p\,n_1/S_1 + (1-p)\,n_2/S_2},

from running sums only. :func:`bandit_curve` runs exactly the loop of
:func:`scarce.learn` with its defaults for such problems (``UniformExplore``,
keep every trial, :class:`scarce.learning.GridSearch`), drawing the same random
numbers in the same order, in O(1) per trial instead of O(N). The tests
check it against :func:`scarce.learn`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scarce._validate import check_probability
from scarce.envs.model import TabularPOMDP
from scarce.learning import first_near_max, is_one_dimensional
from scarce.policies.fsc import FiniteStateController

__all__ = ["bandit_curve", "supports_fast_bandit"]


def supports_fast_bandit(model: TabularPOMDP, policy: FiniteStateController) -> bool:
    """True when :func:`bandit_curve` applies: one step, one observation, two actions."""
    return (
        model.horizon == 1
        and model.n_observations == 1
        and model.n_actions == 2
        and is_one_dimensional(policy)
        and policy.memory == "marginal"
    )


def _pick(cdf: NDArray[np.float64], u: float) -> int:
    x = u * cdf[-1]
    for k in range(cdf.shape[0] - 1):
        if x < cdf[k]:
            return k
    return cdf.shape[0] - 1


def bandit_curve(
    model: TabularPOMDP,
    policy: FiniteStateController,
    n_samples: int,
    p_star: float,
    rng: np.random.Generator,
    points: int = 101,
) -> NDArray[np.float64]:
    """Exact value of θ* after each of ``n_samples`` trials, shape ``(n_samples,)``."""
    if not supports_fast_bandit(model, policy):
        raise ValueError("bandit_curve needs a one-step, one-observation, two-action problem")
    check_probability("p_star", p_star)
    lo = policy.min_probability
    grid = np.linspace(lo, 1 - lo, points)  # P(a1) of GridSearch's candidates
    mean_reward = model.expected_rewards()[:, 0]  # (A,) from the start state
    cdf_start = np.cumsum(model.start)
    cdf_trans = np.cumsum(model.transitions, axis=-1)
    cdf_obs = np.cumsum(model.observations, axis=-1)

    eps = policy.floor

    def draw_p() -> float:
        # policy.random_params then probabilities, in closed form: P(a1) of a Dirichlet(1) row
        d = rng.dirichlet(np.ones(2), size=(1, 1))[0, 0]
        return (1.0 - eps) * d[0] / (d[0] + d[1]) + eps / 2

    p_now = draw_p()  # learn's initial θ*
    s1 = s2 = 0.0  # S_a: sum over trials of P_behaviour(a)
    n1 = n2 = 0
    r1 = r2 = 0.0
    rewards = model.rewards
    one_minus = 1.0 - grid
    out = np.empty(n_samples)
    for i in range(n_samples):
        p = p_now if rng.random() < p_star else draw_p()
        u = rng.random((1, 2, 3))[0]  # the uniforms `sample` draws for a one-step trial
        state = _pick(cdf_start, u[0, 0])
        a = 0 if u[1, 2] * 1.0 < p else 1  # cdf of (p, 1 - p); total is 1 up to rounding
        nxt = _pick(cdf_trans[a, state], u[1, 0])
        o2 = _pick(cdf_obs[a, nxt], u[1, 1])
        reward = float(rewards[a, state, nxt, o2])
        s1 += p
        s2 += 1.0 - p
        if a == 0:
            n1 += 1
            r1 += reward
        else:
            n2 += 1
            r2 += reward
        n = i + 1
        w1 = n / s1 if n1 else 0.0  # 1/Φ' for each action
        w2 = n / s2 if n2 else 0.0
        num = grid * (r1 * w1) + one_minus * (r2 * w2)
        den = grid * (n1 * w1) + one_minus * (n2 * w2)
        values = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        p_now = float(grid[first_near_max(values)])
        out[i] = p_now * mean_reward[0] + (1 - p_now) * mean_reward[1]
    return out
