"""``scarce.make``: build an environment by name."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym

from scarce.envs.builtin import bandit_hf, bandit_ht, load_unload
from scarce.envs.gym_env import TabularPOMDPEnv
from scarce.envs.model import TabularPOMDP

__all__ = ["BUILTINS", "EnvInfo", "get_model", "list_envs", "make"]


class EnvInfo(NamedTuple):
    """One built-in problem: its name, sizes and a one-line description."""

    name: str
    n_states: int
    n_actions: int
    n_observations: int
    horizon: int | None
    discount: float
    description: str


BUILTINS: dict[str, Callable[..., TabularPOMDP]] = {
    "bandit-ht": bandit_ht,
    "bandit-hf": bandit_hf,
    "load-unload": load_unload,
}


DESCRIPTIONS: dict[str, str] = {
    "bandit-ht": "hidden treasure: a1 mean 1 (rare +1090), a2 pays 0",
    "bandit-hf": "hidden failure: a1 pays 1, a2 mean 0 (rare -990)",
    "load-unload": "cart on 5 positions, observe position; optimum 13",
}


def _with_horizon(model: TabularPOMDP, horizon: int | None) -> TabularPOMDP:
    return model if horizon is None else model.replace(horizon=horizon)


def get_model(name: str, **options: Any) -> TabularPOMDP:
    """The :class:`TabularPOMDP` of a built-in problem, with ``options`` applied.

    Every built-in accepts ``horizon``; other options are those of its builder
    (for example ``length`` for ``load-unload``). Unknown names or options fail
    with the allowed values.
    """
    if name not in BUILTINS:
        known = ", ".join(sorted(BUILTINS))
        raise ValueError(f"unknown environment {name!r}; known environments: {known}")
    builder = BUILTINS[name]
    allowed = set(inspect.signature(builder).parameters)
    horizon = options.pop("horizon", None)
    unknown = set(options) - allowed
    if unknown:
        accepted = ", ".join(sorted(allowed | {"horizon"}))
        raise ValueError(
            f"unknown option(s) {', '.join(sorted(unknown))} for {name!r}; accepted: {accepted}"
        )
    if horizon is not None and "horizon" in allowed:
        return builder(horizon=horizon, **options)
    return _with_horizon(builder(**options), horizon)


def default_horizon(discount: float, tail: float = 0.01) -> int | None:
    """Steps after which discounting leaves less than ``tail`` of a reward.

    None for an undiscounted model.
    """
    if discount >= 1.0:
        return None
    return max(1, math.ceil(math.log(tail) / math.log(discount)))


def make(name: str, **options: Any) -> gym.Env[Any, Any]:
    """Build an environment by name.

    * a built-in problem (see :func:`list_envs`); ``options`` go to its builder;
    * a path to a Cassandra ``.POMDP`` file; the format has no horizon, so
      trials last ``horizon`` steps if given, else until discounting leaves
      less than 1 % (90 steps at discount 0.95);
    * ``gym:ID`` — any registered Gymnasium environment (``options`` go to
      ``gymnasium.make``) whose observation and action spaces are ``Discrete``.

    ``horizon=H`` changes the number of steps per trial. The tabular model is
    on ``env.unwrapped.model`` (Gymnasium environments have none).
    """
    if name.startswith("gym:"):
        return _make_gym(name[4:], options)
    if name.lower().endswith(".pomdp") or (Path(name).suffix and Path(name).is_file()):
        from scarce.envs.pomdp_file import read_pomdp

        horizon = options.pop("horizon", None)
        if options:
            raise ValueError(
                f"unknown option(s) {', '.join(sorted(options))} for a .POMDP file; "
                "accepted: horizon"
            )
        model = read_pomdp(Path(name))
        if horizon is None:
            horizon = default_horizon(model.discount)
        return TabularPOMDPEnv(model.replace(horizon=horizon))
    return TabularPOMDPEnv(get_model(name, **options))


def check_discrete(env: gym.Env[Any, Any]) -> tuple[int, int]:
    """``(n_observations, n_actions)`` of an env with ``Discrete`` spaces, else a clear error."""
    for kind, space in (("observation", env.observation_space), ("action", env.action_space)):
        if not isinstance(space, gym.spaces.Discrete):
            raise ValueError(
                f"unsupported {kind} space {space}: scarce needs spaces.Discrete observations "
                "and actions (finite POMDPs)"
            )
        if int(space.start) != 0:
            raise ValueError(f"the {kind} space {space} must start at 0")
    return int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]


def _make_gym(env_id: str, options: dict[str, Any]) -> gym.Env[Any, Any]:
    horizon = options.pop("horizon", None)
    if horizon is not None:
        options["max_episode_steps"] = horizon
    try:
        env = gym.make(env_id, **options)
    except gym.error.Error as exc:
        raise ValueError(f"gymnasium cannot make {env_id!r}: {exc}") from None
    check_discrete(env)
    return env


def list_envs() -> list[EnvInfo]:
    """The built-in problems with their sizes."""
    rows = []
    for name, builder in BUILTINS.items():
        m = builder()
        doc = DESCRIPTIONS.get(name, (builder.__doc__ or "").strip().splitlines()[0])
        rows.append(
            EnvInfo(name, m.n_states, m.n_actions, m.n_observations, m.horizon, m.discount, doc)
        )
    return rows
