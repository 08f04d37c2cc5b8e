"""The durable trial log: resume after a crash with no trial lost or duplicated (issue 17)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController
from scarce.learning import Learner
from scarce.learning.storage import TrialLog, TruncatedLogWarning, read_events
from tests.helpers import run_readme_console

CONFIGS: list[dict[str, Any]] = [
    {},
    {"algorithm": "proxy"},
    {"algorithm": "proxy", "explore": "uniform", "p_star": 0.5},
    {"algorithm": "proxy", "estimator": "pdwis", "gate": 1.0},
    {"algorithm": "reinforce"},
    {"algorithm": "proxy-gradient", "estimator": "pdwis-floor", "lr": 0.1},
]


def _drive(learner: Learner, env: gym.Env[Any, Any], k: int, rng: np.random.Generator) -> None:
    for _ in range(k):
        s = learner.ask()
        learner.tell(s.id, scarce.sample(env, learner.policy, s.theta, rng))


@pytest.mark.parametrize(
    "options", CONFIGS, ids=lambda o: ",".join(map(str, o.values())) or "default"
)
def test_a_resumed_learner_continues_as_if_never_stopped(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController, options: dict
) -> None:
    whole = Learner(fsc2, seed=3, storage=tmp_path / "whole", **options)
    _drive(whole, short_env, 9, np.random.default_rng(5))
    env_rng = np.random.default_rng(5)
    first = Learner(fsc2, seed=3, storage=tmp_path / "cut", **options)
    _drive(first, short_env, 4, env_rng)
    first.ask()  # asked, never told: the process "dies" here
    again = Learner(fsc2, seed=3, storage=tmp_path / "cut", **options)
    assert len(again.resumed) == 4 and len(again.pending) == 1
    s = again.suggestion(again.pending[0])
    again.tell(s.id, scarce.sample(short_env, fsc2, s.theta, env_rng))
    _drive(again, short_env, 4, env_rng)
    assert np.array_equal(again.best().theta, whole.best().theta)
    assert again.best().estimate == whole.best().estimate
    cut = (tmp_path / "cut" / "trials.jsonl").read_bytes()
    assert cut == (tmp_path / "whole" / "trials.jsonl").read_bytes()


def test_learn_with_storage_resumes_to_the_same_records(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    plain = scarce.learn(short_env, fsc2, 12, seed=2)
    scarce.learn(short_env, fsc2, 5, seed=2, storage=tmp_path)
    resumed = scarce.learn(short_env, fsc2, 12, seed=2, storage=tmp_path)
    assert len(resumed.records) == 12
    for a, b in zip(plain.records, resumed.records, strict=True):
        assert np.array_equal(a.theta, b.theta) and a.ret == b.ret
        assert np.array_equal(a.theta_star, b.theta_star) and a.estimate == b.estimate
    assert resumed.exact_value == plain.exact_value
    with pytest.raises(ValueError, match="already holds 12 trials, more than the 6"):
        scarce.learn(short_env, fsc2, 6, seed=2, storage=tmp_path)


def test_a_run_with_trial_seed_resumes_to_the_same_trials(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    plain = scarce.learn(short_env, fsc2, 9, seed=2, trial_seed=5)
    scarce.learn(short_env, fsc2, 4, seed=2, trial_seed=5, storage=tmp_path)
    with pytest.raises(ValueError, match=r"another config trial_seed=5 \(now 6\)"):
        scarce.learn(short_env, fsc2, 9, seed=2, trial_seed=6, storage=tmp_path)
    resumed = scarce.learn(short_env, fsc2, 9, seed=2, trial_seed=5, storage=tmp_path)
    assert [r.ret for r in resumed.records] == [r.ret for r in plain.records]
    assert np.array_equal(resumed.theta, plain.theta)


def test_a_run_stopped_in_a_planned_duel_resumes_to_the_same_trials(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    options: dict[str, Any] = {"seed": 1, "model_plans": (4,), "model_restarts": 1}
    plain = scarce.learn(short_env, fsc2, 10, **options)
    assert not plain.records[4].exploit  # the duel runs from trial 5
    scarce.learn(short_env, fsc2, 6, storage=tmp_path, **options)  # stopped in the duel
    with pytest.raises(ValueError, match=r"another config model_plans=\(4,\) \(now \(5,\)\)"):
        scarce.learn(short_env, fsc2, 10, storage=tmp_path, **{**options, "model_plans": (5,)})
    resumed = scarce.learn(short_env, fsc2, 10, storage=tmp_path, **options)
    assert [r.ret for r in resumed.records] == [r.ret for r in plain.records]
    assert np.array_equal(resumed.theta, plain.theta)


def test_a_torn_last_record_is_ignored_with_a_warning(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    scarce.learn(short_env, fsc2, 6, seed=1, storage=tmp_path / "whole")
    scarce.learn(short_env, fsc2, 3, seed=1, storage=tmp_path / "cut")
    log = tmp_path / "cut" / "trials.jsonl"
    intact = log.read_bytes()
    with open(log, "ab") as f:
        f.write(b'{"event":"ask","id":4,"theta":[0.1,')  # a crash mid-write
    with pytest.warns(TruncatedLogWarning, match="has no newline"):
        scarce.learn(short_env, fsc2, 6, seed=1, storage=tmp_path / "cut")
    assert log.read_bytes().startswith(intact)
    assert log.read_bytes() == (tmp_path / "whole" / "trials.jsonl").read_bytes()


def test_a_damaged_record_before_the_last_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "trials.jsonl"
    path.write_text('{"event":"ask","id":1}\nnot json\n{"event":"tell","id":1}\n')
    with pytest.raises(ValueError, match="line 2: damaged record"):
        read_events(path)
    path.write_text('{"event":"ask","id":1}\n{"event": "ask", "id"\n')
    with pytest.warns(TruncatedLogWarning, match="is not valid JSON"):
        events, good = read_events(path)
    assert len(events) == 1 and good == len('{"event":"ask","id":1}\n')


def test_a_study_refuses_other_settings(tmp_path: Path, fsc2: FiniteStateController) -> None:
    Learner(fsc2, seed=0, storage=tmp_path)
    with pytest.raises(ValueError, match=r"another config p_star=None \(now 0.3\)"):
        Learner(fsc2, seed=0, storage=tmp_path, p_star=0.3)
    with pytest.raises(ValueError, match="another seed"):
        Learner(fsc2, seed=1, storage=tmp_path)
    with pytest.raises(ValueError, match="another policy"):
        Learner(FiniteStateController(5, 2, 3), seed=0, storage=tmp_path)
    with pytest.raises(ValueError, match="configuration's routines"):
        Learner(fsc2, seed=0, storage=tmp_path / "b", optimize=scarce.FullOptimizer())
    with pytest.raises(FileNotFoundError, match="no study"):
        TrialLog(tmp_path / "none").read_meta()


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_kill_and_resume_the_cli_gives_the_uninterrupted_log(tmp_path: Path) -> None:
    """SIGKILL `scarce learn --out` at several points, rerun it, compare with one whole run."""
    args = [sys.executable, "-m", "scarce.cli", "learn", "load-unload", "--samples", "14"]
    args += ["--horizon", "20", "--seed", "4", "--json"]
    env = {**os.environ, "COLUMNS": "100"}
    whole = tmp_path / "whole"
    subprocess.run([*args, "--out", str(whole)], check=True, capture_output=True, env=env)
    n_events = len(_events(whole / "trials.jsonl"))
    assert n_events == 28
    cut = tmp_path / "cut"
    log = cut / "trials.jsonl"
    rng = np.random.default_rng(0)
    kills = 0
    for _ in range(4):
        done = len(_events(log)) if log.exists() else 0
        stop_at = done + int(rng.integers(1, 6))  # events to wait for before the kill
        proc = subprocess.Popen(
            [*args, "--out", str(cut)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            if log.exists() and log.read_bytes().count(b"\n") >= stop_at:
                proc.send_signal(signal.SIGKILL)
                kills += 1
                break
            time.sleep(0.002)
        proc.wait()
    assert kills >= 3
    result = subprocess.run([*args, "--out", str(cut)], capture_output=True, env=env, text=True)
    assert result.returncode == 0, result.stderr
    assert _events(log) == _events(whole / "trials.jsonl")
    final = json.loads(result.stdout)
    reference = subprocess.run([*args], check=True, capture_output=True, env=env, text=True)
    assert final["theta"] == json.loads(reference.stdout)["theta"]


def test_the_readme_study_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    outputs = run_readme_console("study-example")
    assert len(outputs) == 5
    assert outputs[1].strip().splitlines()[-1] == "1"
    assert (tmp_path / "study" / "suggestions" / "1.json").exists()
    events = _events(tmp_path / "study" / "trials.jsonl")
    assert [e["event"] for e in events] == ["ask", "tell"]
    assert "none" in outputs[4] and "±" in outputs[4]  # no suggestion left pending
    learner = Learner.open(tmp_path / "study")
    assert learner.best().n_trials == 1 and learner.metadata["env"] == "tiger"


def test_asked_ahead_and_told_out_of_order_survives_a_restart(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    def run(stop: bool) -> Learner:
        rng = np.random.default_rng(8)
        folder = tmp_path / ("cut" if stop else "whole")
        learner = Learner(fsc2, seed=6, storage=folder)
        a, b = learner.ask(), learner.ask()
        learner.tell(b.id, scarce.sample(short_env, fsc2, b.theta, rng))
        ep_a = scarce.sample(short_env, fsc2, a.theta, rng)
        if stop:  # the process dies with suggestion a still out
            learner = Learner(fsc2, seed=6, storage=folder)
            assert learner.pending == (a.id,)
        learner.tell(a.id, ep_a)
        learner.ask()
        return learner

    whole, cut = run(False), run(True)
    assert np.array_equal(whole.best().theta, cut.best().theta)
    assert (tmp_path / "cut" / "trials.jsonl").read_bytes() == (
        tmp_path / "whole" / "trials.jsonl"
    ).read_bytes()


def test_one_writer_at_a_time(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    runner = CliRunner()
    assert runner.invoke(app, ["new", str(tmp_path / "s"), "--env", "tiger"]).exit_code == 0
    with TrialLog(tmp_path / "s").locked():  # another process is driving the study
        result = runner.invoke(app, ["ask", str(tmp_path / "s")])
    assert result.exit_code == 2 and "in use by another process" in result.output
    assert runner.invoke(app, ["ask", str(tmp_path / "s")]).exit_code == 0


def study_without(
    path: Path,
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    *keys: str,
    init_scale: float | None = None,
) -> scarce.Learner:
    """A 3-trial study (``init_scale`` as given) whose stored config lacks ``keys`` (as one
    made before they existed), reopened."""
    scarce.learn(env, policy, 3, seed=2, storage=path, init_scale=init_scale)
    meta_path = path / "study.json"
    meta = json.loads(meta_path.read_text())
    for key in keys:
        del meta["config"][key]
    meta_path.write_text(json.dumps(meta))
    return scarce.Learner.open(path)


def test_a_study_stored_before_window_existed_resumes_with_every_decision(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    # an old study.json has no "window": it resumes with window 0 (what it ran with),
    # whatever the algorithm's default window is now
    again = study_without(tmp_path, short_env, fsc2, "window")
    assert again.config.window == 0 and again.data.window is None
    assert len(again.resumed) == 3


def test_a_study_stored_before_control_existed_resumes_with_the_table(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    # the default control is the fitted model now; a study made before ran with the table
    # (nor did it store the options that came after: the model's size, its test, the fallback,
    # the plans in it)
    keys = ("control", "model_states", "model_test", "model_fallback", "model_plans")
    again = study_without(tmp_path, short_env, fsc2, *keys, "model_plan_restarts")
    assert again.config.control == "table" and again.data.control == "table"
    assert again.config.model_plan_restarts == 0
    assert len(again.resumed) == 3


def test_a_study_stored_before_model_plan_history_existed_resumes_with_random_plan_fits(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    # the plans' fits start from the trials' histories by default now; a study made before
    # fitted them from the control's random starts (plan_history None), and resumes so
    again = study_without(tmp_path, short_env, fsc2, "model_plan_history")
    assert again.config.model_plan_history == 0
    assert isinstance(again.opt, scarce.StallRestart) and again.opt.plan_history is None
    fresh = scarce.Learner(fsc2, scarce.LearnConfig(), seed=0)
    assert isinstance(fresh.opt, scarce.StallRestart) and fresh.opt.plan_history == 2


def test_a_study_stored_before_model_restarts_existed_resumes_with_warm_refits(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    again = study_without(tmp_path, short_env, fsc2, "model_restarts")
    assert again.config.model_restarts == 0
    assert again.data.control == scarce.ModelControl(restarts=0)


@pytest.mark.parametrize(
    "keys", [("model_gradient",), ("snr",), ("model_test", "model_fallback"), ("model_fallback",)]
)
def test_a_study_stored_before_an_adam_option_existed_resumes_without_it(
    keys: tuple[str, ...], tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    # model_gradient 0: the estimate's gradient alone; snr 0: Adam's steps unweighted;
    # model_test 0: no test of the model's step (a study before it had no fallback either);
    # model_fallback 0: none taken untested
    again = study_without(tmp_path, short_env, fsc2, *keys)
    for key in keys:
        assert getattr(again.config, key) == 0.0
        step = again.opt.inner if isinstance(again.opt, scarce.StallRestart) else again.opt
        assert isinstance(step, scarce.AdamStep) and getattr(step, key) == 0.0


def test_a_study_stored_before_init_scale_existed_resumes_from_the_same_first_theta(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    # a study made before init_scale existed started from the draw itself (1)
    first = scarce.learn(short_env, fsc2, 3, seed=2, init_scale=1.0)
    again = study_without(tmp_path, short_env, fsc2, "init_scale", init_scale=1.0)
    assert again.config.init_scale == 1.0
    np.testing.assert_array_equal(again.theta_star, first.theta)
    assert not np.array_equal(scarce.learn(short_env, fsc2, 3, seed=2).theta, first.theta)


def test_a_study_with_a_model_control_resumes_with_it(
    tmp_path: Path, short_env: gym.Env[Any, Any], fsc2: FiniteStateController
) -> None:
    first = scarce.learn(short_env, fsc2, 3, seed=2, storage=tmp_path, control="model")
    again = scarce.Learner.open(tmp_path)
    assert again.config.control == "model" and isinstance(again.data.control, scarce.ModelControl)
    np.testing.assert_array_equal(again.theta_star, first.theta)


def test_new_study_with_a_window_keeps_it(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    runner = CliRunner()
    study = tmp_path / "s"
    result = runner.invoke(app, ["new", str(study), "--env", "tiger", "--window", "4"])
    assert result.exit_code == 0, result.output
    learner = scarce.Learner.open(study)
    assert learner.config.window == 4 and learner.data.window == 4
    bad = runner.invoke(app, ["new", str(tmp_path / "t"), "--env", "tiger", "--window", "-1"])
    assert bad.exit_code != 0 and "window must be a number of decisions" in bad.output
