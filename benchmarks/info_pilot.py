"""Pilot (issue 15): are the plans short of information — do the loop's own trials fit worse models?

Runs ``scarce.learn`` with the defaults for ``--trials`` trials on each problem
(seeds ``SeedSequence(k, spawn_key=(11,))``, the diagnosis streams of
``benchmarks/diagnose.py``, apart from the tuning and report seeds), then plans
as a plan of the loop does — the likeliest of ``model_plan_restarts`` fits of
``model_states`` states after ``model_plan_iter`` EM steps, then L-BFGS-B on the
fit's exact value from θ* and three fresh starts (logits boxed to ±3, 100
iterations) — in fits to four sets of as many trials:

* ``loop``: trials of the loop's own policies, one fresh trial of each;
* ``diverse .3`` / ``diverse 1``: each trial its own random controller, 0.3 / 1
  times ``policy.random_params``;
* ``loop + M``: the loop's trials and ``--extra`` (M) of the ``diverse 1`` ones.

``--start`` chooses EM's starts: ``random`` (the loop's), ``lean`` (each random
start's observation rows leaning ``--lean`` to one observation per state,
``fit_models(lean=)``), ``history`` (the trials' histories clustered by their last
``--history`` steps, ``fit_models(history=)``) or ``true`` (one start, the true model:
the likelihood and plan a fit could reach, for the gap EM's local optima leave).

Prints each plan's race score in truth (0: uniform, 1: the FSC-2 optimum from
``exact_optimum`` with ``--optimum-restarts`` starts) beside θ*'s, per seed, then
per set the mean, how many plans score above 0.9 and the fits' mean
log-likelihood.

    python benchmarks/info_pilot.py [--problems 4x3,paint] [--trials 60] [--extra 30]
        [--seeds 10] [--start random|lean|history|true] [--lean 0.5] [--history 1]
        [--fit-restarts 10] [--fit-iter 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

import scarce
from scarce.envs.registry import model_of
from scarce.experience import Experience
from scarce.fitting import FittedModel, fit_models
from scarce.planning import climb


def plan_value(
    model: scarce.TabularPOMDP,
    policy: scarce.FiniteStateController,
    trials: Experience,
    theta_star: np.ndarray,
    config: scarce.LearnConfig,
    seed: int,
    start: str = "random",
    lean: float = 0.5,
    history: int = 1,
) -> tuple[float, float]:
    """The true exact value of the plan in a fit to ``trials``, as the loop plans, and the
    fit's log-likelihood; EM from ``start`` (``random``, ``lean``, ``history`` or ``true``)."""
    truth = None
    if start == "true":  # the true model as EM's one start (rewards by state and action)
        steps = np.arange(trials.rewards.shape[1])[None, :] < trials.lengths[:, None]
        truth = FittedModel(model, float(np.var(trials.rewards[steps])), 0.0)
    fit = fit_models(
        trials,
        model.n_observations,
        model.n_actions,
        n_states=int(config.model_states or 12),
        iterations=int(config.model_plan_iter or 50),
        rng=np.random.default_rng([seed, 5]),
        start=truth,
        restarts=int(config.model_plan_restarts or 10),
        lean=lean if start == "lean" else 0.0,
        history=history if start == "history" else 0,
    )[0]
    starts = [0.3 * policy.random_params(np.random.default_rng([seed, j])) for j in range(3)]
    horizon = None if fit.model.discount < 1.0 else int(trials.lengths.max())
    best, _ = climb(fit.model, policy, [theta_star, *starts], horizon, 3.0, 100)
    return float(scarce.exact_value(model, policy.probabilities(best))), fit.log_likelihood


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="4x3,paint")
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--extra", type=int, default=30)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--optimum-restarts", type=int, default=30, help="the score's ceiling")
    parser.add_argument("--start", choices=("random", "lean", "history", "true"), default="random")
    parser.add_argument("--lean", type=float, default=0.5, help="with --start lean")
    parser.add_argument("--history", type=int, default=1, help="with --start history")
    parser.add_argument(
        "--fit-restarts", type=int, default=None, help="the plans' EM starts (the loop's: 10)"
    )
    parser.add_argument(
        "--fit-iter", type=int, default=None, help="EM steps from each start (the loop's: 50)"
    )
    args = parser.parse_args(argv)
    config = scarce.LearnConfig()  # the loop's: the runs are the same whatever the pilot fits
    fit = {"model_plan_restarts": args.fit_restarts, "model_plan_iter": args.fit_iter}
    plan_config = scarce.LearnConfig(**{k: v for k, v in fit.items() if v is not None})
    sets = ("loop", "diverse .3", "diverse 1", f"loop + {args.extra}")
    with threadpool_limits(1):
        for name in args.problems.split(","):
            env = scarce.make(name)
            model = model_of(env)
            assert model is not None, f"{name} has no model to score the plans in"
            policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
            uniform = scarce.exact_value(model, policy.probabilities(policy.uniform_params()))
            top = scarce.exact_optimum(model, policy, restarts=args.optimum_restarts, seed=0).value

            def score(value: float, uniform: float = uniform, top: float = top) -> float:
                return (value - uniform) / (top - uniform)

            got: dict[str, list[float]] = {s: [] for s in ("θ*", *sets)}
            likelihood: dict[str, list[float]] = {s: [] for s in sets}
            c0 = time.process_time()
            for k in range(args.seeds):
                run_rng = np.random.default_rng(np.random.SeedSequence(k, spawn_key=(11,)))
                result = scarce.learn(env, policy, args.trials, config, seed=run_rng)
                rng = np.random.default_rng([k, 77])  # the pilot's own trials
                loop = [scarce.sample(model, policy, r.theta, rng) for r in result.records]
                near = [
                    scarce.sample(model, policy, 0.3 * policy.random_params(rng), rng)
                    for _ in range(args.trials)
                ]
                far = [
                    scarce.sample(model, policy, policy.random_params(rng), rng)
                    for _ in range(args.trials)
                ]
                data = (loop, near, far, loop + far[: args.extra])
                star = float(scarce.exact_value(model, policy.probabilities(result.theta)))
                got["θ*"].append(score(star))
                for label, trials in zip(sets, data, strict=True):
                    value, ll = plan_value(
                        model,
                        policy,
                        Experience.from_episodes(trials),
                        result.theta,
                        plan_config,
                        k,
                        args.start,
                        args.lean,
                        args.history,
                    )
                    got[label].append(score(value))
                    likelihood[label].append(ll)
                print(
                    f"{name} seed {k}: " + ", ".join(f"{s} {v[-1]:.2f}" for s, v in got.items()),
                    flush=True,
                )
            for label, values in got.items():
                v = np.array(values)
                print(
                    f"{name} {label}: mean {v.mean():.2f} ± {v.std(ddof=1) / np.sqrt(len(v)):.2f}"
                    f" ({int(np.sum(v > 0.9))} of {len(v)} above 0.9)"
                    + (
                        f", log-likelihood {np.mean(likelihood[label]):.0f}"
                        if label in likelihood
                        else ""
                    )
                    if len(v) > 1
                    else f"{name} {label}: {v[0]:.2f}"
                )
            print(f"{name}: {time.process_time() - c0:.0f} s CPU", flush=True)


if __name__ == "__main__":
    main()
