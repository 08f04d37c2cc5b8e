r"""The sample-efficiency race (issue 8): trials needed to reach 90 % of the optimum.

Every (problem, configuration) pair is a :class:`~scarce.experiments.sweep.Series`
run by :func:`~scarce.experiments.sweep.run_sweep` (parallel, resumable, the
same numbers on every backend). Each run records the exact value of θ* after
every trial. Values are put on a common scale by

.. math:: \text{score} = \frac{V(\theta^*) - V_\text{uniform}}{V_\text{opt} - V_\text{uniform}},

0 for the uniformly random controller and 1 for :func:`scarce.exact_optimum`
of the same controller class. (A plain fraction :math:`V / V_\text{opt}` is
meaningless when values are negative, as on tiger; where
:math:`V_\text{uniform} = 0` the two agree.) The race reports, per problem and
configuration, the first trial count at which the *mean* score reaches 0.9
and the worst score any seed falls to after it first reached 0.9.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from scarce._types import FloatArray
from scarce.envs.registry import BENCHMARKS, make, model_of
from scarce.exact import exact_value, trial_horizon
from scarce.experiments.sweep import Row, Series
from scarce.planning import exact_optimum
from scarce.policies.fsc import ReactivePolicy, parse_policy

__all__ = [
    "CONFIGS",
    "DEFAULTS_ROW",
    "PAIRED_SUFFIX",
    "Config",
    "PPOThird",
    "Problem",
    "RaceLine",
    "Scale",
    "analyse",
    "default_problems",
    "format_table",
    "labelled_ppo",
    "merge_ppo_curves",
    "paired_table",
    "ppo_comparison",
    "ppo_third",
    "ppo_third_table",
    "race_series",
    "read_race",
    "scales",
]


@dataclass(frozen=True)
class Problem:
    """A race problem: its label, what :func:`scarce.make` opens, and the controller class."""

    label: str
    env: str
    policy: str = "fsc:2"


@dataclass(frozen=True)
class Config:
    """A learning configuration: ``learn`` arguments beyond the problem and seed."""

    name: str
    algorithm: str = "proxy"
    p_star: float = 0.5
    lr: float = 0.1
    restarts: int = 2
    options: tuple[tuple[str, Any], ...] = ()
    estimator: str = "wis"


_GATED = (("explore", "coordinate"), ("gate", 1.0))


def _dr(name: str, *options: tuple[str, Any], lr: float = 0.15) -> Config:
    """``proxy-gradient`` with ``pdwis-dr`` (every trial θ*'s, Adam step ``lr``) and ``options``."""
    return Config(
        name, algorithm="proxy-gradient", p_star=1.0, lr=lr, estimator="pdwis-dr", options=options
    )


def _init(name: str, *options: tuple[str, Any], lr: float = 0.15) -> Config:
    """:func:`_dr` with the fitted model's control (3 random starts) and the first θ* at 0.3
    times a random policy's logits — the ``proxy-gradient-dr-init`` rows — and ``options``."""
    model = (("control", "model"), ("model_restarts", 3), ("init_scale", 0.3))
    return _dr(name, *model, *options, lr=lr)


#: The options of the returns judge's row (`-sr-ret`), the defaults before the planned
#: challenger, on top of :func:`_init`.
_RETURNS_JUDGE: tuple[tuple[str, Any], ...] = (
    ("model_states", 12),
    ("model_test", 3.0),
    ("beta2", 0.9),
    ("model_fallback", 1.5),
    ("stall_restarts", 2),
    ("stall_judge", "returns"),
)


#: The configurations raced by ``benchmarks/race.py`` (``paper`` is the paper's).
#: The row whose configuration is :func:`scarce.learn`'s defaults (``tests/test_race.py``).
DEFAULTS_ROW = "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2"

CONFIGS: tuple[Config, ...] = (
    Config("paper", options=(("explore", "uniform"), ("lcb", 0.0))),
    Config("reinforce", algorithm="reinforce", p_star=1.0, lr=0.1),
    Config("local", options=(("explore", "local"), ("explore_scale", 1.0))),
    Config("mixture", options=(("explore", "mixture"), ("explore_scale", 1.0))),
    Config("schedule", options=(("explore", "schedule"),)),
    Config("paper+lcb", options=(("explore", "uniform"), ("lcb", 1.0))),
    Config("rows", options=(("explore", "rows"), ("lcb", 0.0))),
    Config("coordinate", options=(("explore", "coordinate"), ("lcb", 0.0))),
    Config("coordinate+lcb", options=(("explore", "coordinate"), ("lcb", 1.0))),
    Config("coordinate+pdwis", estimator="pdwis", options=(("explore", "coordinate"),)),
    Config(
        "coordinate+pdwis+lcb",
        estimator="pdwis",
        options=(("explore", "coordinate"), ("lcb", 1.0)),
    ),
    # learn's default before issue 15 (coordinate search, WIS, no repeats of θ*)
    Config("coordinate-wis", p_star=0.0, options=(("explore", "coordinate"),)),
    # the evidence gate (z = 1) with WIS, with PDWIS, and with the estimator chosen by the noise
    Config("gate-wis", p_star=0.0, options=(("explore", "coordinate"), ("gate", 1.0))),
    Config(
        "gate-pdwis",
        p_star=0.0,
        estimator="pdwis",
        options=(("explore", "coordinate"), ("gate", 1.0)),
    ),
    Config(
        "gate-auto",
        p_star=0.0,
        estimator="auto",
        options=(("explore", "coordinate"), ("gate", 1.0)),
    ),
    Config(
        "gate-floor",
        p_star=0.0,
        estimator="pdwis-floor",
        options=(("explore", "coordinate"), ("gate", 1.0)),
    ),
    # gate-floor with coordinate search's most promising neighbour first (measured, not adopted)
    Config(
        "gate-floor-ucb",
        p_star=0.0,
        estimator="pdwis-floor",
        options=(("explore", "coordinate"), ("gate", 1.0), ("explore_bonus", 1.0)),
    ),
    # every trial from a stochastic θ*, one Adam step (lr 0.1) on the full-history estimate
    Config(
        "proxy-gradient", algorithm="proxy-gradient", p_star=1.0, lr=0.1, estimator="pdwis-floor"
    ),
    # the same with the doubly-robust per-decision estimator's gradient, step 0.15
    _dr("proxy-gradient-dr"),
    # and with the control variate's action values from a POMDP fitted to the trials by EM,
    # each fit warm-started from the last
    _dr("proxy-gradient-dr-model", ("control", "model"), ("model_restarts", 0)),
    # and fitted afresh from three random starts whenever the trials grow by half
    _dr("proxy-gradient-dr-restarts", ("control", "model"), ("model_restarts", 3)),
    # and the per-decision ratios over each step's last 10 decisions only
    _dr(
        "proxy-gradient-dr-window",
        ("control", "model"),
        ("model_restarts", 3),
        ("window", 10),
    ),
    # and each Adam step up half the estimate's gradient, half the fitted model's exact one
    _dr(
        "proxy-gradient-dr-blend",
        ("control", "model"),
        ("model_restarts", 3),
        ("model_gradient", 0.5),
    ),
    # and the first θ* at 0.3 times a random policy's logits, nearer the uniform controller
    _init("proxy-gradient-dr-init"),
    # the softer start with a shorter memory of Adam's second moment (beta2 0.9)
    _init("proxy-gradient-dr-init-b2", ("beta2", 0.9)),
    # and a little longer (beta2 0.95)
    _init("proxy-gradient-dr-init-b2.95", ("beta2", 0.95)),
    # the softer start with a larger fitted model, 12 hidden states (cheese and 4x3 have 11)
    _init("proxy-gradient-dr-init-s12", ("model_states", 12)),
    # the 12-state model with Adam's shorter second-moment memory (beta2 0.9)
    _init("proxy-gradient-dr-init-s12-b2", ("model_states", 12), ("beta2", 0.9)),
    # the 12-state model's gradient as each step's proposal, taken where the trials confirm it
    # by 3 standard errors, with beta2 0.9 (the defaults before the fallback)
    _init(
        "proxy-gradient-dr-init-s12-test-b2",
        ("model_states", 12),
        ("model_test", 3.0),
        ("beta2", 0.9),
    ),
    # and the test's noise estimate from 16 sign draws rather than 8
    _init(
        "proxy-gradient-dr-init-s12-test-b2-d16",
        ("model_states", 12),
        ("model_test", 3.0),
        ("beta2", 0.9),
        ("noise_draws", 16),
    ),
    # the test's model step taken also where the test lacks power (the estimate's gradient
    # short next to its noise, its slope along the step not negative): the defaults before
    # the stall restarts
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb",
        ("model_states", 12),
        ("model_test", 3.0),
        ("beta2", 0.9),
        ("model_fallback", 1.5),
    ),
    # and up to two challengers from fresh starts where the trials have stalled (the last
    # five returns alike and short of the best before them), each θ* only if the estimate
    # prefers it to θ*'s (a row's unsaid stall_judge means that, sweep.AS_MEASURED): the
    # defaults before the returns judge
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr",
        ("model_states", 12),
        ("model_test", 3.0),
        ("beta2", 0.9),
        ("model_fallback", 1.5),
        ("stall_restarts", 2),
    ),
    # the challenger held against the mean of the stalled returns instead (the defaults
    # before the planned challenger)
    _init("proxy-gradient-dr-init-s12-test-b2-fb-sr-ret", *_RETURNS_JUDGE),
    # and a challenger planned in the fitted model after 25, 40 and 60 trials, tried turn
    # about with θ* and adopted only where its returns beat θ*'s by two standard errors (the
    # defaults before the wider fit)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60)),
    ),
    # and the plans made in the likelier of the proxy's fit and a fresh one from ten random
    # starts of 50 EM steps (the defaults before the later plans)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60)),
        ("model_plan_restarts", 10),
    ),
    # the defaults before: and two more plans, after 70 and 80 trials (on the tuning seeds 4x3 0.77
    # against 0.70, late chances to leave a hill of the true value; tiger's 100 trials take
    # 7-8 s of CPU since EM's faster E step, 10-14 s before it)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60, 70, 80)),
        ("model_plan_restarts", 10),
    ),
    # and EM's random starts, the control's fits and the plans', each state's observation rows
    # leaning 0.95 of the way to one observation (fit_models(lean=)): on the tuning seeds 4x3
    # 0.85 against 0.77 (the rows -ml.5 to -ml.95 of benchmarks/tuning.py); on the report
    # seeds the four problems' mean 0.859 against 0.874 (loadunload -0.046, paint -0.027):
    # not the defaults
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ml.95",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60, 70, 80)),
        ("model_plan_restarts", 10),
        ("model_lean", 0.95),
    ),
    # the defaults: and the plan's ten fresh fits started from the trials' histories clustered
    # by their last two steps (fit_models(history=2)) instead of random tables: on the tuning
    # seeds +0.021 ± 0.009 over 4x3, paint, cheese and loadunload (4x3 0.86 against 0.77, the
    # tuning row -ph2), -0.001 ± 0.004 over the other four; on the report seeds 0.939 against
    # 0.927 over the eight (4x3 +0.085 ± 0.038, docs/figures/race-hist/)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60, 70, 80)),
        ("model_plan_restarts", 10),
        ("model_plan_history", 2),
    ),
    # and a sixth plan, after 15 trials (the tuning row -ph2-p15): on the tuning seeds the score
    # after 25 trials 4x3 0.55 against 0.26, cheese 0.95 against 0.43, loadunload 0.89 against
    # 0.39 — the early trials where recurrent PPO at 1e-3 is within three times the defaults'
    # episodes — and the final score -0.010 ± 0.009 over the four (paint 0.78 against 0.82);
    # on the fresh tuning seeds 16-31 -0.002 ± 0.010 (paint 0.81 against 0.76)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2-p15",
        *_RETURNS_JUDGE,
        ("model_plans", (15, 25, 40, 60, 70, 80)),
        ("model_plan_restarts", 10),
        ("model_plan_history", 2),
    ),
    # and each of the plan's ten fresh fits 300 EM steps long instead of 50 (on 32 tuning
    # seeds +0.018 ± 0.010 over 4x3, paint, cheese and loadunload; paint 0.84 against 0.78;
    # on the report seeds 4x3 -0.017 ± 0.025, paint +0.013 ± 0.022, at 3x tiger's CPU: not
    # the defaults)
    _init(
        "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-it300",
        *_RETURNS_JUDGE,
        ("model_plans", (25, 40, 60, 70, 80)),
        ("model_plan_restarts", 10),
        ("model_plan_iter", 300),
    ),
    # the softer start with the noise-weighted step (c = 3) at lr 0.3
    _init("proxy-gradient-dr-init-snr", ("snr", 3.0), lr=0.3),
    # and each logit's step scaled by its gradient's share of signal (c = 3), at lr 0.3
    _dr(
        "proxy-gradient-dr-snr",
        ("control", "model"),
        ("model_restarts", 3),
        ("snr", 3.0),
        lr=0.3,
    ),
)


def default_problems() -> tuple[Problem, ...]:
    """load-unload (the paper's) and seven standard benchmarks shipped with scarce."""
    names = ("load-unload", "tiger", "shuttle", "cheese", "4x3", "loadunload", "network", "paint")
    return tuple(Problem(name, name) for name in names)


#: What a paired row's configuration name ends with (common random numbers).
PAIRED_SUFFIX = "+crn"


def race_series(
    problems: Iterable[Problem],
    configs: Iterable[Config],
    trials: int,
    pomdp_trials: int | None = None,
    paired: bool = False,
) -> list[Series]:
    """One sweep series per (problem, configuration); ``series`` is ``label/config``.

    ``pomdp_trials`` (if given) is the number of trials on the shipped ``.POMDP``
    benchmarks, ``trials`` on the others (the paper's load-unload). ``paired``: every
    configuration's run *r* on a problem meets the same noise at every trial
    (:attr:`Series.paired <scarce.experiments.sweep.Series.paired>`), and its name ends
    with :data:`PAIRED_SUFFIX` (``label/config+crn``), apart from the unpaired rows,
    each on its own streams.
    """
    suffix = PAIRED_SUFFIX if paired else ""

    def n_trials(p: Problem) -> int:
        return pomdp_trials if pomdp_trials is not None and p.env in BENCHMARKS else trials

    return [
        Series(
            p.env,
            f"{p.label}/{c.name}{suffix}",
            policy=p.policy,
            algorithm=c.algorithm,
            estimator=c.estimator,
            p_star=c.p_star,
            samples=n_trials(p),
            lr=c.lr,
            restarts=c.restarts,
            options=c.options,
            paired=paired,
        )
        for p in problems
        for c in configs
    ]


class Scale(NamedTuple):
    """Exact values that fix a problem's scales: uniform controller, optimum, best memoryless.

    ``memoryless`` is the best reactive policy's value (NaN if not computed): the
    second yardstick measures the fraction of the gap from it to ``optimum`` that
    θ* closes — what learning to use memory, the paper's point, is worth.
    """

    uniform: float
    optimum: float
    memoryless: float = float("nan")


def scales(
    problems: Iterable[Problem], cache: Path | None = None, restarts: int = 30
) -> dict[str, Scale]:
    """:class:`Scale` of every problem (``exact_optimum`` with ``restarts`` starts, seed 0).

    Values are over the trials' horizon (the model's), the basis of the values
    the race records. With ``cache``, results are read from and written to
    that JSON file.
    """
    known: dict[str, Any] = {}
    if cache is not None and cache.exists():
        known = json.loads(cache.read_text())
    out: dict[str, Scale] = {}
    for p in problems:
        key = f"{p.label}|{p.policy}|{restarts}|trial-horizon|memoryless"
        if key not in known:
            model = model_of(make(p.env))
            if model is None:
                raise ValueError(f"{p.env!r} has no model: the race needs exact values")
            policy = parse_policy(p.policy, model.n_observations, model.n_actions)
            h = trial_horizon(model)
            uniform = exact_value(model, policy.probabilities(policy.uniform_params()), h)
            opt = exact_optimum(model, policy, horizon=h, restarts=restarts, seed=0)
            reactive = ReactivePolicy(model.n_observations, model.n_actions)
            memoryless = exact_optimum(model, reactive, horizon=h, restarts=restarts, seed=0)
            known[key] = [uniform, opt.value, memoryless.value]
        out[p.label] = Scale(*known[key])
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps(known, indent=2) + "\n")
    return out


class RaceLine(NamedTuple):
    """One line of the race table.

    ``reach``: first trial count at which the mean score is ≥ ``threshold``
    (None: not reached); ``worst_after``: the lowest score any seed has after
    first reaching the threshold (None: no seed reached it); ``collapses``:
    seeds that fell below ``collapse`` after reaching it; ``final``: mean
    score after the last trial; ``mean_curve``: mean score per trial;
    ``gap_final``: mean fraction of the memoryless → optimum gap closed after
    the last trial (None without a memoryless value or gap); ``final_se``: the
    standard error of ``final`` over the seeds (NaN in lines stored before it was kept).
    """

    problem: str
    config: str
    seeds: int
    reach: int | None
    worst_after: float | None
    collapses: int
    final: float
    mean_curve: np.ndarray
    gap_final: float | None = None
    final_se: float = float("nan")


def _se(x: np.ndarray) -> float:
    """Standard error of the mean of ``x``, shape ``(n,)`` (NaN for fewer than two)."""
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def paired_table(rows: Iterable[Row], scale: Mapping[str, Scale], base: str) -> str:
    r"""Markdown table of each configuration's final score against ``base``'s on the same
    runs: per problem, its mean score ± standard error, the mean of the per-run difference
    ± its standard error, and how many runs differ at all — for ``paired`` rows (common
    random numbers), whose run *r* met the same noise in every configuration. A
    configuration without ``base``'s runs on a problem is left out there."""
    final: dict[tuple[str, str], dict[int, tuple[int, float]]] = {}
    for r in rows:
        label, config = r.series.split("/", 1)
        runs = final.setdefault((label, config), {})
        if r.run not in runs or r.n > runs[r.run][0]:
            runs[r.run] = (r.n, r.value)
    out = [
        f"| problem | configuration | final score ± se | against {base} | runs that differ |",
        "|---|---|---:|---:|---:|",
    ]
    for label, config in final:
        if config == base or (label, base) not in final:
            continue
        mine, theirs = final[(label, config)], final[(label, base)]
        both = sorted(set(mine) & set(theirs))
        if not both:
            continue
        s = scale[label]
        span = s.optimum - s.uniform
        a = (np.array([mine[k][1] for k in both]) - s.uniform) / span
        b = (np.array([theirs[k][1] for k in both]) - s.uniform) / span
        diff = a - b
        se, own = _se(diff), _se(a)
        differ = int(np.sum(np.abs(diff) > 1e-9))
        out.append(
            f"| {label} | {config} | {a.mean():.3f} ± {own:.3f} | {diff.mean():+.3f} ± {se:.3f} "
            f"| {differ} of {len(both)} |"
        )
    return "\n".join(out)


def analyse(
    rows: Iterable[Row],
    scale: Mapping[str, Scale],
    *,
    threshold: float = 0.9,
    collapse: float = 0.5,
) -> list[RaceLine]:
    """Score curves per (problem, configuration) and the race's figures."""
    curves: dict[tuple[str, str], dict[int, dict[int, float]]] = {}
    for r in rows:
        label, config = r.series.split("/", 1)
        curves.setdefault((label, config), {}).setdefault(r.run, {})[r.n] = r.value
    out = []
    for (label, config), runs in curves.items():
        s = scale[label]
        span = s.optimum - s.uniform
        if not span > 0:
            raise ValueError(f"{label}: optimum {s.optimum} is not above uniform {s.uniform}")
        ns = sorted(next(iter(runs.values())))
        values = np.array([[runs[k][n] for n in ns] for k in sorted(runs)])
        score = (values - s.uniform) / span
        mean = score.mean(axis=0)
        hit = np.flatnonzero(mean >= threshold)
        worst: float | None = None
        collapses = 0
        for seed_curve in score:
            first = np.flatnonzero(seed_curve >= threshold)
            if first.size:
                low = float(seed_curve[first[0] :].min())
                worst = low if worst is None else min(worst, low)
                collapses += int(low < collapse)
        gap = s.optimum - s.memoryless
        gap_final = float(np.mean((values[:, -1] - s.memoryless) / gap)) if gap > 0 else None
        final_se = _se(score[:, -1])
        out.append(
            RaceLine(
                label,
                config,
                score.shape[0],
                int(ns[hit[0]]) if hit.size else None,
                worst,
                collapses,
                float(mean[-1]),
                mean,
                gap_final,
                final_se,
            )
        )
    return out


def format_table(lines: Iterable[RaceLine], scale: Mapping[str, Scale]) -> str:
    """A Markdown table: problem, scales, configuration, trials to 90 %, worst after, final
    score (± its standard error over the seeds, where the line has one), and the fraction
    of the memoryless → optimum gap closed at the end."""
    head = (
        "| problem | V uniform → optimum (memoryless) | configuration | seeds | trials to 90 % "
        "| worst after 90 % | collapses (< 50 %) | final score | memory gap closed |\n"
        "|---|---|---|---:|---:|---:|---:|---:|---:|"
    )
    body = []
    for ln in lines:
        s = scale[ln.problem]
        reach = "not reached" if ln.reach is None else str(ln.reach)
        worst = "—" if ln.worst_after is None else f"{ln.worst_after:.2f}"
        memoryless = "" if np.isnan(s.memoryless) else f" ({s.memoryless:.4g})"
        gap = "—" if ln.gap_final is None else f"{ln.gap_final:.2f}"
        se = "" if np.isnan(ln.final_se) else f" ± {ln.final_se:.2f}"
        body.append(
            f"| {ln.problem} | {s.uniform:.3g} → {s.optimum:.4g}{memoryless} | {ln.config} "
            f"| {ln.seeds} | {reach} | {worst} | {ln.collapses} | {ln.final:.2f}{se} | {gap} |"
        )
    return "\n".join([head, *body])


def ppo_comparison(
    lines: Iterable[RaceLine],
    scale: Mapping[str, Scale],
    ppo: Mapping[str, list[list[tuple[int, float]]]],
) -> str:
    """A Markdown table: each line's final mean value, and the training episodes recurrent
    PPO needed (mean over its seeds, per checkpoint) to reach it — "not within N" otherwise.

    ``ppo[problem]`` holds one curve per seed: ``(episodes, value)`` checkpoints.
    """
    head = (
        "| problem | configuration | trials | final mean value | PPO mean value at the end "
        "| PPO episodes to that value |\n|---|---|---:|---:|---:|---:|"
    )
    body = []
    for ln in lines:
        curves = ppo.get(ln.problem)
        if not curves:
            continue
        s = scale[ln.problem]
        final = s.uniform + ln.final * (s.optimum - s.uniform)
        _, mean = _mean_curve(curves)
        last, hit = _first_reach(curves, final)
        reach = f"not within {last}" if hit is None else str(hit)
        body.append(
            f"| {ln.problem} | {ln.config} | {ln.mean_curve.size} | {final:.4g} "
            f"| {mean[-1]:.4g} | {reach} |"
        )
    return "\n".join([head, *body])


#: A PPO race's curves per problem: one list of ``(episodes, value)`` checkpoints per seed.
PPOCurves = Mapping[str, Sequence[Sequence[tuple[int, float]]]]


class PPOThird(NamedTuple):
    r"""Issue 15's third-of-PPO check of one problem (:func:`ppo_third`).

    ``trials``: the learner's trial counts *n* checked; ``values``: its mean value after
    each; ``reached[r][k]``: the interval ``(lo, hi]`` of training episodes within which
    PPO race *r*'s mean curve over its seeds first reaches ``values[k]`` (``lo`` the
    checkpoint before, 0 before the first; ``hi`` None where it never does within its last
    checkpoint ``lo``); ``verdicts[k]`` against the faster race: ``"holds"`` where every
    race's ``lo`` ≥ 3n (PPO needs at least three times the episodes), ``"fails"`` where
    some race's ``hi`` < 3n, else ``"undecided"`` (finer checkpoints would tell).
    """

    problem: str
    trials: tuple[int, ...]
    values: tuple[float, ...]
    reached: tuple[tuple[tuple[int, int | None], ...], ...]
    verdicts: tuple[str, ...]


def _mean_curve(curves: Sequence[Sequence[tuple[int, float]]]) -> tuple[list[int], FloatArray]:
    """The seeds' shared checkpoints and their mean value at each ``(K,)``."""
    episodes = [int(e) for e, _ in curves[0]]
    for c in curves:
        if [int(e) for e, _ in c] != episodes:
            raise ValueError("the PPO seeds' curves must share their checkpoints")
    return episodes, np.mean([[v for _, v in c] for c in curves], axis=0)


def _first_reach(
    curves: Sequence[Sequence[tuple[int, float]]], value: float
) -> tuple[int, int | None]:
    """``(lo, hi]``: where the seeds' mean curve first reaches ``value`` (``hi`` None: never)."""
    episodes, mean = _mean_curve(curves)
    hit = np.flatnonzero(mean >= value)
    if not hit.size:
        return episodes[-1], None
    j = int(hit[0])
    return (episodes[j - 1] if j else 0), episodes[j]


def ppo_third(
    problem: str,
    curve: ArrayLike,
    scale: Scale,
    races: Sequence[PPOCurves],
    trials: Sequence[int] = (33, 50, 100),
) -> PPOThird:
    r"""Does the learner need at most a third of the episodes recurrent PPO needs (issue 15)?

    ``curve``: the learner's mean *score* after each trial ``(T,)`` (a
    :attr:`RaceLine.mean_curve`), turned into values by ``scale``; ``races``: PPO races
    (e.g. one per learning rate), each holding ``problem``'s curves; ``trials``: the trial
    counts checked, each at most T. See :class:`PPOThird` for the verdicts.
    """
    score = np.asarray(curve, dtype=np.float64)
    if score.ndim != 1 or not score.size:
        raise ValueError(
            f"curve must be a non-empty (T,) mean score curve, got shape {score.shape}"
        )
    counts = tuple(int(n) for n in trials)
    if not counts or any(n < 1 or n > score.size for n in counts):
        raise ValueError(f"trials must lie in 1 .. {score.size} (the curve's length), got {counts}")
    if not races or any(not race.get(problem) for race in races):
        raise ValueError(f"every PPO race needs curves of {problem!r}")
    values = tuple(
        float(scale.uniform + score[n - 1] * (scale.optimum - scale.uniform)) for n in counts
    )
    reached = tuple(tuple(_first_reach(race[problem], v) for v in values) for race in races)
    verdicts = []
    for k, n in enumerate(counts):
        spans = [r[k] for r in reached]
        if all(lo >= 3 * n for lo, _ in spans):
            verdicts.append("holds")
        elif any(hi is not None and hi < 3 * n for _, hi in spans):
            verdicts.append("fails")
        else:
            verdicts.append("undecided")
    return PPOThird(problem, counts, values, reached, tuple(verdicts))


def ppo_third_table(checks: Iterable[PPOThird], labels: Sequence[str]) -> str:
    """A Markdown table of :func:`ppo_third`'s checks: the learner's values, the episodes
    each PPO race (``labels``, in order) needed for each ("lo–hi": more than lo, at most hi;
    "> lo" where never within its checkpoints), and the verdicts."""
    rows = list(checks)
    if not rows:
        raise ValueError("no checks to tabulate")
    counts = rows[0].trials
    if any(c.trials != counts for c in rows) or any(len(c.reached) != len(labels) for c in rows):
        raise ValueError("every check must have the same trial counts and one race per label")
    at = " / ".join(str(n) for n in counts)
    head = (
        f"| problem | learner's value after {at} trials | "
        + " | ".join(f"{label}: episodes to each" for label in labels)
        + f" | at most a third of the faster PPO's episodes ({at} trials) |"
    )
    rule = "|---|---:|" + "---:|" * len(labels) + "---|"
    body = []
    for c in rows:
        cells = [
            " / ".join(f"> {lo}" if hi is None else f"{lo}–{hi}" for lo, hi in race)
            for race in c.reached
        ]
        verdict = (
            "holds"
            if all(v == "holds" for v in c.verdicts)
            else ", ".join(f"{n}: {v}" for n, v in zip(c.trials, c.verdicts, strict=True))
        )
        values = " / ".join(f"{v:.4g}".replace("-", "−") for v in c.values)
        body.append(f"| {c.problem} | {values} | " + " | ".join(cells) + f" | {verdict} |")
    return "\n".join([head, rule, *body])


def merge_ppo_curves(
    first: PPOCurves, *more: PPOCurves
) -> dict[str, list[list[tuple[int, float]]]]:
    """The checkpoints of several runs of the *same* PPO seeds and settings merged per seed
    (e.g. a rerun with finer checkpoints): per problem of ``first``, seed by seed, the union of the
    checkpoints in episode order. A checkpoint in two runs must agree (training is the same
    whatever the checkpoints: evaluation leaves its generator alone), else ValueError."""
    out: dict[str, list[list[tuple[int, float]]]] = {}
    for problem in first:
        runs = [first[problem], *(m[problem] for m in more if problem in m)]
        if len({len(r) for r in runs}) != 1:
            raise ValueError(f"{problem}: the runs to merge have different numbers of seeds")
        merged = []
        for seed_curves in zip(*runs, strict=True):
            points: dict[int, float] = {}
            for c in seed_curves:
                for e, v in c:
                    e, v = int(e), float(v)
                    if e in points and not np.isclose(points[e], v, rtol=1e-9, atol=1e-9):
                        raise ValueError(
                            f"{problem}: the runs disagree at {e} episodes ({points[e]} against "
                            f"{v}): not the same seeds and settings"
                        )
                    points[e] = v
            merged.append(sorted(points.items()))
        out[problem] = merged
    return out


def read_race(folder: Path) -> dict[str, Any]:
    """The ``race.json`` of a finished race's folder (as ``benchmarks/race.py`` writes it)."""
    path = Path(folder) / "race.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: give the folder of a finished race")
    doc: dict[str, Any] = json.loads(path.read_text())
    return doc


def labelled_ppo(item: str) -> tuple[str, PPOCurves]:
    """``"LABEL=DIR"`` → the label and the PPO curves stored in ``DIR/race.json``."""
    label, sep, folder = item.rpartition("=")
    if not sep or not label:
        raise ValueError(f"{item!r}: write LABEL=DIR")
    curves = read_race(Path(folder)).get("ppo") or {}
    if not curves:
        raise ValueError(f"{folder}/race.json holds no PPO curves")
    return label, curves
