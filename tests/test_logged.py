from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, Proxy
from scarce.logged import from_table, read_experience, write_experience
from scarce.policies.likelihood import encode, forward
from tests.helpers import run_readme_console


def logged_trials(
    n: int, seed: int, horizon: int = 20
) -> tuple[FiniteStateController, np.ndarray, scarce.Experience, np.ndarray]:
    """Trials of a behaviour FSC and the per-step probabilities a logger would record."""
    env = scarce.make("load-unload", horizon=horizon)
    policy = FiniteStateController(5, 2, 2, floor=0.3)
    rng = np.random.default_rng(seed)
    behaviour = policy.random_params(rng)
    exp = scarce.rollouts(env, policy, behaviour, n, rng)
    prefix = forward(policy, behaviour, encode(policy, exp), prefix=True).prefix
    assert prefix is not None
    step_lp = np.diff(np.concatenate([np.zeros((n, 1)), prefix], axis=1), axis=1)
    return policy, behaviour, exp, np.exp(step_lp)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_gives_identical_estimates(tmp_path: Path, suffix: str) -> None:
    policy, behaviour, exp, prob = logged_trials(40, seed=1)
    path = write_experience(exp, tmp_path / f"log{suffix}", action_prob=prob)
    back = read_experience(path)
    for key in ("observations", "actions", "rewards", "lengths", "returns"):
        np.testing.assert_array_equal(getattr(back.experience, key), getattr(exp, key))
    np.testing.assert_allclose(back.log_behaviour, np.log(prob), rtol=1e-15)
    target = policy.random_params(np.random.default_rng(2))
    from_logs = Proxy(policy)
    from_logs.extend_logged(back.experience, back.log_behaviour)
    direct = Proxy(policy)
    direct.extend(behaviour, exp)  # one behaviour policy: mixture = own density
    assert from_logs.value(target) == pytest.approx(direct.value(target), rel=1e-12)
    again = read_experience(write_experience(back, tmp_path / f"again{suffix}"))
    np.testing.assert_allclose(again.log_behaviour, back.log_behaviour, rtol=1e-15, atol=1e-15)


def test_logged_and_own_trials_combine() -> None:
    policy, _, exp, prob = logged_trials(30, seed=3)
    proxy = Proxy(policy, "pdwis")
    proxy.extend_logged(exp, np.log(prob))
    rng = np.random.default_rng(4)
    theta = policy.random_params(rng)
    more = scarce.rollouts(scarce.make("load-unload", horizon=25), policy, theta, 5, rng)
    proxy.extend(theta, more)
    assert len(proxy) == 35 and proxy.log_denominators_prefix.shape == (35, 25)
    assert np.isnan(proxy.behaviour_thetas[:30]).all()
    est = proxy.evaluate(policy.random_params(rng))
    assert np.isfinite(est.value) and np.all(np.isfinite(est.gradient))
    # the learn loop can start from logged trials
    result = scarce.learn(scarce.make("load-unload", horizon=20), policy, 2, seed=0, proxy=proxy)
    assert len(result.records) == 2


def table(**changes: object) -> dict[str, list[object]]:
    t: dict[str, list[object]] = {
        "episode": ["a", "a", "b"],
        "step": [0, 1, 0],
        "observation": [0, 1, 0],
        "action": [1, 1, 0],
        "reward": [0.0, 1.0, 0.0],
        "action_prob": [0.5, 0.5, 0.25],
    }
    t.update(changes)  # type: ignore[arg-type]
    return t


def test_from_table_builds_episodes() -> None:
    logged = scarce.from_table(table())
    assert logged.episode_ids == ("a", "b")
    np.testing.assert_array_equal(logged.experience.lengths, [2, 1])
    np.testing.assert_array_equal(logged.experience.returns, [1.0, 0.0])
    np.testing.assert_allclose(logged.log_behaviour[:, 0], np.log([0.5, 0.25]))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"action_prob": None}, r"lacks column\(s\) action_prob"),
        (
            {"action_prob": [0.5, 1.5, 0.2]},
            r"episode a, step 1: action_prob 1.5 is outside \(0, 1\]",
        ),
        (
            {"action_prob": [0.5, 0.5, 0.0]},
            r"episode b, step 0: action_prob 0.0 is outside \(0, 1\]",
        ),
        ({"step": [1, 0, 0]}, r"episode a, step 1: steps must run 0, 1, 2"),
        ({"observation": [0, -1, 0]}, r"episode a, step 1: negative observation -1"),
        ({"reward": [0.0, "x", 0.0]}, r"non-numeric value"),
    ],
)
def test_bad_tables(changes: dict[str, object], message: str) -> None:
    t = table(**changes)
    if changes.get("action_prob", 1) is None:
        del t["action_prob"]
    with pytest.raises(ValueError, match=message):
        from_table(t)


def test_symbols_beyond_the_policy_are_rejected_and_nothing_is_stored() -> None:
    logged = from_table(table(observation=[0, 7, 0]))
    proxy = Proxy(FiniteStateController(5, 2, 2))
    with pytest.raises(ValueError, match=r"episode 0, step 1: observation 7 is outside 0..4"):
        proxy.extend_logged(logged.experience, logged.log_behaviour)
    assert len(proxy) == 0


def test_cli_evaluate(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    policy, _, exp, prob = logged_trials(60, seed=5)
    data = write_experience(exp, tmp_path / "log.csv", action_prob=prob)
    target = policy.random_params(np.random.default_rng(6))
    saved = scarce.save_policy(tmp_path / "p.json", policy, target)
    result = CliRunner().invoke(
        app, ["evaluate", str(saved), "--data", str(data), "--bootstrap", "20", "--json"]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["episodes"] == 60 and doc["ci95"][0] <= doc["estimate"] <= doc["ci95"][1]


def test_bootstrap_intervals_cover_the_exact_value() -> None:
    # 20 data sets of 200 logged trials each; the 95% bootstrap interval of the
    # WIS estimate of another policy should contain its exact value in most.
    model = scarce.get_model("load-unload", horizon=20)
    covered = 0
    for seed in range(20):
        policy, _, exp, prob = logged_trials(200, seed=100 + seed)
        target = policy.random_params(np.random.default_rng(seed))
        truth = scarce.exact_value(model, policy.probabilities(target))
        rng = np.random.default_rng(seed)
        boots = []
        for _ in range(100):
            idx = rng.integers(0, 200, 200)
            proxy = Proxy(policy)
            proxy.extend_logged(exp.subset(idx), np.log(prob[idx]))
            boots.append(proxy.value(target))
        lo, hi = np.quantile(boots, [0.025, 0.975])
        covered += lo <= truth <= hi
    assert covered >= 15, covered


def test_cli_learn_offline_from_logs(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    _, _, exp, prob = logged_trials(50, seed=7)
    data = write_experience(exp, tmp_path / "log.parquet", action_prob=prob)
    args = [
        "learn",
        "load-unload",
        "--horizon",
        "20",
        "--floor",
        "0.3",
        "--data",
        str(data),
        "--json",
    ]
    offline = CliRunner().invoke(app, [*args, "--samples", "0"])
    assert offline.exit_code == 0, offline.output
    doc = json.loads(offline.stdout)
    assert doc["samples"] == 0 and doc["exact_value"] is not None
    assert doc["trials_used"] == 50  # offline learning says what it learned from
    assert "read 50 logged trials" in " ".join(offline.output.split())
    online = CliRunner().invoke(app, [*args, "--samples", "2"])
    assert online.exit_code == 0, online.output
    no_data = CliRunner().invoke(app, ["learn", "load-unload", "--samples", "0"])
    assert no_data.exit_code == 2 and "or 0 with --data" in " ".join(no_data.output.split())


def test_behavior_column_names_a_saved_policy(tmp_path: Path) -> None:
    from scarce.offpolicy import add_to_proxy

    policy, behaviour, exp, _ = logged_trials(20, seed=8)
    scarce.save_policy(tmp_path / "b.json", policy, behaviour)
    rows: dict[str, list[object]] = {
        c: [] for c in ("episode", "step", "observation", "action", "reward", "behavior")
    }
    for i in range(len(exp)):
        for t in range(int(exp.lengths[i])):
            for key, value in (
                ("episode", f"e{i}"),
                ("step", t),
                ("observation", exp.observations[i, t]),
                ("action", exp.actions[i, t]),
                ("reward", exp.rewards[i, t]),
                ("behavior", "b.json"),
            ):
                rows[key].append(value)
    logged = from_table(rows, base=tmp_path)
    assert logged.behaviour == ("b.json",) * 20
    proxy = Proxy(policy)
    add_to_proxy(proxy, logged)
    direct = Proxy(policy)
    direct.extend(behaviour, exp)
    target = policy.random_params(np.random.default_rng(9))
    assert proxy.value(target) == pytest.approx(direct.value(target), rel=1e-12)
    np.testing.assert_array_equal(proxy.behaviour_thetas, direct.behaviour_thetas)
    other = Proxy(FiniteStateController(5, 2, 3))
    with pytest.raises(ValueError, match=r"episode e0: behavior b.json is a 2-memory FSC"):
        add_to_proxy(other, logged)


def test_evaluate_refuses_a_bootstrap_over_one_effective_trial(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    policy, _, exp, prob = logged_trials(1, seed=5)
    data = write_experience(exp, tmp_path / "one.csv", action_prob=prob)
    saved = scarce.save_policy(tmp_path / "p.json", policy, policy.uniform_params())
    result = CliRunner().invoke(app, ["evaluate", str(saved), "--data", str(data), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["ess"] < 5 and doc["ci95"] is None and doc["bootstrap"] == 0
    assert any("no bootstrap interval" in w for w in doc["warnings"])
    assert "warning:" in result.output


def test_a_well_sampled_estimate_has_no_warning() -> None:
    policy, behaviour, exp, prob = logged_trials(200, seed=8)
    logged = scarce.from_table(
        {
            "episode": np.repeat(np.arange(200), exp.lengths),
            "step": np.concatenate([np.arange(k) for k in exp.lengths]),
            "observation": np.concatenate(
                [exp.observations[i, :k] for i, k in enumerate(exp.lengths)]
            ),
            "action": np.concatenate([exp.actions[i, :k] for i, k in enumerate(exp.lengths)]),
            "reward": np.concatenate([exp.rewards[i, :k] for i, k in enumerate(exp.lengths)]),
            "action_prob": np.concatenate([prob[i, :k] for i, k in enumerate(exp.lengths)]),
        }
    )
    est = scarce.evaluate_logged(policy, behaviour, logged, bootstrap=20)
    assert est.ess > 50 and est.warnings == () and est.ci95 is not None


def test_the_readme_logged_data_commands_run_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    outputs = run_readme_console("logged-data-example")
    assert len(outputs) == 6
    assert (tmp_path / "logs.csv").exists() and (tmp_path / "logs.policy.json").exists()
    assert "95% bootstrap interval" in outputs[3] and "±" in outputs[3]
    assert "read 200 logged trials" in " ".join(outputs[4].split())
