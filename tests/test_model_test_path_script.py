"""benchmarks/model_test_path.py: recording the tested steps leaves the run as it was."""

from __future__ import annotations

import numpy as np
import pytest

import scarce
from tests.helpers import benchmark_script


def test_the_recorded_run_is_learns_own(capsys: pytest.CaptureFixture[str]) -> None:
    script = benchmark_script("model_test_path")
    steps, final = script.path("tiger", 0, 6, None)
    assert [s.trials for s in steps] == list(range(1, 7))  # one tested step per trial
    assert all(s.share in (0.0, 0.5, 1.0) for s in steps)
    cosines = np.array([(s.cos_model, s.cos_estimate) for s in steps])
    assert np.all(np.abs(cosines[np.isfinite(cosines)]) <= 1.0 + 1e-12)
    # the same run without the recording: learn's defaults, the tuning seed's stream
    env = scarce.make("tiger")
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(7,)))
    plain = scarce.learn(env, policy, 6, exact_every=6, seed=rng)
    assert plain.exact_value == pytest.approx(final, abs=1e-12)
    script.main(["--problems", "tiger", "--seeds", "0", "--trials", "6"])
    out = capsys.readouterr().out
    assert out.count("| tiger | 0 |") == 1  # one phase, trials 1-6
