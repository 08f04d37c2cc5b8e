"""benchmarks/tuning.py: every row builds a valid learn configuration, and a tiny run works."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pytest

from tests.helpers import benchmark_script


def _tuning() -> ModuleType:
    return benchmark_script("tuning")


def test_a_tiny_tuning_run_prints_its_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tuning = _tuning()
    rows = (
        "proxy-gradient-dr-restarts,proxy-gradient-dr-snr3-lr.3-floor.5,proxy-gradient-dr-shrink1,"
        "proxy-gradient-dr-init.3-def.1,proxy-gradient-dr-init.3-streams2-20"
    )
    argv = ["--trials", "3", "--seeds", "1", "--jobs", "1", "--problems", "tiger"]
    tuning.main([*argv, "--configs", rows, "--cache", str(tmp_path)])
    out = capsys.readouterr().out
    assert out.count("| tiger |") == 5
    assert len(list(tmp_path.glob("tiger-0-3-*.json"))) == 5  # one cached run per row
    # the model-share row records its alphas, one per Adam step
    run = tuning.run("tiger", tuning.CONFIGS["proxy-gradient-dr-shrink1"], 0, 3, tmp_path)
    assert len(run["alphas"]) == 3 and all(0.0 <= a <= 1.0 for a in run["alphas"])
    with pytest.raises(SystemExit):
        tuning.main([*argv, "--configs", "no-such-row"])


def test_first_seed_runs_fresh_tuning_seeds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tuning = _tuning()
    argv = ["--trials", "2", "--seeds", "2", "--jobs", "1", "--problems", "tiger"]
    argv += ["--configs", "proxy-gradient-dr-restarts", "--cache", str(tmp_path)]
    tuning.main([*argv, "--first-seed", "5"])
    out = capsys.readouterr().out
    assert "k = 5..6" in out
    assert sorted(p.name.split("-")[1] for p in tmp_path.glob("tiger-*.json")) == ["5", "6"]
    with pytest.raises(SystemExit):
        tuning.main([*argv, "--first-seed", "-1"])
    assert "--first-seed must be >= 0, got -1" in capsys.readouterr().err


def test_the_soften_row_tries_a_softer_theta_only_after_k_alike_returns() -> None:
    from types import SimpleNamespace

    import numpy as np

    tuning = _tuning()
    theta = np.array([2.0, -4.0])
    inner = lambda policy, proxy, theta_star, i, rng: (theta_star + 1.0, True)  # noqa: E731
    soften = tuning._Soften(inner, 3, 0.5)
    rng = np.random.default_rng(0)

    def pick(returns: list[float]) -> tuple[np.ndarray, bool]:
        proxy = SimpleNamespace(experience=SimpleNamespace(returns=np.array(returns)))
        return soften(None, proxy, theta, 4, rng)  # type: ignore[no-any-return]

    got, exploit = pick([0.0, 5.0, 2.0, 2.0, 2.0])  # the last three alike
    np.testing.assert_allclose(got, 0.5 * theta)
    assert not exploit
    got, exploit = pick([0.0, 5.0, 2.0, 2.5, 2.0])  # they differ: inner's trial
    np.testing.assert_allclose(got, theta + 1.0)
    assert exploit
    got, _ = pick([2.0, 2.0])  # fewer than k trials: inner's
    np.testing.assert_allclose(got, theta + 1.0)


def test_stall_fields_reach_the_stall_restart_and_a_misspelt_one_is_refused() -> None:
    tuning = _tuning()
    row = tuning.CONFIGS["proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-s1"]
    assert row["stall_scale"] == 1.0 and row["stall_restarts"] == 2
    out = tuning._run("tiger", row, 0, 2)
    assert len(out["values"]) == 2
    with pytest.raises(AssertionError, match="StallRestart has no field 'scal'"):
        tuning._run("tiger", {**row, "stall_scal": 1.0}, 0, 2)


def test_paired_runs_meet_the_same_trial_noise_and_the_mean_table_pairs_seeds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import numpy as np

    tuning = _tuning()
    row = tuning.CONFIGS["proxy-gradient-dr-init.3-states12-test3-b2.9-fb1.5-sr2-go-ret"]
    paired = tuning.run("tiger", row, 0, 3, tmp_path, paired=True)
    plain = tuning.run("tiger", row, 0, 3, tmp_path)
    assert paired["values"] != plain["values"]  # other trial noise, another cache file
    assert len(list(tmp_path.glob("tiger-0-3-*.json"))) == 2
    assert tuning.paired_trial_seed(0) != tuning.paired_trial_seed(1)
    a = np.array([[0.5, 0.7, 0.9], [0.1, 0.3, 0.2]])  # (problems, seeds)
    b = a + np.array([[0.1, 0.0, 0.2], [0.1, 0.2, 0.0]])  # per seed +0.1 on average
    table = tuning.mean_table({"a": a, "b": b}, "a")
    assert "| a | 0.450 | — |" in table
    assert "| b | 0.550 | +0.100 ± 0.000 |" in table
    argv = ["--trials", "2", "--seeds", "2", "--jobs", "1", "--problems", "tiger", "--paired"]
    tuning.main([*argv, "--configs", "coord-pdwis,coord-wis", "--cache", str(tmp_path)])
    out = capsys.readouterr().out
    assert "trials paired" in out and "| coord-wis |" in out and "against coord-pdwis" in out
