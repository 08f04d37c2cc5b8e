r"""The ``learn`` loop (paper §3, Table ``learn``; DESIGN §1) and its results.

.. code-block:: text

    learn(N):  D = (), θ* = random policy
               for i in 1..N:
                   θ  = pick_sample(D, θ*)
                   R,h = sample(θ)
                   D  = add_data(D, (θ, R, h))
                   θ* = optimize(D, θ*)

``algorithm="reinforce"`` is Williams' REINFORCE: pick θ*, keep the newest
trial only, one IS-gradient step of decreasing size. ``"reinforce-explore"``
is Meuleau et al.'s variant: the trial comes from a mixture of θ* and a random
policy and the step is corrected by the likelihood ratio. ``"proxy-gradient"``
picks θ*, keeps every trial and takes an Adam step up the full-history
estimate (:class:`~scarce.learning.AdamStep`). Offline learning
(no trials, a proxy of logged data) is the same loop stopped after its first
optimisation.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Unpack

import gymnasium as gym
import numpy as np
from threadpoolctl import threadpool_limits

from scarce._types import FloatArray
from scarce._validate import check_non_negative_int
from scarce.envs.registry import check_policy_fits, model_of
from scarce.exact import exact_value, trial_horizon
from scarce.experience import Episode
from scarce.learning.add_data import AddData
from scarce.learning.ask_tell import Learner, Suggestion
from scarce.learning.config import LearnConfig, LearnOptions, resolve_config
from scarce.learning.optimize import Optimize
from scarce.learning.pick_sample import PickSample
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy
from scarce.sampling import sample

__all__ = ["LearnResult", "TrialRecord", "iter_learn", "learn", "trial_rng"]


def trial_rng(trial_seed: int, i: int) -> np.random.Generator:
    """The generator of trial ``i``'s noise under ``LearnConfig.trial_seed``: its own stream,
    ``SeedSequence(trial_seed, spawn_key=(i,))``, whatever the learner drew before it.

    ``learn`` runs trial ``i`` (1-based) with it; an ask-and-tell loop that wants the
    same noise samples its ``i``-th suggestion with it too.
    """
    check_non_negative_int("trial_seed", trial_seed)
    check_non_negative_int("i", i)
    return np.random.default_rng(np.random.SeedSequence(int(trial_seed), spawn_key=(int(i),)))


@dataclass(frozen=True)
class TrialRecord:
    """What happened at trial ``i`` (1-based) of a learn run.

    ``theta``: parameters of the policy tried; ``ret``: its return;
    ``exploit``: whether ``pick_sample`` chose θ*; ``theta_star``: the best
    policy after optimising; ``estimate``/``ess``: the proxy's estimate of it;
    ``exact_value``: its true value when the environment has a model, else
    None — over the trials' horizon, the basis of ``estimate`` too; ``se``: the
    estimate's standard error (NaN where the estimator has none).
    """

    i: int
    theta: FloatArray
    ret: float
    exploit: bool
    theta_star: FloatArray
    estimate: float
    ess: float
    exact_value: float | None
    seconds: float
    se: float = float("nan")


@dataclass(frozen=True)
class LearnResult:
    """Outcome of :func:`learn`: the final θ*, its estimate and value, and every trial.

    ``se`` is the final estimate's standard error; ``n_trials`` how many stored
    trials it rests on (the new ones and any logged ones passed in).
    """

    theta: FloatArray
    estimate: float
    ess: float
    exact_value: float | None
    records: tuple[TrialRecord, ...]
    policy: FiniteStateController
    algorithm: str
    seconds: float
    se: float = float("nan")
    n_trials: int = 0

    @property
    def curve(self) -> FloatArray:
        """Exact value of θ* after each trial, shape ``(N,)`` (NaN without a model)."""
        return np.array([np.nan if r.exact_value is None else r.exact_value for r in self.records])

    @property
    def returns(self) -> FloatArray:
        """Return of each trial, shape ``(N,)``."""
        return np.array([r.ret for r in self.records])


class _Run:
    """One run of the loop: a :class:`~scarce.learning.Learner` and the environment it tries."""

    def __init__(
        self,
        env: gym.Env[Any, Any],
        policy: FiniteStateController,
        config: LearnConfig,
        rng: np.random.Generator,
        pick_sample: PickSample | None,
        add_data: AddData | None,
        optimize: Optimize | None,
        proxy: Proxy | None,
        storage: str | Path | None = None,
    ) -> None:
        check_policy_fits(policy, env)
        self.model = model_of(env)
        self.learner = Learner(
            policy,
            config,
            seed=rng,
            pick_sample=pick_sample,
            add_data=add_data,
            optimize=optimize,
            proxy=proxy,
            storage=storage,
        )
        self.env, self.policy = env, policy
        self.config, self.rng = self.learner.config, self.learner.rng
        self._known: tuple[bytes, float] | None = None  # θ* often survives a trial

    @property
    def data(self) -> Proxy:
        return self.learner.data

    @property
    def theta_star(self) -> FloatArray:
        return self.learner.theta_star

    @property
    def estimate(self) -> Estimate | None:
        return self.learner.estimate

    def start(self) -> None:
        """Optimise on the stored trials, if any (offline learning stops here)."""
        self.learner.start()

    def exact(self, theta: FloatArray) -> float | None:
        """Exact value of ``theta`` over the trials' horizon (None without a model)."""
        if self.model is None:
            return None
        key = theta.tobytes()
        if self._known is None or self._known[0] != key:
            steps = trial_horizon(self.model, self.config.horizon)
            value = exact_value(self.model, self.policy.probabilities(theta), steps)
            self._known = (key, value)
        return self._known[1]

    def trial(self, i: int, last: bool) -> TrialRecord:
        """Trial ``i``: ask (or take the suggestion a resumed log left pending), run, tell."""
        t0 = time.perf_counter()
        pending = self.learner.pending
        suggestion = self.learner.suggestion(pending[0]) if pending else self.learner.ask()
        seed = self.config.trial_seed
        noise = self.rng if seed is None else trial_rng(seed, i)
        episode = sample(
            self.env, self.policy, suggestion.theta, noise, horizon=self.config.horizon
        )
        est = self.learner.tell(suggestion.id, episode)
        return self.record(i, last, suggestion, episode, est, time.perf_counter() - t0)

    def resumed(self, n_samples: int) -> list[TrialRecord]:
        """Records of the trials a resumed study already held (none without storage)."""
        told = self.learner.resumed
        if len(told) > n_samples:
            raise ValueError(
                f"the study already holds {len(told)} trials, more than the {n_samples} asked for"
            )
        return [
            self.record(k, k == n_samples, t.suggestion, t.episode, t.estimate, 0.0, t.theta_star)
            for k, t in enumerate(told, 1)
        ]

    def record(
        self,
        i: int,
        last: bool,
        suggestion: Suggestion,
        episode: Episode,
        est: Estimate,
        seconds: float,
        theta_star: FloatArray | None = None,
    ) -> TrialRecord:
        """The :class:`TrialRecord` of trial ``i`` (θ*: the learner's now, unless given)."""
        if theta_star is None:
            theta_star = self.learner.theta_star
        due = i % self.config.exact_every == 0 or last
        exact = self.exact(theta_star) if due else None
        return TrialRecord(
            i,
            suggestion.theta,
            episode.ret,
            suggestion.exploit,
            theta_star.copy(),
            est.value,
            est.ess,
            exact,
            seconds,
            est.se,
        )


def _make_run(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    config: LearnConfig | None,
    options: LearnOptions,
    seed: int | np.random.Generator,
    pick_sample: PickSample | None,
    add_data: AddData | None,
    optimize: Optimize | None,
    proxy: Proxy | None,
    storage: str | Path | None = None,
) -> _Run:
    check_non_negative_int("n_samples", n_samples)
    cfg = resolve_config(config, options)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return _Run(env, policy, cfg, rng, pick_sample, add_data, optimize, proxy, storage)


def _trials(run: _Run, n_samples: int) -> Iterator[TrialRecord]:
    # The loop's matrix products are tiny: BLAS threads only add overhead and,
    # in parallel sweeps, oversubscribe the cores.
    with threadpool_limits(limits=1, user_api="blas"):
        run.start()
        done = run.resumed(n_samples)
        yield from done
        for i in range(len(done) + 1, n_samples + 1):
            yield run.trial(i, i == n_samples)


def iter_learn(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    config: LearnConfig | None = None,
    *,
    seed: int | np.random.Generator = 0,
    pick_sample: PickSample | None = None,
    add_data: AddData | None = None,
    optimize: Optimize | None = None,
    proxy: Proxy | None = None,
    storage: str | Path | None = None,
    **options: Unpack[LearnOptions],
) -> Iterator[TrialRecord]:
    r"""Run the learn loop, yielding a :class:`TrialRecord` after every trial.

    Arguments are checked when it is called; the trials run as the returned
    iterator is consumed.

    Parameters
    ----------
    env:
        A Gymnasium environment with ``Discrete`` spaces (tabular models run in
        compiled code and report exact values of θ*).
    policy:
        The policy class searched.
    n_samples:
        Number of trials N in the environment.
    config, options:
        A :class:`~scarce.learning.LearnConfig`, or its fields as keywords
        (``p_star``, ``estimator``, ``algorithm``, ``restarts``, ``max_iter``,
        ``tol``, ``lr``, ``baseline``, ``explore``, ``explore_scale``,
        ``explore_bonus``, ``lcb``,
        ``horizon``, ``exact_every``, ``gate``, ``p_challenge``, ``max_trials``,
        ``window``, ``control``, ``model_states``, ``model_restarts``, ``model_lean``,
        ``model_history``, ``model_gradient``,
        ``snr``, ``init_scale``, ``beta2``, ``model_test``, ``model_fallback``,
        ``noise_draws``, ``stall_restarts``, ``stall_judge``, ``model_plans``,
        ``model_plan_restarts``, ``model_plan_iter``, ``model_plan_history``, ``trial_seed``;
        see :class:`~scarce.learning.LearnConfig`).
        An unknown keyword is a ``TypeError``.
    seed:
        Seed or generator; everything random is drawn from it.
    pick_sample, add_data, optimize:
        Replace the algorithm's routines (stateful ones are reset first).
    proxy:
        Start from stored trials (logged data); a new empty proxy by default.
        It is switched to the configuration's estimator (a per-decision one
        needs a proxy made with a per-decision estimator).
    storage:
        A study folder that logs every trial as it is told
        (:mod:`scarce.learning.storage`). If it already holds a study made with
        the same policy, configuration and seed, the run resumes it: the
        trials it holds are replayed (and yielded first), a trial left running
        is run again, and the run ends where an uninterrupted one would.
    """
    run = _make_run(
        env,
        policy,
        n_samples,
        config,
        options,
        seed,
        pick_sample,
        add_data,
        optimize,
        proxy,
        storage,
    )
    return _trials(run, int(n_samples))


def learn(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    config: LearnConfig | None = None,
    *,
    seed: int | np.random.Generator = 0,
    pick_sample: PickSample | None = None,
    add_data: AddData | None = None,
    optimize: Optimize | None = None,
    proxy: Proxy | None = None,
    callback: Callable[[TrialRecord], None] | None = None,
    storage: str | Path | None = None,
    **options: Unpack[LearnOptions],
) -> LearnResult:
    """Run the learn loop to the end; see :func:`iter_learn` for the parameters.

    ``callback`` is called with each :class:`TrialRecord` (for progress bars).
    With ``n_samples=0``, ``algorithm="proxy"`` and a ``proxy`` of logged trials,
    learning is purely offline: the loop's first optimisation of the proxy, no
    new trials.
    """
    t0 = time.perf_counter()
    run = _make_run(
        env,
        policy,
        n_samples,
        config,
        options,
        seed,
        pick_sample,
        add_data,
        optimize,
        proxy,
        storage,
    )
    if n_samples == 0 and not len(run.data):
        raise ValueError("n_samples must be >= 1 to learn anything (or pass logged trials)")
    if n_samples == 0 and run.config.algorithm == "proxy-gradient":
        raise ValueError(
            "offline learning (n_samples=0) optimises the logged trials fully: pass "
            "algorithm='proxy' (proxy-gradient would take one Adam step on them)"
        )
    records = []
    for record in _trials(run, int(n_samples)):
        records.append(record)
        if callback is not None:
            callback(record)
    assert run.estimate is not None
    if records:
        last = records[-1]
        theta, exact = last.theta_star, last.exact_value
    else:
        theta = run.theta_star
        with threadpool_limits(limits=1, user_api="blas"):
            exact = run.exact(theta)
    est = run.estimate
    return LearnResult(
        theta,
        est.value,
        est.ess,
        exact,
        tuple(records),
        policy,
        run.config.algorithm,
        time.perf_counter() - t0,
        est.se,
        len(run.data),
    )
