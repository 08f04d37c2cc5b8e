"""Shared fixtures: environments, policies and generators used across the suite."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController


@pytest.fixture
def short_env() -> gym.Env[Any, Any]:
    """Load-unload with 12-step trials: a delivery is possible, runs stay fast."""
    return scarce.make("load-unload", horizon=12)


@pytest.fixture
def fsc2() -> FiniteStateController:
    """A 2-memory controller for load-unload (5 observations, 2 actions)."""
    return FiniteStateController(5, 2, 2)


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator with a fixed seed (tests that need several seeds make their own)."""
    return np.random.default_rng(0)
