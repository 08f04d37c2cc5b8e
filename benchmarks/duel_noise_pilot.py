r"""Pilot (issue 15): how much of a trial's return is the controller's own action noise?

A planned challenger's duel with θ* is judged by the two runs' returns. A
doubly-robust duel would subtract from each return the action-noise control variate
of a model, :math:`\sum_t \gamma^t \big(V(h_t) - Q(h_t, a_t)\big)` with
:math:`V(h_t) = \sum_a \pi(a \mid h_t) Q(h_t, a)` (zero mean under the controller's
own choices, :func:`scarce.planning.history_action_values` for Q, ``pdwis-dr``'s
:func:`scarce.policies.control.control_values` for V). With the *true*
model — the most such a correction could remove — this prints, per problem and
controller (the FSC-2 optimum, it clipped to the plan's box ±3, it at 0.3 of its
logits, a random controller), the mean return, the corrected mean (the same within
noise: the correction is unbiased) and the corrected variance's share of the return's.

    python benchmarks/duel_noise_pilot.py [--problems paint,4x3,loadunload,cheese]
        [--trials 2000] [--optimum-restarts 6]
"""

from __future__ import annotations

import argparse

import numpy as np
from threadpoolctl import threadpool_limits

import scarce
from scarce.envs.registry import model_of
from scarce.planning import history_action_values
from scarce.policies.control import control_values
from scarce.policies.likelihood import encode


def corrected_returns(
    model: scarce.TabularPOMDP,
    policy: scarce.FiniteStateController,
    theta: np.ndarray,
    exp: scarce.Experience,
) -> np.ndarray:
    """Each trial's return plus the true model's action-noise control variate, ``(N,)``."""
    pi = policy.probabilities(theta)  # (M, O, A, M)
    q = history_action_values(model, pi, exp.observations, exp.actions, exp.lengths)  # (N, T, A)
    t = exp.observations.shape[1]
    live = np.arange(t)[None, :] < exp.lengths[:, None]
    data = encode(policy, exp)
    v, _ = control_values(data.block, data.lengths, pi, q)  # pdwis-dr's V(h_t), memory filtered
    taken = np.take_along_axis(q, exp.actions[:, :, None], axis=2)[:, :, 0]
    disc = model.discount ** np.arange(t)
    return np.asarray(exp.returns) + (np.where(live, v - taken, 0.0) * disc).sum(axis=1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="paint,4x3,loadunload,cheese")
    parser.add_argument("--trials", type=int, default=2000)
    parser.add_argument("--optimum-restarts", type=int, default=6)
    args = parser.parse_args(argv)
    if args.trials < 2:
        parser.error(f"--trials must be at least 2 (a variance), got {args.trials}")
    with threadpool_limits(1):
        for name in args.problems.split(","):
            model = model_of(scarce.make(name))
            assert model is not None
            policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
            best = scarce.exact_optimum(model, policy, restarts=args.optimum_restarts, seed=0).theta
            controllers = {
                "optimum": best,
                "optimum clipped to ±3": np.clip(best, -3.0, 3.0),
                "0.3 × optimum": 0.3 * best,
                "random": policy.random_params(np.random.default_rng(0)),
            }
            for label, theta in controllers.items():
                exp = scarce.rollouts(model, policy, theta, args.trials, np.random.default_rng(1))
                plain = np.asarray(exp.returns)
                fixed = corrected_returns(model, policy, theta, exp)
                share = fixed.var() / plain.var() if plain.var() > 0 else float("nan")
                print(
                    f"{name} {label}: mean {plain.mean():.3f}, corrected {fixed.mean():.3f}; "
                    f"sd {plain.std():.3f} -> {fixed.std():.3f}; "
                    f"variance share {share:.3f}"
                )


if __name__ == "__main__":
    main()
