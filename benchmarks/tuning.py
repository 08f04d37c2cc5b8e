"""The tuning runs behind learn's defaults (issue 15, part 4), on the *tuning* seed set.

Each run is ``scarce.learn`` with an FSC-2 on one problem, seeded with
``SeedSequence(k, spawn_key=(7,))`` for k in ``--seeds`` — streams disjoint from
the race's report set (``benchmarks/race.py --base-seed 1``). Scores are 0 for
the uniform controller and 1 for the FSC-2 optimum (the race's scales file).
Prints, per problem and configuration, the mean score after 25, 50 and the
last trial, how many seeds collapsed (fell below 0.5 after passing 0.9) and
the seconds per run.

    python benchmarks/tuning.py [--trials 100] [--seeds 8] [--jobs 2]
        [--problems load-unload,tiger] [--configs auto-gate1,wis] [--paired]

Every row of seed k starts from the same learner stream; with ``--paired`` each
trial's noise comes from its own stream too (``LearnConfig.trial_seed``,
:func:`paired_trial_seed`), so rows meet the same noise at every trial (common
random numbers) and a change that draws one more random number no longer shifts
every later trial. The closing table gives each row's mean over the problems and
its paired difference from the first row named, ± the standard error over seeds.

The rule for learn's defaults: the configuration with the best mean final
score over the eight problems in this table after 100 trials (``--seeds 16``).
It chose ``proxy-gradient-dr-lr.15`` (``algorithm="proxy-gradient"``,
``estimator="pdwis-dr"``, ``lr=0.15``; before it ``floor-gate1``, the coordinate
learner with the gate and ``pdwis-floor``), then the same with
``control="model"`` (``benchmarks/control_screen.py``: 0.807 against 0.770 on
k = 0–15), then with the model fitted afresh from 3 random starts as the trials
grow (``proxy-gradient-dr-restarts``: 0.812 against 0.807), then with the first
θ* at 0.3 times a random controller (``proxy-gradient-dr-restarts-init.3``:
0.827 against 0.812), then a fitted model of 12 hidden states
(``proxy-gradient-dr-init.3-states12``: 0.849), then the model's tested step with
β₂ 0.9 (``…-states12-test3-b2.9``: 0.875), then that step also where the test
lacks power (``…-states12-test3-b2.9-fb1.5``: 0.890), then up to two challengers
from fresh starts where the trials have stalled (``…-fb1.5-sr2-go``: 0.912). A row without an
``algorithm`` is the coordinate learner (``algorithm="proxy"``), whatever the defaults.
"""

from __future__ import annotations

import argparse
import json
import time
import zlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed

import scarce
from scarce.experiments.race import default_problems
from scarce.experiments.sweep import AS_MEASURED

#: The plans after 25, 40, 60, 70 and 80 trials (the ``p70-80`` rows and their variants).
_LATE: dict[str, Any] = {"stall_plan_at": (25, 40, 60, 70, 80)}

#: The defaults' options on top of :func:`_model_row` since the fallback (issue 15).
_FB: dict[str, Any] = {
    "init_scale": 0.3,
    "model_states": 12,
    "model_test": 3.0,
    "beta2": 0.9,
    "model_fallback": 1.5,
}


def _model_row(**extra: Any) -> dict[str, Any]:
    """``proxy-gradient`` with ``pdwis-dr``, lr 0.15 and the fitted model's control from 3
    random starts (the defaults' row), with ``extra`` on top."""
    row: dict[str, Any] = {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "lr": 0.15,
        "control": "model",
        "model_restarts": 3,
    }
    return {**row, **extra}


#: Configurations compared (LearnConfig fields); ``coord-wis`` is the default before the gate.
CONFIGS: dict[str, dict[str, Any]] = {
    "coord-wis": {"estimator": "wis", "gate": 0.0},
    "coord-pdwis": {"estimator": "pdwis", "gate": 0.0},
    "coord-pdwis-rep.3": {"estimator": "pdwis", "gate": 0.0, "p_star": 0.3},
    "local-pdwis": {"estimator": "pdwis", "gate": 0.0, "explore": "local"},
    "wis-gate1": {"estimator": "wis", "gate": 1.0},
    "pdwis-gate1": {"estimator": "pdwis", "gate": 1.0},
    "pdwis-gate1.5": {"estimator": "pdwis", "gate": 1.5},
    "pdwis-gate2": {"estimator": "pdwis", "gate": 2.0},
    "auto-gate1": {"estimator": "auto", "gate": 1.0},
    "auto-gate1-lcb.5": {"estimator": "auto", "gate": 1.0, "lcb": 0.5},
    "auto-gate1-lcb1": {"estimator": "auto", "gate": 1.0, "lcb": 1.0},
    "auto-gate1-lcb2": {"estimator": "auto", "gate": 1.0, "lcb": 2.0},
    "floor-gate1": {"estimator": "pdwis-floor", "gate": 1.0},
    "autofloor-gate1": {"estimator": "auto", "gate": 1.0, "noisy": "pdwis-floor"},
    "floor-gate1-pnoise": {"estimator": "pdwis-floor", "gate": 1.0, "noise": "policy"},
    "floor-gate2-pnoise": {"estimator": "pdwis-floor", "gate": 2.0, "noise": "policy"},
    "floor-gate1-ucb1": {"estimator": "pdwis-floor", "gate": 1.0, "explore_bonus": 1.0},
    "floor-gate1-ucb.3": {"estimator": "pdwis-floor", "gate": 1.0, "explore_bonus": 0.3},
    "floor-gate1-ucb3": {"estimator": "pdwis-floor", "gate": 1.0, "explore_bonus": 3.0},
    "floor-gate1-duel.25": {"estimator": "pdwis-floor", "gate": 1.0, "p_challenge": 0.25},
    "floor-gate1-duel.8": {"estimator": "pdwis-floor", "gate": 1.0, "p_challenge": 0.8},
    "floor-gate1-restarts0": {"estimator": "pdwis-floor", "gate": 1.0, "restarts": 0},
    "floor-gate1-restarts5": {"estimator": "pdwis-floor", "gate": 1.0, "restarts": 5},
    "floor-gate1-local": {"estimator": "pdwis-floor", "gate": 1.0, "explore": "local"},
    "floor-gate1-rows": {"estimator": "pdwis-floor", "gate": 1.0, "explore": "rows"},
    "floor-gate0": {"estimator": "pdwis-floor", "gate": 0.0},
    "floor-gate1-soft2": {"estimator": "pdwis-floor", "gate": 1.0, "bound": 2.0},
    "floor-gate1-soft1": {"estimator": "pdwis-floor", "gate": 1.0, "bound": 1.0},
    "floor-gate.5": {"estimator": "pdwis-floor", "gate": 0.5},
    "proxy-gradient": {"algorithm": "proxy-gradient"},
    "proxy-gradient-lr.3": {"algorithm": "proxy-gradient", "lr": 0.3},
    "proxy-gradient-lr.3-box3": {"algorithm": "proxy-gradient", "lr": 0.3, "adam_bound": 3.0},
    "proxy-gradient-lr.3-box10": {"algorithm": "proxy-gradient", "lr": 0.3, "adam_bound": 10.0},
    "proxy-gradient-lr.3-steps5": {"algorithm": "proxy-gradient", "lr": 0.3, "adam_steps": 5},
    "proxy-gradient-lr1-steps5": {"algorithm": "proxy-gradient", "lr": 1.0, "adam_steps": 5},
    "proxy-gradient-wis": {"algorithm": "proxy-gradient", "estimator": "wis"},
    "proxy-gradient-pdwis": {"algorithm": "proxy-gradient", "estimator": "pdwis"},
    "proxy-gradient-lr.05": {"algorithm": "proxy-gradient", "lr": 0.05},
    "proxy-gradient-dr": {"algorithm": "proxy-gradient", "estimator": "pdwis-dr"},
    "proxy-gradient-dr-model": _model_row(model_restarts=0),
    # the model fitted afresh from 3 (1) random starts whenever the trials grow by half
    "proxy-gradient-dr-restarts": _model_row(),
    "proxy-gradient-dr-restarts1": _model_row(model_restarts=1),
    # the first θ* nearer the uniform controller: s · random_params
    **{
        f"proxy-gradient-dr-restarts-init{s}": _model_row(init_scale=float(s))
        for s in (".1", ".3", ".5")
    },
    # the softer start with a larger step, and with the noise-weighted step at lr 0.3
    "proxy-gradient-dr-restarts-init.3-lr.2": _model_row(init_scale=0.3, lr=0.2),
    "proxy-gradient-dr-restarts-init.3-snr3-lr.3": _model_row(init_scale=0.3, lr=0.3, snr=3.0),
    # the defaults' step size again, now that the fitted model is the control
    **{
        f"proxy-gradient-dr-restarts-lr{lr}": _model_row(lr=float(lr)) for lr in (".1", ".2", ".25")
    },
    # the defaults (3 random starts) with the ratios over each step's last w decisions only
    **{f"proxy-gradient-dr-restarts-win{w}": _model_row(window=w) for w in (4, 10, 15, 20)},
    # each Adam step up (1 - a) the estimate's gradient + a the fitted model's exact gradient
    **{
        f"proxy-gradient-dr-blend{a}": _model_row(model_gradient=float(a))
        for a in (".3", ".5", ".7", "1")
    },
    # the model's share chosen each step from the gradient's noise (James-Stein, c = 0.5, 1, 2)
    **{f"proxy-gradient-dr-shrink{c}": _model_row(model_shrink=float(c)) for c in (".5", "1", "2")},
    # each coordinate's step scaled by g^2 / (g^2 + c var): noise-dominated logits move less,
    # at the defaults' step size and at twice it (the signal's logits as fast as before)
    **{f"proxy-gradient-dr-snr{c}": _model_row(snr=float(c)) for c in ("1", "3")},
    **{f"proxy-gradient-dr-snr{c}-lr.3": _model_row(lr=0.3, snr=float(c)) for c in ("1", "3")},
    # and every logit keeping a share f of its step: the noise still moves θ* off a plateau
    **{
        f"proxy-gradient-dr-snr3-lr.3-floor{f}": _model_row(lr=0.3, snr=3.0, snr_floor=float(f))
        for f in (".25", ".5")
    },
    # the fitted model's gradient as a proposal: its Adam step taken where the trials confirm
    # that the estimate rises along it by z standard errors, else the estimate's own step
    **{
        f"proxy-gradient-dr-init.3-test{z}": _model_row(init_scale=0.3, model_test=float(z))
        for z in ("1", "2", "3")
    },
    # Adam's second moment over a shorter memory: later steps not held back by early gradients
    **{
        f"proxy-gradient-dr-init.3-b2{b}": _model_row(init_scale=0.3, beta2=float(b))
        for b in (".99", ".95", ".9", ".8")
    },
    # defensive sampling: each trial runs (1 - eps) pi(theta*) + eps uniform, so every action
    # keeps probability eps / |A| and the per-decision weights of later policies stay bounded
    **{
        f"proxy-gradient-dr-init.3-def{e}": _model_row(init_scale=0.3, defensive=float(e))
        for e in (".1", ".25")
    },
    # the fitted model: more hidden states (cheese and 4x3 have 11), more random starts
    "proxy-gradient-dr-init.3-states12": _model_row(init_scale=0.3, model_states=12),
    "proxy-gradient-dr-init.3-states16": _model_row(init_scale=0.3, model_states=16),
    "proxy-gradient-dr-init.3-states12-b2.9": _model_row(
        init_scale=0.3, model_states=12, beta2=0.9
    ),
    "proxy-gradient-dr-init.3-restarts6": _model_row(init_scale=0.3, model_restarts=6),
    # the model's tested step with the 12-state fit (the 8-state fits misplan cheese)
    **{
        f"proxy-gradient-dr-init.3-states12-test{z}": _model_row(
            init_scale=0.3, model_states=12, model_test=float(z)
        )
        for z in ("3", "4")
    },
    "proxy-gradient-dr-init.3-states12-test3-b2.9": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9
    ),
    # around the defaults (the row above): a stricter test, a smaller step
    "proxy-gradient-dr-init.3-states12-test4-b2.9": _model_row(
        init_scale=0.3, model_states=12, model_test=4.0, beta2=0.9
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-lr.1": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, lr=0.1
    ),
    # a stalled run (its last k returns alike) tries θ* softened toward uniform
    **{
        f"proxy-gradient-dr-init.3-states12-test3-b2.9-soften{k}-{c}": _model_row(
            init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, soften=(k, float(c))
        )
        for k, c in ((5, ".5"), (3, ".3"))
    },
    # the proposal is only as good as the fit; the test only as sharp as its noise estimate
    "proxy-gradient-dr-init.3-states12-test3-b2.9-restarts6": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, model_restarts=6
    ),
    # where the test fails for want of power (the estimate's gradient short next to its noise,
    # |g|² <= c tr Σ, its slope along the model's step not negative), the model's step anyway
    **{
        f"proxy-gradient-dr-init.3-states12-test3-b2.9-fb{c}": _model_row(
            init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, model_fallback=float(c)
        )
        for c in ("1", "1.5")
    },
    # around the defaults with the fallback: two Adam steps per trial, a longer step
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-steps2": _model_row(
        init_scale=0.3,
        model_states=12,
        model_test=3.0,
        beta2=0.9,
        model_fallback=1.5,
        adam_steps=2,
    ),
    # up to two fresh starts where θ*'s trials have stalled (the last five returns alike and
    # short of the best before them), judged by the estimate (scarce.learning.StallRestart)
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2": _model_row(
        **_FB, stall_restarts=2, stall_hold=True
    ),
    # and θ* stepping on while the challenger runs
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go": _model_row(
        **_FB, stall_restarts=2, stall_hold=False
    ),
    # the challenger from a bolder fresh start (paint's exact climb from 3x learn's draw
    # reaches the optimum's basin from 6 of 12 starts, from learn's own 0.3x from 2), judged
    # until later in the run, one more of them
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-s1": _model_row(
        **_FB, stall_restarts=2, stall_scale=1.0
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-u70": _model_row(
        **_FB, stall_restarts=2, stall_until=70
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr3-go": _model_row(
        **_FB, stall_restarts=3
    ),
    # the challenger judged against the mean of the stalled returns, θ*'s own trials, not
    # θ*'s estimate (which the climb has selected upward: on 4x3 seed 18 it reads -0.40 ±
    # 0.38 where θ* is worth -0.8), θ* waiting or stepping on
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-ret": _model_row(
        **_FB, stall_restarts=2, stall_hold=True, stall_judge="returns"
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret": _model_row(
        **_FB, stall_restarts=2, stall_judge="returns"
    ),
    # around the defaults, screened --paired (common random numbers): Adam's step, the stall
    # restarts' reach (until trial 70, four alike returns, 25 trials before the verdict) and
    # a bolder first θ* (and challenger)
    **{
        f"proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret-{tag}": _model_row(
            **{**_FB, "stall_restarts": 2, "stall_judge": "returns", **extra}
        )
        for tag, extra in (
            ("lr.12", {"lr": 0.12}),
            ("lr.18", {"lr": 0.18}),
            ("u70", {"stall_until": 70}),
            ("a4", {"stall_alike": 4}),
            ("t25", {"stall_trials": 25}),
            ("init.5", {"init_scale": 0.5}),
        )
    },
    # a challenger planned in the fitted model (StallRestart.plan_at): the best controller the
    # fit knows, from θ* and three fresh starts, tried turn about with θ* and adopted only
    # where its own returns beat θ*'s by two standard errors (the duel)
    **{
        f"proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret-{tag}": _model_row(
            **{**_FB, "stall_restarts": 2, "stall_judge": "returns", **extra}
        )
        for tag, extra in (
            ("duel", {"stall_plan_at": (10, 20, 30, 45, 60), "stall_plan_bound": 5.0}),
            ("duel-late", {"stall_plan_at": (25, 40, 60), "stall_plan_bound": 5.0}),
            ("duel-20", {"stall_plan_at": (20, 35, 50, 65), "stall_plan_bound": 5.0}),
            ("duel-late-b3", {"stall_plan_at": (25, 40, 60), "stall_plan_bound": 3.0}),
            (
                "duel-late-b3-fit10",
                {
                    "stall_plan_at": (25, 40, 60),
                    "stall_plan_bound": 3.0,
                    "stall_plan_fit_restarts": 10,
                },
            ),
        )
    },
    # around the plans in the wider fit (the defaults): more fresh starts of the plan's
    # climb, a wider fit still, a fourth plan after 80 trials, every plan the fit prefers
    # duelled (diagnose.py --plans: the few plans worth > 0.9 in truth on paint and 4x3
    # fell short of the margin, 0.5 sd of the returns)
    **{
        f"proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret-duel-late-b3-fit10-{tag}": (
            _model_row(
                **{
                    **_FB,
                    "stall_restarts": 2,
                    "stall_judge": "returns",
                    "stall_plan_at": (25, 40, 60),
                    "stall_plan_bound": 3.0,
                    "stall_plan_fit_restarts": 10,
                    **extra,
                }
            )
        )
        for tag, extra in (
            ("ps8", {"stall_plan_starts": 8}),
            ("fit20", {"stall_plan_fit_restarts": 20}),
            ("p80", {"stall_plan_at": (25, 40, 60, 80)}),
            ("m0", {"stall_plan_margin": 0.0}),
            ("p70-80", _LATE),
            ("p50-80", {"stall_plan_at": (25, 40, 50, 60, 70, 80)}),
            ("pm3", {"stall_plan_models": 3}),
            ("p70-80-pm3", {**_LATE, "stall_plan_models": 3}),
            ("p70-80-away", {**_LATE, "stall_plan_from_star": False}),
            (
                "p70-80-pm3-most",
                {
                    **_LATE,
                    "stall_plan_models": 3,
                    "stall_plan_pick": "most",
                },
            ),
            # the plan's fresh starts at full scale (on the true 4x3 model 38 % of such climbs
            # end above 0.9 against 8 % from 0.3 times a random controller), longer EM for the
            # plan's fits, fits of fewer states (paint has 4)
            ("p70-80-ps1", {**_LATE, "stall_plan_scale": 1.0}),
            ("p70-80-it300", {**_LATE, "stall_plan_fit_iter": 300}),
            (
                "p70-80-fs4-it300",
                {
                    **_LATE,
                    "stall_plan_fit_states": 4,
                    "stall_plan_fit_iter": 300,
                },
            ),
            # the duel's power: on paint a plan worth 1.5 (sd of its returns 1.6) against θ*'s
            # 0.35 clears two standard errors within 15 trials about a time in four
            ("p70-80-z1", {**_LATE, "stall_plan_z": 1.0}),
            ("p70-80-dt30", {**_LATE, "stall_plan_trials": 30}),
            (
                "p70-80-dt30-z1.5",
                {
                    **_LATE,
                    "stall_plan_trials": 30,
                    "stall_plan_z": 1.5,
                },
            ),
            # the plan's climbs annealed: through V − λ·sd·|θ|² for λ = 0.03, 0.01, 0.003 first
            # (on the true 4x3 model 10 of 10 starts reach the optimum's hill, 0 of 10 without)
            (
                "p70-80-an",
                {**_LATE, "stall_plan_anneal": (0.03, 0.01, 0.003)},
            ),
            (
                "p70-80-an-it300",
                {
                    **_LATE,
                    "stall_plan_anneal": (0.03, 0.01, 0.003),
                    "stall_plan_fit_iter": 300,
                },
            ),
            (
                "p70-80-fs6-it200",
                {
                    **_LATE,
                    "stall_plan_fit_states": 6,
                    "stall_plan_fit_iter": 200,
                },
            ),
            # the plan's fits to bootstrap resamples of the trials: a draw from the fits the
            # trials allow, not the likeliest (successive plans on other hills), and with three
            # the plan some resample's fit rates highest (a trial where the fits disagree)
            ("p70-80-bs", {**_LATE, "stall_plan_bootstrap": True}),
            (
                "p70-80-bs3",
                {
                    **_LATE,
                    "stall_plan_bootstrap": True,
                    "stall_plan_models": 3,
                },
            ),
            # EM's random starts leaning to one observation per state (fitting.fit_models): the
            # model control's fits and the plans' (ml), the plans' only (pl), the control's only
            ("p70-80-ml.5", {**_LATE, "model_lean": 0.5}),
            ("p70-80-pl.5", {**_LATE, "stall_plan_lean": 0.5}),
            (
                "p70-80-ml.5-pl0",
                {**_LATE, "model_lean": 0.5, "stall_plan_lean": 0.0},
            ),
            ("p70-80-ml.8", {**_LATE, "model_lean": 0.8}),
            ("p70-80-ml.9", {**_LATE, "model_lean": 0.9}),
            ("p70-80-ml.95", {**_LATE, "model_lean": 0.95}),
            # EM started from the trials' histories clustered by their last d steps
            # (fitting.fit_models(history=d)): the control's fits and the plans' (mh), the
            # plans' only (ph)
            ("p70-80-mh1", {**_LATE, "model_history": 1}),
            ("p70-80-mh2", {**_LATE, "model_history": 2}),
            ("p70-80-ph1", {**_LATE, "stall_plan_history": 1}),
            ("p70-80-ph2", {**_LATE, "stall_plan_history": 2}),
            ("p70-80-ph3", {**_LATE, "stall_plan_history": 3}),
            # and from the history starts (the defaults since) longer EM, or more starts
            (
                "p70-80-ph2-it100",
                {
                    **_LATE,
                    "stall_plan_history": 2,
                    "stall_plan_fit_iter": 100,
                },
            ),
            (
                "p70-80-ph2-r20",
                {
                    **_LATE,
                    "stall_plan_history": 2,
                    "stall_plan_fit_restarts": 20,
                },
            ),
            (
                "p70-80-mh1-ph2",
                {
                    **_LATE,
                    "model_history": 1,
                    "stall_plan_history": 2,
                },
            ),
            # from the history starts, the plan's climbs annealed (the fits are nearer the
            # truth now, whose optimum the annealed climb finds on 4x3), or a plan that leads
            # θ* when the duel ends kept without a clear win (on paint a plan worth 1.5 against
            # θ*'s 0.35 clears two standard errors within 15 trials about one time in four)
            (
                "p70-80-ph2-an",
                {
                    **_LATE,
                    "stall_plan_history": 2,
                    "stall_plan_anneal": (0.03, 0.01, 0.003),
                },
            ),
            (
                "p70-80-ph2-zf0",
                {**_LATE, "stall_plan_history": 2, "stall_plan_z_final": 0.0},
            ),
            (
                "p70-80-ph2-zf1",
                {**_LATE, "stall_plan_history": 2, "stall_plan_z_final": 1.0},
            ),
            # and a sixth plan after 90 trials, now that the history starts' plans are worth
            # more (4x3 still climbs after 100 trials: 0.82, 0.85 after 200)
            (
                "p70-80-ph2-p90",
                {"stall_plan_at": (25, 40, 60, 70, 80, 90), "stall_plan_history": 2},
            ),
            # every plan the fit prefers tried (no margin), or more starts of the plan's climb,
            # now that the history starts' fits are nearer the truth
            ("p70-80-ph2-m0", {**_LATE, "stall_plan_history": 2, "stall_plan_margin": 0.0}),
            ("p70-80-ph2-ps8", {**_LATE, "stall_plan_history": 2, "stall_plan_starts": 8}),
            # ps8 lost (4x3 0.80 against 0.87: the fit overrates far plans), so fewer
            ("p70-80-ph2-ps1", {**_LATE, "stall_plan_history": 2, "stall_plan_starts": 1}),
            ("p70-80-ph2-ps0", {**_LATE, "stall_plan_history": 2, "stall_plan_starts": 0}),
            # the plans' fits of fewer states, started from the histories (paint has 4 states;
            # from random starts 4 states lost: paint 0.85, 4x3 0.66)
            ("p70-80-ph2-fs4", {**_LATE, "stall_plan_history": 2, "stall_plan_fit_states": 4}),
            ("p70-80-ph2-fs6", {**_LATE, "stall_plan_history": 2, "stall_plan_fit_states": 6}),
            # the plan made in the fit with a reward penalty where the trials say little (MOPO):
            # the fit rates most plans far above θ* that are no better in truth
            ("p70-80-ph2-pe.1", {**_LATE, "stall_plan_history": 2, "stall_plan_pessimism": 0.1}),
            ("p70-80-ph2-pe.3", {**_LATE, "stall_plan_history": 2, "stall_plan_pessimism": 0.3}),
            # pessimism lost on 4x3 and paint (0.80 against 0.87 and 0.82), so the other way:
            # a bonus where the trials say little (MBIE-EB), the plans' trials for information
            ("p70-80-ph2-po.1", {**_LATE, "stall_plan_history": 2, "stall_plan_pessimism": -0.1}),
            ("p70-80-ph2-po.3", {**_LATE, "stall_plan_history": 2, "stall_plan_pessimism": -0.3}),
            # earlier plans, now that the history starts' fits are nearer the truth (plans after 10
            # and 20 trials lost before them, with the Adam step's box): 4x3 is at 0.27 after 25
            # trials, where PPO at 1e-3 needs 61-70 episodes for the defaults' value after 33
            (
                "p70-80-ph2-p15",
                {"stall_plan_at": (15, 25, 40, 60, 70, 80), "stall_plan_history": 2},
            ),
            (
                "p70-80-ph2-p10-15",
                {"stall_plan_at": (10, 15, 25, 40, 60, 70, 80), "stall_plan_history": 2},
            ),
            # the first trials spent on fresh random controllers: information for the fits
            ("p70-80-pr15", {**_LATE, "probe": (0, 15, 1.0)}),
            ("p70-80-pr30", {**_LATE, "probe": (0, 30, 1.0)}),
            ("p70-80-pr30s.3", {**_LATE, "probe": (0, 30, 0.3)}),
            # or once θ* has settled, before the last plans (no challenger runs meanwhile)
            ("p70-80-lp50-70", {**_LATE, "probe": (50, 70, 1.0)}),
            ("p70-80-lp50-70s.3", {**_LATE, "probe": (50, 70, 0.3)}),
            (
                "p70-80-bs3-most",
                {
                    **_LATE,
                    "stall_plan_bootstrap": True,
                    "stall_plan_models": 3,
                    "stall_plan_pick": "most",
                },
            ),
        )
    },
    # the defaults with 16 sign draws for the test's noise: a change that shifts the learner's
    # stream at every trial, the test case of --paired (common random numbers)
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret-draws16": _model_row(
        **_FB, stall_restarts=2, stall_judge="returns", noise_draws=16
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-lr.2": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, model_fallback=1.5, lr=0.2
    ),
    "proxy-gradient-dr-init.3-states12-test2-b2.9-fb1": _model_row(
        init_scale=0.3, model_states=12, model_test=2.0, beta2=0.9, model_fallback=1.0
    ),
    "proxy-gradient-dr-init.3-states12-test3-b2.9-draws16": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, beta2=0.9, noise_draws=16
    ),
    # an entropy bonus against early commitment (cheese's stuck runs: the action entropy
    # falls from 1.36 to 0.3 while the value stays a quarter of the optimum's)
    **{
        f"proxy-gradient-dr-init.3-states12-ent{t}": _model_row(
            init_scale=0.3, model_states=12, entropy=float(t)
        )
        for t in (".01", ".03")
    },
    "proxy-gradient-dr-init.3-states12-test3-ent.03": _model_row(
        init_scale=0.3, model_states=12, model_test=3.0, entropy=0.03
    ),
    # k Adam streams from k first θ*s, every stream stepping after every trial on all of them,
    # the trials run by each in turn; after `until` trials the one the estimate ranks first
    # goes on alone (a race against bad starts: 4x3's loops, loadunload's plateaus)
    **{
        f"proxy-gradient-dr-init.3-streams{k}-{u}": _model_row(init_scale=0.3, streams=(k, u))
        for k, u in ((2, 20), (3, 20), (2, 40))
    },
    "dr-gate1": {"estimator": "pdwis-dr", "gate": 1.0},
    "proxy-gradient-dr-lr.2": {"algorithm": "proxy-gradient", "estimator": "pdwis-dr", "lr": 0.2},
    "proxy-gradient-dr-lr.3": {"algorithm": "proxy-gradient", "estimator": "pdwis-dr", "lr": 0.3},
    "proxy-gradient-dr-lr.15": {"algorithm": "proxy-gradient", "estimator": "pdwis-dr", "lr": 0.15},
    "proxy-gradient-dr-lr.15-box3": {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "lr": 0.15,
        "adam_bound": 3.0,
    },
    "proxy-gradient-dr-steps2": {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "adam_steps": 2,
    },
    # the proxy's ratios over each step's last decisions only (window 6 and 11: lost)
    "proxy-gradient-dr-win6": {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "lr": 0.15,
        "window": 6,
    },
    "proxy-gradient-dr-win11": {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "lr": 0.15,
        "window": 11,
    },
    "proxy-gradient-dr-box3": {
        "algorithm": "proxy-gradient",
        "estimator": "pdwis-dr",
        "adam_bound": 3.0,
    },
}

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"


def paired_trial_seed(seed: int) -> int:
    """``--paired``'s ``trial_seed`` of tuning seed ``seed``: ``SeedSequence(seed,
    spawn_key=(8,))``, apart from the learner's ``spawn_key=(7,)``."""
    state = np.random.SeedSequence(seed, spawn_key=(8,)).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def run(
    problem: str,
    options: dict[str, Any],
    seed: int,
    trials: int,
    cache: Path | None = None,
    paired: bool = False,
) -> dict[str, Any]:
    """One learn run: exact value of θ* after every trial, and the seconds it took.

    With ``cache``, the run is read from (or written to) one JSON file there;
    ``paired``: each trial's noise from its own stream (:func:`paired_trial_seed`).
    """
    if paired:
        options = {**options, "paired": True}
    tag = json.dumps(options, sort_keys=True)
    name = f"{problem}-{seed}-{trials}-{zlib.crc32(tag.encode()):08x}.json"
    if cache is not None and (cache / name).exists():
        return dict(json.loads((cache / name).read_text()))
    out = _run(problem, options, seed, trials)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / name).write_text(json.dumps({**out, "options": tag}))
    return out


class _Wrapped:
    """A row's wrapper of the loop's pick-sample routine ``inner``: ``inner`` picks first
    (its draws stay in step whatever the wrapper does), then :meth:`adjust` may replace its
    (trial parameters, exploit) pair."""

    inner: Any

    def __call__(
        self,
        policy: scarce.FiniteStateController,
        proxy: scarce.Proxy,
        theta_star: np.ndarray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, bool]:
        theta, exploit = self.inner(policy, proxy, theta_star, i, rng)
        return self.adjust(policy, proxy, theta_star, rng, theta, exploit)

    def adjust(
        self,
        policy: scarce.FiniteStateController,
        proxy: scarce.Proxy,
        theta_star: np.ndarray,
        rng: np.random.Generator,
        theta: np.ndarray,
        exploit: bool,
    ) -> tuple[np.ndarray, bool]:
        raise NotImplementedError


class _Defensive(_Wrapped):
    """``inner``'s trial policy mixed with the uniform one: (1 − eps)·π + eps·uniform."""

    def __init__(self, inner: Any, eps: float) -> None:
        self.inner, self.eps = inner, eps

    def adjust(
        self,
        policy: scarce.FiniteStateController,
        proxy: scarce.Proxy,
        theta_star: np.ndarray,
        rng: np.random.Generator,
        theta: np.ndarray,
        exploit: bool,
    ) -> tuple[np.ndarray, bool]:
        uniform = policy.probabilities(policy.uniform_params())
        mixed = (1 - self.eps) * policy.probabilities(theta) + self.eps * uniform
        return policy.params(mixed), exploit


class _Probe(_Wrapped):
    """Each trial after ``start`` and before ``stop`` stored ones from a fresh random
    controller, ``scale`` times ``policy.random_params(rng)``, not θ* — unless a challenger
    runs (its duel takes turns with θ*) — and ``inner`` is asked too, so its draws stay in
    step: trials spent on what they teach the plans' fits (the pilot of issue 15,
    ``benchmarks/info_pilot.py``: plans fitted to the loop's own 60 trials are worth less in
    truth than plans fitted to 60 of diverse controllers, and adding 30 diverse trials to
    the loop's lifts them)."""

    def __init__(self, inner: Any, start: int, stop: int, scale: float) -> None:
        self.inner, self.start, self.stop, self.scale = inner, start, stop, scale

    def adjust(
        self,
        policy: scarce.FiniteStateController,
        proxy: scarce.Proxy,
        theta_star: np.ndarray,
        rng: np.random.Generator,
        theta: np.ndarray,
        exploit: bool,
    ) -> tuple[np.ndarray, bool]:
        restart = getattr(self.inner, "restart", None)
        busy = restart is not None and restart.challenger is not None
        if self.start <= len(proxy) < self.stop and not busy:
            return self.scale * policy.random_params(rng), False
        return theta, exploit


class _Soften(_Wrapped):
    """``inner``'s trial, unless the last ``k`` returns say the same (their spread at most 1 %
    of every return's so far): then θ* times ``scale``, a softer controller whose trial can
    tell what θ*'s identical ones cannot (a stalled run on a near-deterministic loop)."""

    def __init__(self, inner: Any, k: int, scale: float) -> None:
        self.inner, self.k, self.scale = inner, k, scale

    def adjust(
        self,
        policy: scarce.FiniteStateController,
        proxy: scarce.Proxy,
        theta_star: np.ndarray,
        rng: np.random.Generator,
        theta: np.ndarray,
        exploit: bool,
    ) -> tuple[np.ndarray, bool]:
        returns = np.asarray(proxy.experience.returns, dtype=np.float64)
        if len(returns) >= self.k and np.ptp(returns[-self.k :]) <= 0.01 * np.ptp(returns):
            return self.scale * np.asarray(theta_star, dtype=np.float64), False
        return theta, exploit


class _Streams:
    """``k`` copies of ``step`` from ``k`` first θ*s (``config.first_theta``); θ* is the next
    stream to run until trial ``until``, then the stream with the highest estimate, alone."""

    def __init__(
        self, step: scarce.AdamStep, policy: Any, config: scarce.LearnConfig, k: int, until: int
    ) -> None:
        self.step, self.policy, self.config, self.k, self.until = step, policy, config, k, until
        self.reset()

    def reset(self) -> None:
        self.thetas: list[np.ndarray] = []
        self.steps: list[scarce.AdamStep] = []

    def __call__(
        self, proxy: scarce.Proxy, theta_star: np.ndarray, i: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, Any]:
        if not self.thetas:  # the learner's first θ* and k − 1 more drawn the same way
            extra = [self.config.first_theta(self.policy, rng) for _ in range(self.k - 1)]
            self.thetas = [np.asarray(theta_star, dtype=np.float64), *extra]
            self.steps = [replace(self.step) for _ in range(self.k)]  # fresh moments each
        out = [step(proxy, th, i, rng) for step, th in zip(self.steps, self.thetas, strict=True)]
        self.thetas = [theta for theta, _ in out]
        if len(out) == 1:
            return out[0]
        if i >= self.until:  # the stream the estimate ranks first goes on alone
            j = int(np.argmax([est.value for _, est in out]))
            self.thetas, self.steps = [self.thetas[j]], [self.steps[j]]
            return out[j]
        return out[i % len(out)]


def _run(problem: str, options: dict[str, Any], seed: int, trials: int) -> dict[str, Any]:
    env = scarce.make(problem)
    n_obs, n_act = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    policy = scarce.FiniteStateController(n_obs, n_act, 2)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    t0 = time.perf_counter()
    options = dict(options)
    if options.pop("paired", False):  # the trials' own noise: common random numbers
        options["trial_seed"] = paired_trial_seed(seed)
    noisy = options.pop("noisy", None)
    bound = options.pop("bound", None)
    noise = options.pop("noise", None)
    adam_steps = options.pop("adam_steps", None)
    adam_bound = options.pop("adam_bound", None)
    defensive = options.pop("defensive", None)
    probe = options.pop("probe", None)
    # StallRestart's fields that LearnConfig does not carry (stall_hold, stall_scale, ...)
    stall = {k[len("stall_") :]: options.pop(k) for k in list(options) if k.startswith("stall_")}
    if "restarts" in stall:  # LearnConfig's own: the limit
        options["stall_restarts"] = stall.pop("restarts")
    soften = options.pop("soften", None)
    streams = options.pop("streams", None)
    # AdamStep's options that LearnConfig does not carry: the model's share chosen from the
    # gradient's noise, the floor of each coordinate's step, the test of the model's step
    noisy_step = {
        k: options.pop(k) for k in ("model_shrink", "snr_floor", "entropy") if k in options
    }
    # a row means what it meant when it was measured, whatever learn's defaults are now:
    # the coordinate learner unless it names proxy-gradient, whose rows meant pdwis-floor, lr 0.1
    options.setdefault("algorithm", "proxy")
    if options["algorithm"] == "proxy-gradient":
        options.setdefault("estimator", "pdwis-floor")
        options.setdefault("lr", 0.1)
    # and every decision's ratio, pdwis-dr's table control variate, the estimate's gradient
    # alone, unless it names more
    options = {**AS_MEASURED, **options}
    config = scarce.LearnConfig(exact_every=1, **options)
    routines = config.routines(policy)
    if noisy is not None:  # estimator="auto" with another per-decision estimator when noisy
        assert isinstance(routines.optimize, scarce.NoiseSwitch)
        routines.optimize.noisy = noisy
    if noise is not None:  # the gate's noise model: one pooled sigma (default), or each policy's
        gate = routines.optimize
        if isinstance(gate, scarce.NoiseSwitch):
            gate = gate.inner
        assert isinstance(gate, scarce.EvidenceGate)
        gate.noise = noise
    if bound is not None:  # coordinate search's neighbour logits: softer = stochastic
        inner = getattr(routines.pick_sample, "inner", routines.pick_sample)
        assert isinstance(inner, scarce.CoordinateExplore)
        inner.bound = bound
    if adam_steps is not None or adam_bound is not None:  # proxy-gradient's AdamStep
        assert isinstance(routines.optimize, scarce.AdamStep)
        routines.optimize.steps = adam_steps or routines.optimize.steps
        routines.optimize.bound = adam_bound or routines.optimize.bound
    for key, value in noisy_step.items():
        assert isinstance(routines.optimize, scarce.AdamStep) and hasattr(routines.optimize, key)
        setattr(routines.optimize, key, value)
    for name, value in stall.items():  # e.g. hold: θ* waits while the challenger runs
        assert isinstance(routines.optimize, scarce.StallRestart)
        assert hasattr(routines.optimize, name), f"StallRestart has no field {name!r}"
        setattr(routines.optimize, name, value)
    optimize = routines.optimize
    if streams is not None:
        assert isinstance(optimize, scarce.AdamStep)
        optimize = _Streams(optimize, policy, config, *streams)
    pick = routines.pick_sample
    if defensive is not None:  # each trial's policy mixed with the uniform one
        pick = _Defensive(pick, defensive)
    if soften is not None:  # a softened θ* after k trials that said the same
        pick = _Soften(pick, *soften)
    if probe is not None:  # the first trials from fresh random controllers
        pick = _Probe(pick, *probe)
    result = scarce.learn(
        env,
        policy,
        trials,
        config,
        seed=rng,
        pick_sample=pick,
        add_data=routines.add_data,
        optimize=optimize,
    )
    out: dict[str, Any] = {"values": result.curve.tolist(), "seconds": time.perf_counter() - t0}
    if isinstance(routines.optimize, scarce.AdamStep) and routines.optimize.alphas:
        out["alphas"] = list(routines.optimize.alphas)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="tuning seeds k = FIRST .. FIRST + SEEDS - 1: fresh seeds for rows compared "
        "with defaults chosen on 0 .. 15 (whose lead there is partly those seeds' luck)",
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--problems", default=",".join(p.env for p in default_problems()))
    parser.add_argument("--configs", default="coord-wis,wis-gate1,pdwis-gate1,auto-gate1")
    parser.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="one JSON file per run here, keyed by the row's options alone: a run of code "
        "changed since is read back as it was, so clear the rows a change touches",
    )
    parser.add_argument(
        "--paired",
        action="store_true",
        help="each trial's noise from its own stream (LearnConfig.trial_seed): every "
        "configuration meets the same noise at every trial (common random numbers)",
    )
    args = parser.parse_args(argv)
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    problems, names = args.problems.split(","), args.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        parser.error(f"unknown configurations {unknown}; choose from {', '.join(CONFIGS)}")
    if args.first_seed < 0:
        parser.error(f"--first-seed must be >= 0, got {args.first_seed}")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(p, n, k) for p in problems for n in names for k in seeds]
    out = Parallel(n_jobs=args.jobs)(
        delayed(run)(p, CONFIGS[n], k, args.trials, args.cache, args.paired) for p, n, k in jobs
    )
    paired = ", trials paired (spawn_key=(8,))" if args.paired else ""
    print(f"tuning seeds SeedSequence(k, spawn_key=(7,)), k = {seeds[0]}..{seeds[-1]}{paired}")
    print("| problem | configuration | score @25 | @50 | final | collapses | s/run |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for p in problems:
        lo, hi = scales[p][0], scales[p][1]
        for n in names:
            runs = [r for (pp, nn, _), r in zip(jobs, out, strict=True) if (pp, nn) == (p, n)]
            score = (np.array([r["values"] for r in runs]) - lo) / (hi - lo)
            t = score.shape[1]
            collapses = sum(
                any(s[:k].max() >= 0.9 and s[k] < 0.5 for k in range(1, t)) for s in score
            )
            at = [score[:, min(k, t) - 1].mean() for k in (25, 50, t)]
            secs = np.mean([r["seconds"] for r in runs])
            print(
                f"| {p} | {n} | {at[0]:.2f} | {at[1]:.2f} | {at[2]:.2f} | {collapses} "
                f"| {secs:.1f} |"
            )
    finals = {n: np.empty((len(problems), args.seeds)) for n in names}  # (problems, seeds)
    for (p, n, k), r in zip(jobs, out, strict=True):
        lo, hi = scales[p][0], scales[p][1]
        finals[n][problems.index(p), k - args.first_seed] = (r["values"][-1] - lo) / (hi - lo)
    print("\n" + mean_table(finals, names[0]))


def mean_table(finals: dict[str, np.ndarray], base: str) -> str:
    """Each configuration's final score averaged over the problems, and its paired difference
    from ``base``'s: the mean over the seeds of the per-seed difference of the problem means,
    ± its standard error. ``finals[name]``: shape ``(problems, seeds)``."""
    rows = ["| configuration | mean final score | against " + base + " |", "|---|---:|---:|"]
    ref = finals[base].mean(axis=0)
    for name, score in finals.items():
        per_seed = score.mean(axis=0)
        diff = per_seed - ref
        se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
        versus = "—" if name == base else f"{diff.mean():+.3f} ± {se:.3f}"
        rows.append(f"| {name} | {per_seed.mean():.3f} | {versus} |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
