"""Shared test fixtures: hand-built controllers for the built-in problems, and the
benchmark scripts as modules."""

from __future__ import annotations

import importlib.util
import itertools
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

import scarce
from scarce import FiniteStateController
from scarce.estimators import EstimatorName


def direction_controller() -> np.ndarray:
    """Deterministic 2-memory controller for load-unload: memory 0 = going right, 1 = left.

    Shape (M, O, A, M) = (2, 5, 2, 2); action 0 = left, 1 = right.
    """
    p = np.zeros((2, 5, 2, 2))
    for o in range(5):
        if o == 4:
            p[0, o, 0, 1] = 1.0  # at the right end: turn round
        else:
            p[0, o, 1, 0] = 1.0
        if o == 0:
            p[1, o, 1, 0] = 1.0  # at the left end: turn round
        else:
            p[1, o, 0, 1] = 1.0
    return p


def deterministic_reactive(n_obs: int, n_actions: int) -> list[np.ndarray]:
    """Every deterministic reactive policy as an (O, A) table."""
    out = []
    for choice in itertools.product(range(n_actions), repeat=n_obs):
        p = np.zeros((n_obs, n_actions))
        p[np.arange(n_obs), list(choice)] = 1.0
        out.append(p)
    return out


def known_model_proxy(
    env: gym.Env[Any, Any], policy: FiniteStateController, k: int, rng: np.random.Generator
) -> scarce.Proxy:
    """A ``pdwis-dr`` proxy whose control variate is ``env``'s true model, with ``k`` trials
    of random policies stored (:func:`add_random_trials`)."""
    model = scarce.envs.registry.model_of(env)
    assert model is not None
    proxy = scarce.Proxy(policy, estimator="pdwis-dr", control=scarce.ModelControl(model=model))
    add_random_trials(proxy, env, k, rng)
    return proxy


def add_random_trials(
    proxy: scarce.Proxy, env: gym.Env[Any, Any], k: int, rng: np.random.Generator
) -> None:
    """Store ``k`` trials of uniformly random policies of ``proxy.policy`` (one draw each)."""
    policy = proxy.policy
    for _ in range(k):
        theta = policy.random_params(rng)
        proxy.add(theta, scarce.sample(env, policy, theta, rng))


def run_readme_console(marker: str) -> list[str]:
    """Run the ``$ scarce ...`` lines of the README's console block after ``<!-- marker -->``
    in the current folder, in order; each must exit 0. Returns their outputs."""
    import shlex
    from pathlib import Path

    from typer.testing import CliRunner

    from scarce.cli import app

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split(f"<!-- {marker} -->", 1)[1].split("```console", 1)[1]
    lines = [ln for ln in block.split("```", 1)[0].splitlines() if ln.startswith("$ scarce ")]
    outputs = []
    for line in lines:
        result = CliRunner().invoke(app, shlex.split(line.split("#", 1)[0])[2:])
        assert result.exit_code == 0, f"{line}\n{result.output}"
        outputs.append(result.output)
    return outputs


def random_trials_proxy(
    env: gym.Env[Any, Any],
    k: int,
    rng: np.random.Generator,
    estimator: EstimatorName = "pdwis-floor",
) -> scarce.Proxy:
    """A proxy of an FSC-2 for load-unload (5 observations, 2 actions) with ``k`` random trials."""
    proxy = scarce.Proxy(scarce.FiniteStateController(5, 2, 2), estimator=estimator)
    add_random_trials(proxy, env, k, rng)
    return proxy


#: The project's root: the benchmark scripts are in its ``benchmarks/``.
ROOT = Path(__file__).resolve().parents[1]


def benchmark_script(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` as a module (registered, so its dataclasses can be made)."""
    path = ROOT / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_script", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
