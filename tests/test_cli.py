from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import scarce
from scarce.cli import app

runner = CliRunner()


def test_envs_lists_builtins() -> None:
    result = runner.invoke(app, ["envs", "--json"])
    assert result.exit_code == 0
    names = {row["name"] for row in json.loads(result.stdout)}
    assert {"bandit-ht", "bandit-hf", "load-unload"} <= names


def test_learn_json_has_the_documented_keys_and_nothing_else_on_stdout(tmp_path: Path) -> None:
    save = tmp_path / "policy.json"
    result = runner.invoke(
        app,
        [
            "learn",
            "load-unload",
            "--samples",
            "4",
            "--horizon",
            "20",
            "--json",
            "--save",
            str(save),
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    for key in (
        "env",
        "policy",
        "algorithm",
        "samples",
        "seed",
        "estimate",
        "exact_value",
        "ess",
        "theta",
        "seconds",
    ):
        assert key in doc
    assert doc["policy"] == "fsc:2" and doc["samples"] == 4 and len(doc["theta"]) == 40
    assert doc["window"] == 0  # the default: every decision

    from scarce.policy_io import load_policy

    saved = load_policy(save)
    assert saved.policy.n_memory == 2 and saved.theta.tolist() == doc["theta"]


def test_learn_window_option_reaches_the_config() -> None:
    args = ["learn", "tiger", "--samples", "3", "--horizon", "8", "--json"]
    result = runner.invoke(app, [*args, "--window", "3"])
    assert result.exit_code == 0, result.output
    windowed = json.loads(result.stdout)
    assert windowed["window"] == 3
    full = json.loads(runner.invoke(app, args).stdout)
    assert full["theta"] != windowed["theta"]
    bad = runner.invoke(app, [*args, "--window", "3", "--estimator", "wis"])
    assert bad.exit_code != 0 and "needs a per-decision estimator" in " ".join(bad.output.split())


def test_learn_control_option_reaches_the_config() -> None:
    args = ["learn", "tiger", "--samples", "3", "--horizon", "8", "--json"]
    result = runner.invoke(app, [*args, "--control", "model", "--model-states", "3"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["control"] == "model" and doc["estimator"] == "pdwis-dr"
    assert json.loads(runner.invoke(app, args).stdout)["control"] == "model"  # the default
    table = json.loads(runner.invoke(app, [*args, "--control", "table"]).stdout)
    assert table["control"] == "table" and table["theta"] != doc["theta"]
    warm = runner.invoke(app, [*args, "--model-states", "3", "--model-restarts", "0"])
    assert json.loads(warm.stdout)["theta"] != doc["theta"]  # the option reaches the fit
    blend = runner.invoke(app, [*args, "--model-states", "3", "--model-gradient", "0.9"])
    assert blend.exit_code == 0, blend.output
    assert json.loads(blend.stdout)["theta"] != doc["theta"]  # and reaches the steps
    noisy = runner.invoke(app, [*args, "--model-states", "3", "--snr", "3"])
    assert noisy.exit_code == 0, noisy.output
    assert json.loads(noisy.stdout)["theta"] != doc["theta"]  # --snr reaches the steps
    untested = runner.invoke(app, [*args, "--model-states", "3", "--model-test", "0"])
    assert untested.exit_code == 0, untested.output
    assert json.loads(untested.stdout)["theta"] != doc["theta"]  # --model-test reaches the steps
    strict = [*args, "--model-states", "3", "--model-test", "50"]  # a test nothing passes
    unaided = runner.invoke(app, [*strict, "--model-fallback", "0"])
    aided = runner.invoke(app, [*strict, "--model-fallback", "100"])
    assert unaided.exit_code == 0 and aided.exit_code == 0, unaided.output + aided.output
    # --model-fallback reaches the steps: the model's step all the same where the test fails
    assert json.loads(aided.stdout)["theta"] != json.loads(unaided.stdout)["theta"]
    drawn = runner.invoke(app, [*args, "--model-states", "3", "--noise-draws", "2"])
    assert drawn.exit_code == 0, drawn.output
    assert json.loads(drawn.stdout)["theta"] != doc["theta"]  # --noise-draws reaches the test
    memory = runner.invoke(app, [*args, "--beta2", "0.5"])
    assert memory.exit_code == 0 and json.loads(memory.stdout)["theta"] != doc["theta"]
    soft = runner.invoke(app, [*args, "--model-states", "3", "--init-scale", "1"])
    assert soft.exit_code == 0 and json.loads(soft.stdout)["theta"] != doc["theta"]
    flat = runner.invoke(app, [*args, "--init-scale", "0"])
    assert flat.exit_code != 0 and "init_scale must be a positive" in " ".join(flat.output.split())
    off = runner.invoke(app, [*args, "--estimator", "pdwis", "--snr", "3"])
    assert off.exit_code != 0 and "snr=3.0 weighs" in " ".join(off.output.split())
    mixed = runner.invoke(app, [*args, "--control", "table", "--model-gradient", "0.5"])
    assert mixed.exit_code != 0 and "model_gradient=0.5 blends" in " ".join(mixed.output.split())
    bad = runner.invoke(app, [*args, "--control", "model", "--estimator", "pdwis"])
    assert bad.exit_code != 0 and "control='model' is pdwis-dr's" in " ".join(bad.output.split())


def test_learn_reinforce_runs() -> None:
    result = runner.invoke(
        app,
        [
            "learn",
            "load-unload",
            "--samples",
            "3",
            "--algorithm",
            "reinforce",
            "--json",
            "--policy",
            "reactive",
        ],
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["algorithm"] == "reinforce"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["learn", "nope"], "unknown environment 'nope'; known environments: 4x3, 4x4, bandit-hf"),
        (["learn", "load-unload", "--policy", "lstm"], "unknown policy 'lstm'"),
        (["learn", "load-unload", "--p-star", "1.5"], "--p-star must be in [0, 1], got 1.5"),
        (["learn", "load-unload", "--samples", "0"], "--samples must be >= 1 (or 0 with --data"),
        (["learn", "load-unload", "--estimator", "xx"], "--estimator must be one of is, wis"),
        (["learn", "load-unload", "--algorithm", "ppo"], "--algorithm must be one of proxy"),
        (["reproduce", "load-unload", "--restarts", "-1"], "--restarts must be >= 0, got -1"),
        (["reproduce", "load-unload", "--tol", "0"], "--tol must be in (0, 1), got 0.0"),
        (["reproduce", "bandit", "--p-star-grid", "0,2"], "--p-star-grid values must lie in"),
        (["reproduce", "bandit", "--runs", "0"], "--runs must be >= 1, got 0"),
        (
            ["bound", "--horizon", "3", "--epsilon", "0", "--delta", "0.1"],
            "epsilon must be a finite number > 0",
        ),
        (
            ["bound", "--horizon", "3", "--epsilon", "0.1", "--delta", "2"],
            "delta must be in (0, 1)",
        ),
    ],
)
def test_bad_input_exits_nonzero_without_traceback(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert message in text
    assert "Traceback" not in result.output


def test_bound_json_and_plot(tmp_path: Path) -> None:
    png = tmp_path / "bounds.png"
    result = runner.invoke(
        app,
        [
            "bound",
            "--horizon",
            "5",
            "--epsilon",
            "0.1",
            "--delta",
            "0.05",
            "--json",
            "--plot",
            str(png),
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert {"likelihood_ratio", "reusable_trajectories", "wis_pac_samples"} <= set(doc)
    assert doc["wis_pac_delta"] <= 0.05
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("experiment", "args"),
    [
        ("load-unload", ["--runs", "1", "--samples", "4"]),
        ("bandit", ["--runs", "2", "--samples", "10", "--p-star-grid", "0,1"]),
    ],
)
def test_reproduce_quick_writes_every_file(
    tmp_path: Path, experiment: str, args: list[str]
) -> None:
    out = tmp_path / experiment
    result = runner.invoke(
        app,
        [
            "reproduce",
            experiment,
            "--quick",
            "--jobs",
            "1",
            "--backend",
            "serial",
            "--out",
            str(out),
            *args,
        ],
    )
    assert result.exit_code == 0, result.output
    header = (out / "results.csv").read_text().splitlines()[0]
    assert header == "problem,series,p_star,run,n,value"
    assert (out / "summary.csv").read_text().startswith("problem,series,p_star,n,runs,mean,se")
    info = json.loads((out / "summary.json").read_text())
    assert info["runs"] == int(args[1])
    machine = info["machine"]  # None where /proc/stat is missing
    assert machine is None or (
        machine["busy_cpu_seconds"] >= 0 and 0 <= machine["steal_share"] <= 1
    )
    assert (out / f"{experiment}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_learn_warns_when_the_estimate_rests_on_one_trajectory() -> None:
    # the paper's full-history learner ends on one lucky trial
    paper = ["--algorithm", "proxy", "--estimator", "wis", "--gate", "0"]
    noisy = CliRunner().invoke(
        app, ["learn", "tiger", "--policy", "fsc:2", "--samples", "50", "--json", *paper]
    )
    assert noisy.exit_code == 0, noisy.output
    doc = json.loads(noisy.stdout)
    assert doc["ess"] < 5 and len(doc["warnings"]) == 1 and "--lcb" in doc["warnings"][0]
    assert doc["estimate_se"] > 10  # the estimate says how little it knows
    calm = CliRunner().invoke(app, ["learn", "load-unload", "--json"])
    assert calm.exit_code == 0, calm.output
    assert json.loads(calm.stdout)["warnings"] == []
    # the defaults (proxy-gradient, per-decision) take no --lcb: the advice says only what applies
    early = CliRunner().invoke(app, ["learn", "load-unload", "--samples", "3", "--json"])
    doc = json.loads(early.stdout)
    assert doc["explore"] is None and doc["estimator"] == "pdwis-dr"
    assert len(doc["warnings"]) == 1 and doc["warnings"][0].endswith("value; sample more")


def test_a_cold_kernel_cache_is_announced(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    cmd = [sys.executable, "-m", "scarce.cli", "learn", "load-unload", "--samples", "2", "--json"]
    cold = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    assert "compiling kernels (first run only" in cold.stderr
    warm = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    assert "compiling kernels" not in warm.stderr


def test_learn_stall_restarts_option_reaches_the_loop() -> None:
    # a 4x3 run that stalls by trial 20 (seed 6, the table control): the challenger's trials
    args = ["learn", "4x3", "--samples", "30", "--seed", "6", "--control", "table", "--json"]
    runs = [runner.invoke(app, [*args, "--stall-restarts", k]) for k in ("0", "2")]
    assert all(r.exit_code == 0 for r in runs), runs[0].output + runs[1].output
    assert json.loads(runs[0].stdout)["theta"] != json.loads(runs[1].stdout)["theta"]


#: A short load-unload run (8 trials of 12 steps, seed 1, one EM start), as the CLI and
#: as the library runs it (:func:`_short_library_run`).
_SHORT_RUN = ["learn", "load-unload", "--samples", "8", "--horizon", "12", "--seed", "1"]
_SHORT_RUN += ["--model-restarts", "1", "--json"]


def _short_library_run(**options: Any) -> scarce.LearnResult:
    env = scarce.make("load-unload", horizon=12)
    policy = scarce.FiniteStateController(5, 2, 2)
    return scarce.learn(env, policy, 8, seed=1, model_restarts=1, **options)


def test_learn_model_plans_option_gives_the_librarys_run() -> None:
    result = runner.invoke(app, [*_SHORT_RUN, "--model-plans", "6"])
    assert result.exit_code == 0, result.output
    same = _short_library_run(model_plans=(6,))
    other = _short_library_run()
    theta = json.loads(result.stdout)["theta"]
    assert np.allclose(theta, same.theta) and not np.allclose(theta, other.theta)
    none = runner.invoke(app, [*_SHORT_RUN, "--model-plans", "none"])
    assert np.allclose(json.loads(none.stdout)["theta"], other.theta)
    wider = runner.invoke(app, [*_SHORT_RUN, "--model-plans", "6", "--model-plan-restarts", "3"])
    assert wider.exit_code == 0, wider.output
    fit = _short_library_run(model_plans=(6,), model_plan_restarts=3)
    assert np.allclose(json.loads(wider.stdout)["theta"], fit.theta)
    plans = ["--model-plans", "6", "--model-plan-restarts", "3", "--model-plan-iter", "7"]
    longer = runner.invoke(app, [*_SHORT_RUN, *plans])
    assert longer.exit_code == 0, longer.output
    fit7 = _short_library_run(model_plans=(6,), model_plan_restarts=3, model_plan_iter=7)
    assert np.allclose(json.loads(longer.stdout)["theta"], fit7.theta)
    assert not np.allclose(fit7.theta, fit.theta)  # the plan's fit reaches the run


_PLANS_2 = {"model_plans": (5,), "model_plan_restarts": 2}


@pytest.mark.parametrize(
    ("args", "options", "baseline", "bad", "message"),
    [
        (["--model-lean", "0.5"], {"model_lean": 0.5}, {}, ["--model-lean", "1"],
         "model_lean must be in [0, 1)"),
        (["--model-history", "1"], {"model_history": 1}, {},
         ["--model-history", "1", "--model-lean", "0.5"], "model_history=1 starts EM"),
        # the plans' fits from the control's random starts, against the default's histories
        (["--model-plans", "5", "--model-plan-restarts", "2", "--model-plan-history", "0"],
         {**_PLANS_2, "model_plan_history": 0}, _PLANS_2, ["--model-plan-history=-1"],
         "model_plan_history must be an int >= 0"),
    ],
)  # fmt: skip
def test_learn_em_start_options_give_the_librarys_run(
    args: list[str],
    options: dict[str, Any],
    baseline: dict[str, Any],
    bad: list[str],
    message: str,
) -> None:
    # each option of EM's starts gives the library's run with it, not the run without it,
    # and a bad value is refused with the library's message
    result = runner.invoke(app, [*_SHORT_RUN, *args])
    assert result.exit_code == 0, result.output
    theta = json.loads(result.stdout)["theta"]
    assert np.allclose(theta, _short_library_run(**options).theta)
    assert not np.allclose(theta, _short_library_run(**baseline).theta)
    refused = runner.invoke(app, [*_SHORT_RUN, *bad])
    assert refused.exit_code != 0 and message in refused.output


def test_learn_trial_seed_option_gives_the_librarys_run() -> None:
    args = ["learn", "tiger", "--samples", "4", "--control", "table", "--json"]
    result = runner.invoke(app, [*args, "--trial-seed", "3"])
    assert result.exit_code == 0, result.output
    env = scarce.make("tiger")
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)  # type: ignore[attr-defined]
    same = scarce.learn(env, policy, 4, seed=0, control="table", trial_seed=3)
    other = scarce.learn(env, policy, 4, seed=0, control="table")
    theta = json.loads(result.stdout)["theta"]
    assert np.allclose(theta, same.theta) and not np.allclose(theta, other.theta)


def test_bad_options_fail_before_any_trial_with_command_line_names() -> None:
    for args, message in (
        (["--lr", "-1"], "lr must be > 0, got -1.0"),
        (["--restarts", "-1"], "restarts must be a non-negative integer"),
        (["--stall-restarts", "-1"], "stall_restarts must be a non-negative integer, got -1"),
        (
            ["--algorithm", "proxy", "--stall-restarts", "1"],
            "stall_restarts=1 restarts proxy-gradient's Adam climb",
        ),
        (
            ["--stall-judge", "mean"],
            "unknown stall_judge 'mean'; choose one of returns, estimate",
        ),
        (["--trial-seed", "-1"], "trial_seed must be None or an integer >= 0"),
        (
            ["--model-plans", "25;40"],
            "--model-plans must be comma-separated trial counts such as 25,40,60 (or none), "
            "got '25;40'",
        ),
        (
            ["--model-plans", "0"],
            "model_plans must hold positive integers (the trial count at which to plan), got 0",
        ),
        (
            ["--control", "table", "--model-plans", "5"],
            "model_plans=(5,) plans in the fitted model of proxy-gradient's control variate",
        ),
        (
            ["--control", "table", "--model-plan-restarts", "2"],
            "model_plan_restarts=2 fits the model that proxy-gradient's plans are made in",
        ),
        (["--horizon", "0"], "--horizon must be a positive integer, got 0"),
        (["--save", "no/such/folder/p.json"], "the folder no/such/folder does not exist"),
    ):
        result = CliRunner().invoke(app, ["learn", "load-unload", *args])
        assert result.exit_code == 2, args
        text = " ".join(result.output.split())
        assert message in text and "trials" not in text, (args, text)


def test_flags_show_no_type_in_help() -> None:
    result = CliRunner().invoke(app, ["learn", "--help"], env={"COLUMNS": "150"})
    line = next(ln for ln in result.output.splitlines() if "--json" in ln)
    assert "<bool>" not in line and "Print one JSON object" in line
