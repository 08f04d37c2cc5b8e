"""``scarce.make``: build an environment by name."""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import gymnasium as gym

from scarce.envs.builtin import bandit_hf, bandit_ht, load_unload
from scarce.envs.gym_env import TabularPOMDPEnv
from scarce.envs.model import TabularPOMDP

__all__ = [
    "BENCHMARKS",
    "BUILTINS",
    "Benchmark",
    "EnvInfo",
    "check_policy_fits",
    "env_sizes",
    "get_model",
    "list_envs",
    "make",
    "model_of",
]


class EnvInfo(NamedTuple):
    """One built-in problem: its name, sizes, default horizon, a description and its source.

    ``n_observations`` counts what the agent can see; for a ``.POMDP`` file
    that is the file's observations plus ``start`` (seen before the first action).
    """

    name: str
    n_states: int
    n_actions: int
    n_observations: int
    horizon: int | None
    discount: float
    description: str
    source: str


class Benchmark(NamedTuple):
    """A standard ``.POMDP`` benchmark shipped in ``scarce/envs/data`` (see its README).

    Sizes are the model's (observations include ``start``); a test checks
    them against the parsed file.
    """

    file: str
    n_states: int
    n_actions: int
    n_observations: int
    discount: float
    source: str
    description: str


_POMDP_SOLVE = "cassandra/pomdp-solve, examples"
_GYM_POMDPS = "abaisero/gym-pomdps, gym_pomdps/pomdps"
_NOVA = "kylewray/nova, tests/benchmarks/algorithms/domains"
_SARSOP = "AdaCompNUS/sarsop, examples/POMDP"

#: The standard benchmarks, by their stable short names.
BENCHMARKS: dict[str, Benchmark] = {
    "tiger": Benchmark(
        "tiger.95.POMDP",
        2,
        3,
        3,
        0.95,
        _POMDP_SOLVE,
        "tiger behind one of two doors; listen or open",
    ),
    "shuttle": Benchmark(
        "shuttle.95.POMDP",
        8,
        3,
        6,
        0.95,
        _POMDP_SOLVE,
        "space shuttle docking between two stations",
    ),
    "cheese": Benchmark("cheese.95.POMDP", 11, 4, 8, 0.95, _POMDP_SOLVE, "McCallum's cheese maze"),
    "4x3": Benchmark(
        "4x3.95.POMDP", 11, 4, 7, 0.95, _POMDP_SOLVE, "Russell & Norvig's 4x3 grid with noisy moves"
    ),
    "loadunload": Benchmark(
        "loadunload.POMDP", 10, 2, 4, 0.95, _GYM_POMDPS, "Aberdeen's load/unload (the file version)"
    ),
    "network": Benchmark("network.POMDP", 7, 4, 3, 0.95, _GYM_POMDPS, "network monitoring"),
    "paint": Benchmark("paint.95.POMDP", 4, 4, 3, 0.95, _NOVA, "part painting"),
    "4x4": Benchmark(
        "4x4.95.POMDP", 16, 4, 3, 0.95, _GYM_POMDPS, "4x4 grid, goal observation only"
    ),
    "tiger-grid": Benchmark("tiger-grid.POMDP", 36, 5, 18, 0.95, _NOVA, "Littman's tiger grid"),
    "hallway": Benchmark(
        "hallway.POMDP", 60, 5, 22, 0.95, _SARSOP, "Littman, Cassandra & Kaelbling's hallway"
    ),
    "hallway2": Benchmark("hallway2.POMDP", 92, 5, 18, 0.95, _SARSOP, "the second hallway"),
    "mit": Benchmark("mit.POMDP", 204, 4, 29, 0.99, _GYM_POMDPS, "MIT building navigation"),
    "tag": Benchmark("tag.POMDP", 870, 5, 31, 0.95, _SARSOP, "Pineau's tag (TagAvoid)"),
    "fourth": Benchmark("fourth.POMDP", 1052, 4, 29, 0.99, _NOVA, "fourth-floor navigation"),
    "rocksample-5-6": Benchmark(
        "rocksample-5-6.POMDP", 1600, 11, 4, 0.95, _GYM_POMDPS, "RockSample(5,6)"
    ),
}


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


def benchmark_path(name: str) -> Path:
    """Path of the shipped ``.POMDP`` file of the benchmark ``name``."""
    return Path(str(resources.files("scarce.envs").joinpath("data", BENCHMARKS[name].file)))


@functools.cache
def _benchmark_model(name: str) -> TabularPOMDP:
    from scarce.envs.pomdp_file import read_pomdp

    model = read_pomdp(benchmark_path(name))
    return model.replace(name=name, horizon=default_horizon(model.discount))


def _known() -> str:
    return ", ".join(sorted([*BUILTINS, *BENCHMARKS]))


def get_model(name: str, **options: Any) -> TabularPOMDP:
    """The :class:`TabularPOMDP` of a built-in problem, with ``options`` applied.

    Every built-in accepts ``horizon``; other options are those of its builder
    (for example ``length`` for ``load-unload``). A standard benchmark (a
    shipped ``.POMDP`` file, parsed once per process) has a default horizon of
    :func:`default_horizon` steps and no other option. Unknown names or options
    fail with the allowed values.
    """
    if name in BENCHMARKS:
        horizon = options.pop("horizon", None)
        if options:
            raise ValueError(
                f"unknown option(s) {', '.join(sorted(options))} for {name!r}; accepted: horizon"
            )
        return _with_horizon(_benchmark_model(name), horizon)
    if name not in BUILTINS:
        raise ValueError(f"unknown environment {name!r}; known environments: {_known()}")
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

    * a built-in problem or standard benchmark (see :func:`list_envs`), e.g.
      ``"load-unload"`` or ``"tiger"``; ``options`` go to its builder;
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
    if name in BUILTINS or name in BENCHMARKS:
        return TabularPOMDPEnv(get_model(name, **options))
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


def model_of(env: gym.Env[Any, Any] | TabularPOMDP) -> TabularPOMDP | None:
    """The tabular model behind ``env`` (``env.unwrapped.model``), or None."""
    if isinstance(env, TabularPOMDP):
        return env
    model = getattr(env.unwrapped, "model", None)
    return model if isinstance(model, TabularPOMDP) else None


def env_sizes(env: gym.Env[Any, Any] | TabularPOMDP) -> tuple[int, int]:
    """``(n_observations, n_actions)`` of a model or of an env with ``Discrete`` spaces."""
    model = model_of(env)
    if model is not None:
        return model.n_observations, model.n_actions
    assert not isinstance(env, TabularPOMDP)
    return check_discrete(env)


class _Sized(Protocol):
    @property
    def n_obs(self) -> int: ...

    @property
    def n_actions(self) -> int: ...


def check_policy_fits(
    policy: _Sized, env: gym.Env[Any, Any] | TabularPOMDP, where: str = "the environment"
) -> None:
    """Unless ``policy`` has ``env``'s observations and actions, a ``ValueError`` naming both."""
    n_obs, n_actions = env_sizes(env)
    if (policy.n_obs, policy.n_actions) != (n_obs, n_actions):
        raise ValueError(
            f"policy sizes (O={policy.n_obs}, A={policy.n_actions}) do not match {where} "
            f"(O={n_obs}, A={n_actions})"
        )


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
    """Every built-in problem and standard benchmark, with sizes, default horizon and source."""
    rows = []
    for name, builder in BUILTINS.items():
        m = builder()
        doc = DESCRIPTIONS.get(name, (builder.__doc__ or "").strip().splitlines()[0])
        rows.append(
            EnvInfo(
                name,
                m.n_states,
                m.n_actions,
                m.n_observations,
                m.horizon,
                m.discount,
                doc,
                "the paper (Peshkin & Shelton 2002)",
            )
        )
    for name, b in BENCHMARKS.items():
        rows.append(
            EnvInfo(
                name,
                b.n_states,
                b.n_actions,
                b.n_observations,
                default_horizon(b.discount),
                b.discount,
                b.description,
                f"{b.source} ({b.file})",
            )
        )
    return rows
