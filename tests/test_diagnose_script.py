"""benchmarks/diagnose.py: each reading where its figures say so, and a run that prints them."""

from __future__ import annotations

import numpy as np
import pytest

import scarce
from scarce.envs.registry import model_of
from scarce.learning import LearnConfig
from tests.helpers import benchmark_script

SCRIPT = benchmark_script("diagnose")


def figures(**changes: float) -> object:
    # uniform 0, optimum 1: a value is its score
    base = dict(
        value=0.5, climbed=0.95, best_tried=0.9, estimate_star=0.6, ess_star=3.0,
        estimate_opt=0.4, ess_opt=1.0,
    )  # fmt: skip
    return SCRIPT.Diagnosis(**{**base, **changes})


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"value": 0.9}, "learned"),
        ({"climbed": 0.8}, "local optimum of the truth: the exact climb from θ* ends at 0.80"),
        ({"best_tried": 0.54}, "exploration: nothing better was tried"),
        ({}, "information: the data rank θ_opt below θ*"),
        ({"estimate_opt": 0.7}, "optimisation: the estimate prefers θ_opt"),
    ],
)
def test_each_reading_where_its_figures_say_so(changes: dict[str, float], expected: str) -> None:
    assert SCRIPT.reading(figures(**changes), 0.0, 1.0) == expected


def test_a_run_climbs_from_its_own_theta_star(capsys: pytest.CaptureFixture[str]) -> None:
    env = scarce.make("tiger")
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    opt = scarce.exact_optimum(model, policy, restarts=1, local_starts=0, seed=0)
    d = SCRIPT.diagnose("tiger", LearnConfig(), 4, 0, opt.theta)
    assert d.climbed >= d.value - 1e-9  # the exact climb does not descend
    SCRIPT.main(["tiger", "--trials", "4", "--seeds", "1", "--restarts", "1"])
    out = capsys.readouterr().out
    assert "proxy-gradient, pdwis-dr" in out  # learn's defaults
    assert out.count("| 0 |") == 1
    assert np.isfinite(d.estimate_star)
    SCRIPT.main(
        ["tiger", "--trials", "2", "--seeds", "1", "--restarts", "1", "--model-plans", "none"]
    )
    assert "model_plans ()" in capsys.readouterr().out  # parsed as the CLI parses it


def test_the_plans_are_the_learners_own() -> None:
    env = scarce.make("tiger")
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    opt = scarce.exact_optimum(model, policy, restarts=1, local_starts=0, seed=0)
    plans: list = []
    watched = SCRIPT.diagnose("tiger", LearnConfig(), 30, 0, opt.theta, plans, later=3)
    plain = SCRIPT.diagnose("tiger", LearnConfig(), 30, 0, opt.theta)
    assert watched == plain  # watching leaves the run as it was
    assert [p.trials for p in plans] == [25]  # learn's defaults plan after 25, 40 and 60
    (p,) = plans
    assert np.isfinite([p.star, p.plan, p.fit_gain, p.after]).all()
    assert p.fit_gain >= 0.0  # the plan is θ* itself unless it gains in the fit
