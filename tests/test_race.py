from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import scarce
from scarce.experiments.race import Scale, analyse, default_problems, format_table, race_series
from scarce.experiments.sweep import Row
from tests.helpers import benchmark_script

ROOT = Path(__file__).resolve().parents[1]


def rows_of(label: str, config: str, curves: list[list[float]]) -> list[Row]:
    return [
        Row("x", f"{label}/{config}", 0.5, run, n + 1, v)
        for run, curve in enumerate(curves)
        for n, v in enumerate(curve)
    ]


def test_analyse_reach_worst_drop_and_collapses() -> None:
    scale = {"p": Scale(uniform=-1.0, optimum=9.0, memoryless=4.0)}  # score = (v + 1) / 10
    curves = [
        [0.0, 8.0, 9.0, 3.0, 9.0],  # passes 0.9 at n=3, falls to 0.4 (a collapse)
        [8.0, 8.0, 8.0, 9.0, 9.0],  # passes at n=4, stays
    ]
    (line,) = analyse(rows_of("p", "c", curves), scale)
    mean = np.array([0.5, 0.9, 0.95, 0.7, 1.0])
    np.testing.assert_allclose(line.mean_curve, mean)
    assert line.reach == 2 and line.seeds == 2
    assert line.worst_after == pytest.approx(0.4) and line.collapses == 1
    assert line.final == pytest.approx(1.0)
    assert line.gap_final == pytest.approx(1.0)  # both seeds end at 9: the whole gap 4 → 9
    never = analyse(rows_of("p", "d", [[0.0, 1.0], [2.0, 3.0]]), scale)[0]
    assert never.reach is None and never.worst_after is None and never.collapses == 0
    assert never.gap_final == pytest.approx(((1.0 - 4.0) + (3.0 - 4.0)) / 2 / 5.0)
    table = format_table([line, never], scale)
    assert "| p | -1 → 9 (4) | c | 2 | 2 | 0.40 | 1 | 1.00 ± 0.00 | 1.00 |" in table
    # final scores 0.2 and 0.4: standard error 0.1
    assert "| p | -1 → 9 (4) | d | 2 | not reached | — | 0 | 0.30 ± 0.10 | -0.40 |" in table
    stored = never._replace(final_se=float("nan"))  # a line kept before the error was
    assert "| 0 | 0.30 | -0.40 |" in format_table([stored], scale)
    assert analyse(rows_of("p", "c", curves), {"p": Scale(-1.0, 9.0)})[0].gap_final is None
    with pytest.raises(ValueError, match=r"optimum 1\.0 is not above uniform 1\.0"):
        analyse(rows_of("p", "c", curves), {"p": Scale(1.0, 1.0)})


def test_series_are_distinct_and_name_problem_and_config() -> None:
    from scarce.experiments.race import CONFIGS

    problems = default_problems()
    series = race_series(problems, CONFIGS, 10, pomdp_trials=30)
    assert len({s.key() for s in series}) == len(problems) * len(CONFIGS)
    assert {s.samples for s in series if s.problem == "load-unload"} == {10}
    assert {s.samples for s in series if s.problem != "load-unload"} == {30}
    assert {s.series.split("/")[0] for s in series} == {p.label for p in problems}
    assert all(s.problem in {e.name for e in scarce.list_envs()} for s in series)
    paired = race_series(problems[:1], CONFIGS[:2], 10, paired=True)
    assert [s.series for s in paired] == [f"load-unload/{c.name}+crn" for c in CONFIGS[:2]]
    assert all(s.paired for s in paired) and not any(s.paired for s in series)
    assert paired[0].key() != series[0].key()


def test_paired_table_gives_per_run_differences_against_the_base() -> None:
    from scarce.experiments.race import paired_table

    scale = {"t": Scale(0.0, 10.0)}
    rows = [Row("t", "t/a", 1.0, k, n, v) for k, v in enumerate((2.0, 4.0, 6.0)) for n in (1, 5)]
    rows += [Row("t", "t/b", 1.0, k, 5, v) for k, v in enumerate((3.0, 4.0, 8.0))]
    rows += [Row("u", "u/b", 1.0, 0, 5, 1.0)]  # no base there: left out
    table = paired_table(rows, scale, "a")
    # differences 0.1, 0, 0.2 of the span: mean 0.1, sd 0.1, se 0.1/√3
    assert "| t | b | 0.500 ± 0.153 | +0.100 ± 0.058 | 2 of 3 |" in table
    assert "| u |" not in table and "| t | a |" not in table


def test_race_configs_keep_the_control_they_were_measured_with() -> None:
    # learn's defaults moved (the fitted model control, its restarts, the model gradient);
    # a race row must still mean what it measured: the table unless it names the model
    from scarce.experiments.race import CONFIGS, DEFAULTS_ROW
    from scarce.experiments.sweep import series_options

    series = {s.series.split("/")[1]: s for s in race_series(default_problems()[:1], CONFIGS, 5)}
    expect = {  # name: (control, model restarts, model gradient, snr)
        "proxy-gradient-dr": ("table", None, 0.0, 0.0),
        "proxy-gradient-dr-model": ("model", 0, 0.0, 0.0),
        "proxy-gradient-dr-restarts": ("model", 3, 0.0, 0.0),
        "proxy-gradient-dr-blend": ("model", 3, 0.5, 0.0),
        "proxy-gradient-dr-snr": ("model", 3, 0.0, 3.0),
        "proxy-gradient-dr-init": ("model", 3, 0.0, 0.0),
        "proxy-gradient-dr-init-snr": ("model", 3, 0.0, 3.0),
    }
    for name, (control, restarts, blend, snr) in expect.items():
        s = series[name]
        config = scarce.LearnConfig(
            estimator=s.estimator, algorithm=s.algorithm, lr=s.lr, **series_options(s)
        )
        assert config.control == control and config.model_gradient == blend, name
        assert config.snr == snr, name
        assert config.init_scale == (0.3 if "-init" in name else 1.0), name
        assert config.window == 0, name  # every decision's ratio
        if restarts is not None:
            assert config.model_restarts == restarts, name
        assert config.model_test == 0.0 and config.beta2 == 0.999, name  # before the test
    # the row of learn's defaults means them: every field the same (proxy-gradient runs every
    # trial by θ*, p* = 1 whatever it is given as, and takes no explore strategy)
    s = series[DEFAULTS_ROW]
    assert DEFAULTS_ROW == "proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2"
    row = scarce.LearnConfig(
        estimator=s.estimator, algorithm=s.algorithm, lr=s.lr, **series_options(s)
    )
    assert s.p_star == 1.0
    same = dataclasses.replace(row, p_star=None, explore=scarce.LearnConfig().explore)
    assert same == scarce.LearnConfig()
    assert (row.model_test, row.beta2, row.model_states) == (3.0, 0.9, 12)
    assert row.model_fallback == 1.5 and row.stall_restarts == 2
    assert row.model_plans == (25, 40, 60, 70, 80) and row.model_plan_restarts == 10
    assert row.model_plan_history == 2
    later = series["proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80"]  # before
    assert scarce.LearnConfig(**series_options(later)).model_plan_history == 0
    early = series["proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10"]  # the ones before
    assert scarce.LearnConfig(**series_options(early)).model_plans == (25, 40, 60)
    own = series["proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan"]  # before the wider fit
    assert scarce.LearnConfig(**series_options(own)).model_plan_restarts == 0
    before = series["proxy-gradient-dr-init-s12-test-b2-fb-sr-ret"]  # the defaults before it
    assert scarce.LearnConfig(**series_options(before)).model_plans == ()
    assert row.stall_judge == "returns"
    judged = series["proxy-gradient-dr-init-s12-test-b2-fb-sr"]  # before the returns judge
    assert scarce.LearnConfig(**series_options(judged)).stall_judge == "estimate"
    before = series["proxy-gradient-dr-init-s12-test-b2"]  # measured before the fallback
    assert scarce.LearnConfig(**series_options(before)).model_fallback == 0.0
    fallback = series["proxy-gradient-dr-init-s12-test-b2-fb"]  # before the stall restarts
    assert scarce.LearnConfig(**series_options(fallback)).stall_restarts == 0
    paper = scarce.LearnConfig(**series_options(series["paper"]))
    assert paper.control == "table" and paper.explore == "uniform" and paper.gate == 0.0


def test_benchmark_script_runs_a_tiny_race(tmp_path: Path) -> None:
    module = benchmark_script("race")
    out = tmp_path / "race"
    argv = [
        "--seeds",
        "2",
        "--trials",
        "4",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--plan-restarts",
        "3",
    ]
    argv += ["--pomdp-trials", "5", "--problems", "tiger", "--configs", "paper,rows"]
    table = module.main(argv)
    assert table.count("| tiger |") == 2
    doc = json.loads((out / "race.json").read_text())
    tiger = doc["scales"]["tiger"]
    assert tiger["optimum"] > tiger["memoryless"] > tiger["uniform"]  # memory pays on tiger
    assert tiger["memoryless"] == pytest.approx(-19.8, abs=0.2)  # always listen, 90 steps
    assert len(doc["lines"][0]["mean_curve"]) == 5  # --pomdp-trials
    assert (out / "race.png").stat().st_size > 10_000
    # rerunning resumes: nothing left to run, the same table
    assert module.main(argv) == table
    # --from-json redoes the table and figure from race.json alone (no runs folder needed)
    (out / "race.png").unlink()
    for path in out.rglob("*.csv"):
        path.unlink()
    assert module.main([*argv, "--from-json"]) == table
    assert (out / "race.png").stat().st_size > 10_000
    with pytest.raises(SystemExit, match="is of --base-seed 0, not 1"):
        module.main([*argv, "--from-json", "--base-seed", "1"])
    # --merge adds the lines of another race on the same seeds (a new configuration);
    # with --from-json, --configs keeps only the lines named, so these name none
    plain = argv[:-2]
    other = tmp_path / "other"
    module.main([*argv[:-1], "reinforce", "--out", str(other), "--no-plot"])
    merged = module.main([*plain, "--from-json", "--merge", str(other), "--no-plot"])
    assert merged.count("| tiger |") == 3 and "| reinforce |" in merged
    assert json.loads((out / "race.json").read_text())["lines"][-1]["config"] == "reinforce"
    # scales recomputed elsewhere agree to rounding: merged; any real difference is refused
    doc_other = json.loads((other / "race.json").read_text())
    doc_other["scales"]["tiger"]["optimum"] *= 1 + 1e-9
    (other / "race.json").write_text(json.dumps(doc_other))
    assert module.main([*plain, "--from-json", "--merge", str(other), "--no-plot"]) == merged
    doc_other["scales"]["tiger"]["optimum"] *= 1 + 1e-3
    (other / "race.json").write_text(json.dumps(doc_other))
    with pytest.raises(SystemExit, match="cannot merge: the scales of tiger differ"):
        module.main([*plain, "--from-json", "--merge", str(other)])
    shorter = json.loads((other / "race.json").read_text())
    shorter["trials"] = 7
    (other / "race.json").write_text(json.dumps(shorter))
    with pytest.raises(SystemExit, match="cannot merge: trials is 7 there"):
        module.main([*plain, "--from-json", "--merge", str(other)])
    # --paired rows are named CONFIG+crn and merge beside the unpaired ones
    crn = tmp_path / "crn"
    table = module.main([*argv, "--out", str(crn), "--no-plot", "--paired"])
    assert "| paper+crn |" in table and "| rows+crn |" in table
    assert "against paper+crn | runs that differ |" in table  # the per-run differences
    # --from-json with --configs keeps only the lines named (a paired line by its plain name)
    kept = module.main([*argv, "--out", str(crn), "--no-plot", "--from-json", "--configs", "rows"])
    assert "| rows+crn |" in kept and "| paper+crn |" not in kept
    assert [ln["config"] for ln in json.loads((crn / "race.json").read_text())["lines"]] == [
        "rows+crn"
    ]
    with pytest.raises(
        SystemExit, match=r"race.json has no lines of the configurations \['nope'\]"
    ):
        module.main([*argv, "--out", str(crn), "--from-json", "--configs", "nope"])
    with pytest.raises(SystemExit, match=r"no lines of the problems \['paint'\]"):
        module.main([*argv, "--out", str(crn), "--from-json", "--problems", "paint"])


def test_ppo_comparison_finds_the_episodes_the_baseline_needs() -> None:
    from scarce.experiments.race import RaceLine, ppo_comparison

    scale = {"p": Scale(uniform=0.0, optimum=10.0)}
    line = RaceLine("p", "c", 2, None, None, 0, 0.6, np.array([0.2, 0.6]))  # final value 6
    ppo = {"p": [[(50, 2.0), (100, 5.0), (150, 7.0)], [(50, 4.0), (100, 8.0), (150, 9.0)]]}
    table = ppo_comparison([line], scale, ppo)
    assert "| p | c | 2 | 6 | 8 | 100 |" in table  # mean 3, 6.5, 8: reached at 100
    slow = {"p": [[(50, 1.0), (100, 2.0)]]}
    assert "not within 100" in ppo_comparison([line], scale, slow)


def test_the_ppo_baseline_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from scarce.experiments import baselines

    monkeypatch.setattr(baselines, "baselines_available", lambda: False)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[baselines\]"'):
        baselines.recurrent_ppo_curve("tiger", seed=0)


def test_the_ppo_baseline_learns_and_is_valued_by_monte_carlo() -> None:
    pytest.importorskip("sb3_contrib")
    from scarce.experiments.baselines import recurrent_ppo_curve

    points = recurrent_ppo_curve("tiger", seed=0, episodes=20, every=10, eval_episodes=20)
    assert [p.episodes for p in points] == [10, 20]
    # a random-ish tiger policy opens doors: far below always-listen's -19.8, above -100/(1-γ)
    assert all(-2000.0 < p.value < 0.0 and p.se > 0 for p in points)


def test_the_ppo_baseline_takes_its_learning_rate(monkeypatch: pytest.MonkeyPatch) -> None:
    sb3_contrib = pytest.importorskip("sb3_contrib")
    from scarce.experiments.baselines import recurrent_ppo_curve

    made: list[dict[str, object]] = []

    class Stop(Exception):
        pass

    class Agent:
        def __init__(self, *args: object, **kwargs: object) -> None:
            made.append(kwargs)

        def learn(self, **kwargs: object) -> None:
            raise Stop

    monkeypatch.setattr(sb3_contrib, "RecurrentPPO", Agent)
    for given, expect in (({}, 3e-4), ({"learning_rate": 1e-3}, 1e-3)):
        with pytest.raises(Stop):
            recurrent_ppo_curve("tiger", seed=0, episodes=10, every=10, **given)  # type: ignore[arg-type]
        assert made[-1]["learning_rate"] == expect  # sb3's default unless given
        assert made[-1]["n_steps"] == 5 * 90 and made[-1]["gamma"] == 0.95


def test_the_ppo_evaluation_leaves_the_training_generator_alone() -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import RecurrentPPO

    from scarce.envs.registry import make
    from scarce.experiments.baselines import _mc_value, _OneHot

    env = _OneHot(make("tiger"))
    agent = RecurrentPPO("MlpLstmPolicy", env, n_steps=20, seed=0, device="cpu")
    before = torch.random.get_rng_state()
    value, _ = _mc_value(agent, env, episodes=3, discount=0.95, seed=1)
    assert torch.equal(before, torch.random.get_rng_state())
    assert np.isfinite(value)


def test_the_ppo_fingerprint_changes_with_every_setting() -> None:
    from scarce.experiments.baselines import ppo_fingerprint

    base = ppo_fingerprint(env_name="tiger", seed=0, episodes=300, every=50)
    assert base == ppo_fingerprint(every=50, episodes=300, seed=0, env_name="tiger")
    for changed in ({"seed": 1}, {"episodes": 200}, {"every": 25}, {"env_name": "shuttle"}):
        settings = {"env_name": "tiger", "seed": 0, "episodes": 300, "every": 50} | changed
        assert ppo_fingerprint(**settings) != base


def _script(name: str):  # type: ignore[no-untyped-def]
    """The benchmark script ``benchmarks/<name>.py`` as a module."""
    return benchmark_script(name)


def _oracle_script():  # type: ignore[no-untyped-def]
    return _script("oracle_search")


@pytest.mark.parametrize("start", ["learner", "random"])
def test_oracle_search_climbs_to_a_local_optimum_of_one_rule_moves(start: str) -> None:
    from scarce.envs.registry import model_of
    from scarce.exact import exact_value, trial_horizon
    from scarce.planning import deterministic_table

    oracle = _oracle_script()
    run = oracle.oracle_curve("tiger", np.random.default_rng(4), 200, start)
    curve = np.array(run.curve)
    assert curve.shape == (200,) and np.all(np.diff(curve) >= 0)
    env = scarce.make("tiger")
    model = model_of(env)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    h = trial_horizon(model)
    value = exact_value(model, deterministic_table(policy, run.choice), h)
    assert value == pytest.approx(curve[-1], rel=1e-12)
    assert run.stopped  # tiger's one-rule search ends well within 200 trials
    for m in range(policy.n_memory):  # and no one-rule change improves where it stopped
        for o in range(policy.n_obs):
            for k in range(policy.n_choices):
                other = run.choice.copy()
                other[m, o] = k
                assert exact_value(model, deterministic_table(policy, other), h) <= value + 1e-9


def test_best_deterministic_enumerates_and_local_search_agrees_on_a_small_class(
    capsys: pytest.CaptureFixture[str],
) -> None:
    oracle = _oracle_script()
    rng = np.random.default_rng(0)
    listed, how = oracle.best_deterministic("tiger", rng, 10**6, 0, n_memory=1)
    searched, how2 = oracle.best_deterministic("tiger", rng, 0, 5, n_memory=1)
    assert (how, how2) == ("enumerated", "local search")
    # memoryless tiger: listening forever is the best deterministic rule (the race's scales)
    assert listed == pytest.approx(-19.8022, abs=1e-3) and searched == pytest.approx(listed)
    oracle.main(["--starts", "2", "--budget", "30", "--problems", "tiger", "--local", "1"])
    (row,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| tiger")]
    assert row.endswith("| 0.990 (-19.8, enumerated) |")  # no FSC-2 rule beats listening


@pytest.mark.parametrize("name", ["tiger", "cheese"])
def test_oracle_used_rules_are_the_rules_sampled_episodes_reach(name: str) -> None:
    from scarce.envs.registry import model_of
    from scarce.exact import trial_horizon
    from scarce.planning import deterministic_table

    oracle = _oracle_script()
    env = scarce.make(name)
    model = model_of(env)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(1)
    choice = rng.integers(0, policy.n_choices, size=(policy.n_memory, policy.n_obs))
    table = deterministic_table(policy, choice)
    used = oracle.used_rules(model, table, trial_horizon(model))
    theta = policy.params(table)
    seen = np.zeros_like(used)
    for _ in range(300):
        ep = scarce.sample(env, policy, theta, rng)
        seen[ep.memories[:-1], ep.observations] = True
    assert np.array_equal(seen, used)


def test_exact_gradient_adam_climbs_where_the_estimated_gradient_does_not_yet() -> None:
    # the diagnosis behind pdwis-dr: with the exact gradient the learner's Adam steps
    # reach the FSC-2 optimum on loadunload within 50 steps, from a start near uniform
    quality = _script("gradient_quality")
    curve = quality.exact_adam("loadunload", np.random.default_rng(0), 50)
    assert curve.shape == (50,)
    assert abs(curve[0]) < 0.1  # near uniform: score 0
    assert curve[-1] > 0.95


def test_every_estimated_gradient_points_at_the_exact_one_on_many_trials() -> None:
    # 1000 trials of random FSC-2s on tiger: the per-decision gradients (with and without
    # the control variate) are consistent, so they near the exact gradient's direction
    # (cosine > 0.9) and value (within 3 %), far closer than on 10 trials
    quality = _script("gradient_quality")
    few = quality.gradient_direction("tiger", np.random.default_rng(3), 1, 10)
    many = quality.gradient_direction("tiger", np.random.default_rng(3), 1, 1000)
    assert set(many.cosine) == {"pdwis", "pdwis-floor", "pdwis-dr"}
    for name, cos in many.cosine.items():
        assert cos > 0.9, (name, cos)
        assert many.rmse[name] < 0.03 * abs(many.exact), (name, many.rmse[name])
        assert many.rmse[name] < 0.5 * few.rmse[name], (name, many.rmse[name], few.rmse[name])


def test_fresh_trials_of_theta_star_give_a_truer_gradient_than_few_stored_ones() -> None:
    # the diagnosis of the learner's plateau: its stored trials' weights degenerate along a
    # trial (ESS falls with the step), so 300 fresh trials of θ* point nearer the exact
    # gradient than the 10 trials the learner gathered on its way there
    quality = _script("gradient_quality")
    out = quality.path_against_fresh("tiger", 0, 10)
    assert len(out.fresh) == len(quality.FRESH) and len(out.ess) == len(quality.ESS_STEPS)
    assert out.fresh[-1] > 0.8, out
    assert out.fresh[-1] > out.learner, out
    assert 1.0 <= out.ess[-1] <= out.ess[0] <= 10.0, out


def test_model_pilot_climbs_the_fitted_models_gradient() -> None:
    # the pilot's loop (its EM is scarce.fit_model, tested in test_fitting): a curve of exact
    # values of the true model, one per trial, that moves
    pilot = _script("model_pilot")
    curve = pilot.run("tiger", 0, 4, 3)
    assert curve.shape == (4,) and np.all(np.isfinite(curve))
    assert len(np.unique(curve)) == 4


def test_control_screen_runs_each_control_and_refuses_an_unknown_one() -> None:
    screen = _script("control_screen")
    runs = {c: screen.run("tiger", c, 0, 3) for c in ("table", "model:3", "true:0.5")}
    for curve, seconds in runs.values():
        assert curve.shape == (3,) and np.all(np.isfinite(curve)) and seconds > 0
    assert not np.array_equal(runs["table"][0], runs["true:0.5"][0])  # the control acts
    with pytest.raises(SystemExit, match="unknown control 'oracle'"):
        screen.run("tiger", "oracle", 0, 3)


def test_learn_speed_times_the_defaults_on_a_named_problem(
    capsys: pytest.CaptureFixture[str],
) -> None:
    _script("learn_speed").main(
        ["--problem", "tiger", "--samples", "4", "--seeds", "0,1", "--only", "defaults"]
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all("learn tiger FSC-2, defaults, 4 trials" in x for x in lines)
    assert "seed 1:" in lines[1] and "s CPU; exact value of θ* = -" in lines[1]


def test_exact_climb_from_learns_own_first_theta_starts_where_learn_starts() -> None:
    # the pilot behind the stall restarts: the climb begins at learn's first θ* on the
    # tuning seed's stream (its first score is that θ*'s), with learn's step, and climbs
    quality = _script("gradient_quality")
    env = scarce.make("4x3")
    model = scarce.envs.registry.model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    first = scarce.LearnConfig().first_theta(
        policy, np.random.default_rng(np.random.SeedSequence(3, spawn_key=(7,)))
    )
    value = scarce.planning.exact_value_and_gradient(
        model, policy, first, quality.trial_horizon(model)
    )[0]
    lo, hi = quality._scale("4x3")
    curve = quality.learn_start_curve("4x3", 3, 12)
    assert curve.shape == (12,) and curve[0] == pytest.approx((value - lo) / (hi - lo))
    assert curve[-1] > curve[0] + 0.1


def test_basins_of_the_exact_climb_show_4x3s_local_optima_and_cheeses_single_basin() -> None:
    # the pilot behind the diagnosis of 4x3 (and paint): with the exact gradient and learn's
    # step, two of three of these starts end on a local optimum at 0.83, short of 0.9, while
    # cheese's starts all pass 0.9 within 60 steps; the first step at 0.9 is counted from 1
    quality = _script("gradient_quality")
    four = quality.basins("4x3", 0.3, 3, 120)
    assert four.final.shape == four.first.shape == (3,)
    assert np.sum(four.final < 0.9) == 2 and np.all(four.final[four.final < 0.9] > 0.8)
    assert np.all(four.first[four.final < 0.9] == -1)
    cheese = quality.basins("cheese", 0.3, 2, 60)
    assert np.all(cheese.final > 0.9) and np.all((cheese.first > 1) & (cheese.first <= 60))
    short = quality.basins("cheese", 0.3, 2, 10)  # the same draws, 10 steps: not there yet
    assert np.all(short.first == -1) and np.all(short.final < cheese.final)


def test_the_race_caches_ppo_curves_by_their_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import argparse
    from types import SimpleNamespace

    from scarce.experiments import baselines

    module = benchmark_script("race")
    calls: list[dict[str, object]] = []

    def curve(env: str, **settings: object) -> list[baselines.PPOPoint]:
        calls.append({"env": env, **settings})
        return [baselines.PPOPoint(10, -50.0, 1.0)]

    monkeypatch.setattr(baselines, "recurrent_ppo_curve", curve)
    problems = (SimpleNamespace(env="tiger"),)
    for lr in (None, 1e-3):
        args = argparse.Namespace(
            out=tmp_path,
            ppo_seeds=1,
            base_seed=1,
            ppo_episodes=10,
            ppo_every=10,
            jobs=1,
            ppo_lr=lr,
        )
        for _ in range(2):  # the second time from the cache
            assert module.run_ppo(problems, args) == {"tiger": [[[10, -50.0]]]}
    settings = {"seed": 1000, "episodes": 10, "every": 10}
    # sb3's learning rate unless given: the key of the curves cached before --ppo-lr existed
    assert calls == [
        {"env": "tiger", **settings},
        {"env": "tiger", **settings, "learning_rate": 1e-3},
    ]
    names = sorted(p.name for p in (tmp_path / "ppo").iterdir())
    keys = {baselines.ppo_fingerprint(env_name="tiger", **settings)}
    keys.add(baselines.ppo_fingerprint(env_name="tiger", **settings, learning_rate=1e-3))
    assert names == sorted(f"tiger-1000-10-{key}.json" for key in keys)


def test_the_ppo_figure_scores_each_baseline_against_the_learner(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    module = benchmark_script("race_ppo_figure")
    scales = {"p": {"uniform": 0.0, "optimum": 10.0}, "q": {"uniform": -5.0, "optimum": 5.0}}
    lines = [
        {"problem": "p", "config": "c+crn", "mean_curve": [0.1, 0.5, 0.9]},
        {"problem": "q", "config": "c+crn", "mean_curve": [0.0, 0.2]},
        {"problem": "q", "config": "other", "mean_curve": [0.3, 0.3]},
    ]
    curves = {"p": [[[50, 2.0], [100, 6.0]]], "q": [[[50, -5.0], [100, 0.0]]]}
    for name, ppo in (("race", curves), ("fast", {"p": [[[50, 9.0], [100, 9.5]]]})):
        (tmp_path / name).mkdir()
        doc = {"scales": scales, "lines": lines, "ppo": ppo}
        (tmp_path / name / "race.json").write_text(json.dumps(doc))
    argv = ["--race", str(tmp_path / "race"), "--config", "c", "--out", str(tmp_path / "f.png")]
    argv += ["--ppo", f"lr 3e-4={tmp_path / 'race'}", "--ppo", f"lr 1e-3={tmp_path / 'fast'}"]
    out = module.main(argv)
    assert out.stat().st_size > 10_000
    with pytest.raises(SystemExit):  # a configuration the race does not hold
        module.main([*argv, "--config", "nope"])
    with pytest.raises(SystemExit):  # a PPO folder without its label
        module.main([*argv, "--ppo", str(tmp_path / "race")])
    capsys.readouterr()
    with pytest.raises(SystemExit):
        module.main([*argv, "--long", str(tmp_path / "missing")])
    assert "missing/race.json does not exist" in capsys.readouterr().err


def test_the_ppo_figure_needs_a_problem_with_a_scale(tmp_path: Path) -> None:
    from scarce.experiments.plots import plot_race_ppo

    with pytest.raises(ValueError, match="no problem has both"):
        plot_race_ppo(tmp_path / "f.png", {"p": [np.zeros(3)]}, {}, {"q": (0.0, 1.0)})


def _ppo_run(*points: tuple[int, float]) -> list[tuple[int, float]]:
    return list(points)


def test_the_third_of_ppo_check_reads_each_race_between_its_checkpoints() -> None:
    from scarce.experiments.race import ppo_third

    scale = Scale(uniform=-1.0, optimum=3.0)  # value = -1 + 4 score
    curve = np.full(10, 0.375)  # value 0.5 after every trial
    # two seeds whose mean first reaches 0.5 at 20 episodes: in (10, 20]
    slow = {
        "p": [_ppo_run((10, 0.0), (20, 0.4), (30, 1.0)), _ppo_run((10, 0.2), (20, 0.6), (30, 0.8))]
    }
    check = ppo_third("p", curve, scale, [slow], trials=(2, 5, 8))
    assert check.values == pytest.approx((0.5, 0.5, 0.5))
    assert check.reached == (((10, 20), (10, 20), (10, 20)),)
    # 3n = 6: PPO needs more than 10; 3n = 15 lies in (10, 20]; 3n = 24 > 20
    assert check.verdicts == ("holds", "undecided", "fails")
    # a value PPO never reaches within its 30 episodes holds only where 30 >= 3n
    high = ppo_third("p", np.full(12, 0.9), scale, [slow], trials=(10, 11))
    assert high.reached == (((30, None), (30, None)),) and high.verdicts == ("holds", "undecided")
    # against two races the faster one decides: it reaches 0.5 within the first 5 episodes
    fast = {"p": [_ppo_run((5, 0.6), (10, 0.7))]}
    both = ppo_third("p", curve, scale, [slow, fast], trials=(1, 2))
    assert both.reached[1] == ((0, 5), (0, 5))
    assert both.verdicts == ("undecided", "fails")  # 3n = 3 in (0, 5]; 3n = 6 > 5


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"curve": np.zeros((2, 2))}, r"curve must be a non-empty \(T,\) mean score curve"),
        ({"trials": (0,)}, r"trials must lie in 1 \.\. 4 \(the curve's length\), got \(0,\)"),
        ({"trials": (5,)}, r"trials must lie in 1 \.\. 4"),
        ({"races": []}, "every PPO race needs curves of 'p'"),
        ({"races": [{"q": [[(1, 0.0)]]}]}, "every PPO race needs curves of 'p'"),
        (
            {"races": [{"p": [[(1, 0.0)], [(2, 0.0)]]}]},
            "the PPO seeds' curves must share their checkpoints",
        ),
    ],
)
def test_the_third_of_ppo_check_refuses_bad_input(args: dict[str, object], message: str) -> None:
    from scarce.experiments.race import ppo_third

    call: dict[str, object] = {
        "problem": "p",
        "curve": np.zeros(4),
        "scale": Scale(0.0, 1.0),
        "races": [{"p": [[(1, 0.0)]]}],
        "trials": (1,),
        **args,
    }
    with pytest.raises(ValueError, match=message):
        ppo_third(**call)  # type: ignore[arg-type]


def test_the_third_of_ppo_table_gives_episodes_and_verdicts() -> None:
    from scarce.experiments.race import PPOThird, ppo_third_table

    rows = [
        PPOThird("p", (33, 100), (-1.5, 2.0), (((50, 100), (300, None)),), ("undecided", "holds")),
        PPOThird("q", (33, 100), (1.0, 2.0), (((100, 150), (300, None)),), ("holds", "holds")),
    ]
    table = ppo_third_table(rows, ["PPO"]).splitlines()
    assert table[0] == (
        "| problem | learner's value after 33 / 100 trials | PPO: episodes to each "
        "| at most a third of the faster PPO's episodes (33 / 100 trials) |"
    )
    assert table[2] == "| p | −1.5 / 2 | 50–100 / > 300 | 33: undecided, 100: holds |"
    assert table[3] == "| q | 1 / 2 | 100–150 / > 300 | holds |"
    with pytest.raises(ValueError, match="one race per label"):
        ppo_third_table(rows, ["PPO", "other"])
    with pytest.raises(ValueError, match="no checks to tabulate"):
        ppo_third_table([], ["PPO"])


def test_merged_ppo_runs_take_the_union_of_checkpoints_and_refuse_other_seeds() -> None:
    from scarce.experiments.race import merge_ppo_curves

    coarse = {"p": [_ppo_run((50, 1.0), (100, 2.0))]}
    fine = {"p": [_ppo_run((10, 0.1), (50, 1.0), (60, 1.2))]}
    merged = merge_ppo_curves(coarse, fine)
    assert merged == {"p": [[(10, 0.1), (50, 1.0), (60, 1.2), (100, 2.0)]]}
    with pytest.raises(
        ValueError, match=r"p: the runs disagree at 50 episodes \(1.0 against 1.5\)"
    ):
        merge_ppo_curves(coarse, {"p": [_ppo_run((50, 1.5))]})
    with pytest.raises(ValueError, match="different numbers of seeds"):
        merge_ppo_curves(coarse, {"p": [_ppo_run((10, 0.1)), _ppo_run((10, 0.2))]})
