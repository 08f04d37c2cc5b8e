r"""Tabular POMDP models in the layout of Cassandra's ``.POMDP`` format (DESIGN §4)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["TabularPOMDP", "check_distribution"]

FloatArray = NDArray[np.float64]

#: Tolerance on the sum of a probability row built in code.
ROW_TOLERANCE = 1e-9
#: Tolerance on the sum of a probability row read from a file.
FILE_ROW_TOLERANCE = 1e-5


def check_distribution(
    name: str, array: NDArray[np.float64], tolerance: float = ROW_TOLERANCE
) -> None:
    """Check that the last axis of ``array`` holds probability distributions.

    Raises ``ValueError`` naming the array, the first offending row (its index
    tuple) and, for a bad sum, the sum found.
    """
    if not np.all(np.isfinite(array)):
        row = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0][:-1])
        raise ValueError(f"{name}{list(row)} contains a non-finite probability")
    if np.any(array < 0):
        idx = tuple(int(i) for i in np.argwhere(array < 0)[0])
        raise ValueError(
            f"{name}{list(idx[:-1])} has a negative probability {array[idx]:.6g} "
            f"at index {idx[-1]}; probabilities must be >= 0"
        )
    sums = array.sum(axis=-1)
    bad = np.abs(sums - 1.0) > tolerance
    if np.any(bad):
        row = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name}{list(row)} sums to {sums[row]:.12g}, not 1 "
            f"(tolerance {tolerance:g}); every row must be a probability distribution"
        )


def _as_float(name: str, value: object, ndim: int) -> FloatArray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array: {exc}") from None
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class TabularPOMDP:
    r"""A finite POMDP.

    Arrays (S states, A actions, O observations):

    * ``start[s]`` — distribution of the first state, shape ``(S,)``;
    * ``transitions[a, s, s']`` — :math:`\Pr(s' \mid s, a)`, shape ``(A, S, S)``;
    * ``observations[a, s', o]`` — :math:`\Pr(o \mid a, s')`, what the agent sees
      after acting ``a`` and arriving in ``s'``, shape ``(A, S, O)``;
    * ``rewards[a, s, s', o]`` — reward of that step, shape ``(A, S, S, O)``;
    * ``initial_observations[s, o]`` — what the agent sees before its first
      action, shape ``(S, O)``.

    ``discount`` is in (0, 1]; ``horizon`` is the number of steps per trial
    (``None`` for none). ``terminal[s]`` (optional, shape ``(S,)``) marks states
    that end a trial: they must be absorbing and pay nothing, so values are the
    same whether a trial stops there or idles on. Arrays are copied and made
    read-only. ``row_tolerance`` is how far a distribution row may sum from 1
    (1e-9 by default; files use 1e-5).
    """

    start: FloatArray
    transitions: FloatArray
    observations: FloatArray
    rewards: FloatArray
    initial_observations: FloatArray
    discount: float = 1.0
    horizon: int | None = None
    state_names: tuple[str, ...] = ()
    action_names: tuple[str, ...] = ()
    observation_names: tuple[str, ...] = ()
    name: str = "pomdp"
    terminal: NDArray[np.bool_] | None = None
    row_tolerance: float = field(default=ROW_TOLERANCE, repr=False)

    def __post_init__(self) -> None:
        start = _as_float("start", self.start, 1)
        transitions = _as_float("transitions", self.transitions, 3)
        observations = _as_float("observations", self.observations, 3)
        rewards = _as_float("rewards", self.rewards, 4)
        initial = _as_float("initial_observations", self.initial_observations, 2)
        n_s = start.shape[0]
        n_a = transitions.shape[0]
        n_o = observations.shape[2]
        expected = {
            "transitions": (transitions, (n_a, n_s, n_s)),
            "observations": (observations, (n_a, n_s, n_o)),
            "rewards": (rewards, (n_a, n_s, n_s, n_o)),
            "initial_observations": (initial, (n_s, n_o)),
        }
        for key, (array, shape) in expected.items():
            if array.shape != shape:
                raise ValueError(
                    f"{key} has shape {array.shape}, expected {shape} "
                    f"for {n_s} states, {n_a} actions, {n_o} observations"
                )
        if n_s == 0 or n_a == 0 or n_o == 0:
            raise ValueError("a model needs at least one state, action and observation")
        tol = float(self.row_tolerance)
        check_distribution("start", start, tol)
        check_distribution("transitions", transitions, tol)
        check_distribution("observations", observations, tol)
        check_distribution("initial_observations", initial, tol)
        if not np.all(np.isfinite(rewards)):
            raise ValueError("rewards contain non-finite values")
        if not (0.0 < float(self.discount) <= 1.0):
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        if self.horizon is not None and (int(self.horizon) != self.horizon or self.horizon < 1):
            raise ValueError(f"horizon must be a positive integer or None, got {self.horizon}")
        for key, size, default in (
            ("state_names", n_s, "s"),
            ("action_names", n_a, "a"),
            ("observation_names", n_o, "o"),
        ):
            names = tuple(str(x) for x in getattr(self, key))
            if not names:
                names = tuple(f"{default}{i}" for i in range(size))
            if len(names) != size:
                raise ValueError(f"{key} has {len(names)} names, expected {size}")
            object.__setattr__(self, key, names)
        term = (
            np.zeros(n_s, dtype=bool)
            if self.terminal is None
            else np.array(self.terminal, dtype=bool).reshape(-1)
        )
        if term.shape != (n_s,):
            raise ValueError(f"terminal has shape {term.shape}, expected ({n_s},)")
        for s in np.flatnonzero(term):
            if not np.all(transitions[:, s, s] == 1.0) or np.any(rewards[:, s] != 0.0):
                raise ValueError(
                    f"terminal state {s} must be absorbing with zero reward "
                    f"(transitions[:, {s}, {s}] == 1 and rewards[:, {s}] == 0)"
                )
        term.setflags(write=False)
        object.__setattr__(self, "terminal", term)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "transitions", transitions)
        object.__setattr__(self, "observations", observations)
        object.__setattr__(self, "rewards", rewards)
        object.__setattr__(self, "initial_observations", initial)
        object.__setattr__(self, "discount", float(self.discount))
        if self.horizon is not None:
            object.__setattr__(self, "horizon", int(self.horizon))

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return int(self.start.shape[0])

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self.transitions.shape[0])

    @property
    def n_observations(self) -> int:
        """Number of observations O."""
        return int(self.observations.shape[2])

    def expected_rewards(self) -> FloatArray:
        r"""Expected reward of acting ``a`` in ``s``, shape ``(A, S)``.

        :math:`\bar r(a, s) = \sum_{s', o} T(s'|s,a)\, O(o|a,s')\, R(a,s,s',o)`.
        """
        return np.einsum("ast,ato,asto->as", self.transitions, self.observations, self.rewards)

    def reward_range(self) -> tuple[float, float]:
        """Smallest and largest reward of any reachable-in-principle step."""
        return float(self.rewards.min()), float(self.rewards.max())

    def replace(self, **changes: object) -> TabularPOMDP:
        """A copy with some fields changed (``dataclasses.replace``)."""
        from dataclasses import replace

        return replace(self, **changes)  # type: ignore[arg-type]
