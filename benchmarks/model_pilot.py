"""Pilot (issue 15): learn by the exact gradient of a POMDP model fitted to the stored trials.

An input-output HMM with ``--states`` hidden states is fitted to every trial so
far by EM (Baum-Welch with the actions as inputs: start and first-observation
distributions, transitions ``T[a, s, s']``, observations ``O[a, s', o]``, and
the reward as a Gaussian emission with mean ``R[a, s, s']``, warm-started from
the last fit); then one Adam step (lr 0.15, logits boxed to ±5, as learn's
defaults) on :func:`scarce.planning.exact_value_and_gradient` of the FSC-2 in
the fitted model; the next trial runs the new θ. Tuning seeds
(``SeedSequence(k, spawn_key=(7,))``); prints the mean score (the race's
scales) after 10, 25, 50 trials and at the end.

    python benchmarks/model_pilot.py [--problems tiger,paint] [--seeds 3] [--states 8]
        [--trials 50]

Measured (this script, 3 seeds, 50 trials, 8 states): tiger 0.82 / 0.96 / 0.99 at
10 / 25 / 50 (learn's defaults on the same seeds: 0.63 at 10, 0.89 at 25), but
load-unload −0.16 and loadunload −0.03 at 50 — below uniform, the optimiser exploits the
fitted model's errors. A first scratch version (other initial rewards) gave cheese 0.02,
4x3 0.14, shuttle 0.55, network 0.71, paint 0.73 at 50. Not a learner to ship: a model
would have to be a control variate, kept honest by the weights.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

import scarce
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.experience import Experience
from scarce.planning import exact_value_and_gradient

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"
PSEUDO = 1e-3  # pseudo-count of every probability table (keeps rows positive)


class ModelFit:
    """An IOHMM of ``n_states`` states for O observations and A actions, fitted by EM."""

    def __init__(
        self, n_states: int, n_actions: int, n_obs: int, rng: np.random.Generator, scale: float
    ) -> None:
        s, a, o = n_states, n_actions, n_obs
        self.n_states, self.n_actions, self.n_obs = s, a, o
        self.start = rng.dirichlet(np.ones(s))
        self.first_obs = rng.dirichlet(np.ones(o), size=s)  # (S, O)
        self.trans = rng.dirichlet(np.ones(s), size=(a, s))  # (A, S, S')
        self.obs = rng.dirichlet(np.ones(o), size=(a, s))  # (A, S', O)
        self.reward = 0.1 * scale * rng.standard_normal((a, s, s))
        self.var = scale**2
        self.min_var = (0.02 * scale) ** 2 + 1e-12

    def em(self, exp: Experience, iterations: int) -> float:
        """``iterations`` EM steps on ``exp``; the trials' log-likelihood under the model as it
        was before the last M step (the reward as a density)."""
        obs, act, rew, lengths = exp.observations, exp.actions, exp.rewards, exp.lengths
        n, t_max = obs.shape
        steps = np.arange(t_max)[None, :]
        valid = steps < lengths[:, None]
        has_next = steps + 1 < lengths[:, None]
        a = np.maximum(act, 0)
        nxt = np.maximum(np.roll(obs, -1, axis=1), 0)
        loglik = -np.inf
        for _ in range(iterations):
            emit = np.where(has_next[..., None], self.obs[a, :, nxt], 1.0)  # (N, T, S')
            log_r = -0.5 * (rew[..., None, None] - self.reward[a]) ** 2 / self.var
            shift = log_r.max(axis=(2, 3), keepdims=True)  # per step: no underflow
            f = self.trans[a] * emit[:, :, None, :] * np.exp(log_r - shift) + 1e-200
            f = np.where(valid[..., None, None], f, np.eye(self.n_states))
            alpha = np.empty((n, t_max + 1, self.n_states))
            c = np.empty((n, t_max + 1))
            x = self.start[None] * self.first_obs[:, np.maximum(obs[:, 0], 0)].T
            c[:, 0] = x.sum(axis=1)
            alpha[:, 0] = x / c[:, :1]
            for t in range(t_max):
                x = np.einsum("ns,nsk->nk", alpha[:, t], f[:, t])
                c[:, t + 1] = x.sum(axis=1) + 1e-300
                alpha[:, t + 1] = x / c[:, t + 1 : t + 2]
            # log Pr(trials): the scaled forward pass, the reward shifts and the Gaussian's norm
            norm = 0.5 * np.log(2 * np.pi * self.var) * valid.sum()
            loglik = float(np.log(c).sum() + shift[..., 0, 0][valid].sum() - norm)
            beta = np.ones_like(alpha)
            for t in range(t_max - 1, -1, -1):
                beta[:, t] = np.einsum("nsk,nk->ns", f[:, t], beta[:, t + 1]) / c[:, t + 1 : t + 2]
            gamma = alpha * beta  # (N, T+1, S)
            xi = alpha[:, :-1, :, None] * f * beta[:, 1:, None, :] / c[:, 1:, None, None]
            xi = xi * valid[..., None, None]
            g0 = gamma[:, 0]
            self.start = (g0.sum(axis=0) + PSEUDO) / (g0.sum() + PSEUDO * self.n_states)
            first = np.full((self.n_states, self.n_obs), PSEUDO)
            np.add.at(first.T, np.maximum(obs[:, 0], 0), g0)
            self.first_obs = first / first.sum(axis=1, keepdims=True)
            counts = np.full((self.n_actions, self.n_states, self.n_states), PSEUDO)
            np.add.at(counts, a[valid], xi[valid])
            self.trans = counts / counts.sum(axis=2, keepdims=True)
            seen = np.full((self.n_actions, self.n_states, self.n_obs), PSEUDO)
            later = gamma[:, 1:][has_next]  # (K, S') the state after each step with a next obs
            for s in range(self.n_states):
                np.add.at(seen[:, s, :], (a[has_next], nxt[has_next]), later[:, s])
            self.obs = seen / seen.sum(axis=2, keepdims=True)
            weight = np.full((self.n_actions, self.n_states, self.n_states), 1e-9)
            total = np.zeros_like(weight)
            np.add.at(weight, a[valid], xi[valid])
            np.add.at(total, a[valid], xi[valid] * rew[valid][:, None, None])
            self.reward = total / weight
            err = (rew[valid][:, None, None] - self.reward[a[valid]]) ** 2 * xi[valid]
            self.var = max(float(err.sum()) / valid.sum(), self.min_var)
        return loglik

    def model(self, discount: float, horizon: int) -> TabularPOMDP:
        """The fitted POMDP (rewards the same for every next observation)."""
        s, a, o = self.n_states, self.n_actions, self.n_obs
        rewards = np.broadcast_to(self.reward[..., None], (a, s, s, o)).copy()
        return TabularPOMDP(
            start=self.start,
            transitions=self.trans,
            observations=self.obs,
            rewards=rewards,
            initial_observations=self.first_obs,
            discount=discount,
            horizon=horizon,
        )


def run(problem: str, seed: int, trials: int, n_states: int) -> np.ndarray:
    """Exact value of θ after each trial, shape ``(trials,)``."""
    env = scarce.make(problem)
    truth = model_of(env)
    assert truth is not None
    horizon = trial_horizon(truth)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)  # type: ignore[attr-defined]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    theta = policy.random_params(rng)
    m, v = np.zeros_like(theta), np.zeros_like(theta)
    episodes, curve = [], []
    fit: ModelFit | None = None
    for i in range(trials):
        episodes.append(scarce.sample(env, policy, theta, rng))
        exp = Experience.from_episodes(episodes)
        if fit is None:
            r = exp.rewards[0, : exp.lengths[0]]
            fit = ModelFit(n_states, policy.n_actions, policy.n_obs, rng, float(np.ptp(r)) + 1.0)
        fit.em(exp, 20 if i == 0 else 5)
        steps = int(exp.lengths.max())
        _, g = exact_value_and_gradient(fit.model(exp.discount, steps), policy, theta, steps)
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        step = (m / (1 - 0.9 ** (i + 1))) / (np.sqrt(v / (1 - 0.999 ** (i + 1))) + 1e-12)
        theta = np.clip(theta + 0.15 * step, -5.0, 5.0)
        curve.append(exact_value(truth, policy.probabilities(theta), horizon))
    return np.array(curve)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="tiger,paint")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--states", type=int, default=8)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    problems = args.problems.split(",")
    jobs = [(p, k) for p in problems for k in range(args.seeds)]
    curves = Parallel(n_jobs=args.jobs)(
        delayed(run)(p, k, args.trials, args.states) for p, k in jobs
    )
    marks = [m for m in (10, 25, 50) if m < args.trials] + [args.trials]
    print(f"model pilot: {args.states} states, tuning seeds 0..{args.seeds - 1}")
    print("| problem | " + " | ".join(f"score @{m}" for m in marks) + " |")
    print("|---|" + "---:|" * len(marks))
    for p in problems:
        lo, hi = scales[p][0], scales[p][1]
        score = (np.array([c for (q, _), c in zip(jobs, curves, strict=True) if q == p]) - lo) / (
            hi - lo
        )
        print(f"| {p} | " + " | ".join(f"{score[:, m - 1].mean():.2f}" for m in marks) + " |")


if __name__ == "__main__":
    main()
