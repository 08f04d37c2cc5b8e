"""benchmarks/info_pilot.py: plans fitted to the loop's trials and to diverse ones, scored."""

from __future__ import annotations

import re

import pytest

from tests.helpers import benchmark_script


def test_the_pilot_scores_a_plan_from_each_set_of_trials_per_seed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    pilot = benchmark_script("info_pilot")
    argv = ["--problems", "load-unload", "--trials", "6", "--extra", "2", "--seeds", "2"]
    pilot.main([*argv, "--optimum-restarts", "2"])
    lines = capsys.readouterr().out.splitlines()
    sets = ["θ*", "loop", "diverse .3", "diverse 1", "loop + 2"]
    per_seed = [line for line in lines if " seed " in line]
    assert len(per_seed) == 2
    scores = []
    for line in per_seed:
        pairs = re.findall(r"(θ\*|loop \+ 2|loop|diverse \.3|diverse 1) (-?\d+\.\d+)", line)
        assert [label for label, _ in pairs] == sets
        scores.append([float(v) for _, v in pairs])
    for j, label in enumerate(sets):
        (summary,) = [line for line in lines if line.startswith(f"load-unload {label}: mean")]
        mean = float(summary.split("mean ")[1].split(" ")[0])  # both rounded to 0.01
        assert mean == pytest.approx(sum(s[j] for s in scores) / 2, abs=0.011)
        above = int(re.search(r"\((\d+) of 2 above 0.9\)", summary).group(1))  # type: ignore[union-attr]
        assert above == sum(s[j] > 0.9 for s in scores)


def test_the_pilots_plan_fits_from_the_start_it_is_given() -> None:
    import numpy as np

    import scarce
    from scarce.envs.registry import model_of
    from scarce.experience import Experience

    pilot = benchmark_script("info_pilot")
    model = model_of(scarce.make("load-unload"))
    assert model is not None
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    rng = np.random.default_rng(3)
    trials = Experience.from_episodes(
        [scarce.sample(model, policy, policy.random_params(rng), rng) for _ in range(6)]
    )
    # two EM steps from one start: far from converged, so each start's fit is its own
    config = scarce.LearnConfig(model_plan_iter=2, model_plan_restarts=1)
    theta = policy.uniform_params()
    fits = {
        start: pilot.plan_value(model, policy, trials, theta, config, 0, start)
        for start in ("random", "lean", "history", "true")
    }
    assert len({ll for _, ll in fits.values()}) == 4, fits
    # from the true model EM starts where the data are likeliest among the three
    assert fits["true"][1] > max(fits["random"][1], fits["lean"][1]), fits
