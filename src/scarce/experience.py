r"""Trials as arrays: one :class:`Episode`, or a padded batch :class:`Experience`.

A history is :math:`h = (o_1, a_1, r_1, \ldots, o_T, a_T, r_T)`: the agent sees
``observations[t]``, takes ``actions[t]`` and receives ``rewards[t]``.
``memories[t]`` is the controller's memory when it acts at step ``t``
(``memories[T]`` is the memory it chose last); it is only needed by the
``memory="observed"`` ablation and is ``-1`` where unknown (logged data).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from scarce._types import FloatArray, IntArray

__all__ = ["Episode", "Experience", "discounted_return"]


PAD = -1


def discounted_return(rewards: ArrayLike, discount: float = 1.0) -> float:
    r""":math:`\sum_t \gamma^t r_t` for one episode's rewards (``t`` from 0)."""
    r = np.asarray(rewards, dtype=np.float64)
    if discount == 1.0:
        return float(r.sum())
    return float(np.sum(r * discount ** np.arange(r.shape[0])))


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Episode:
    """One trial: arrays of length T (``memories`` has length T + 1) and its return."""

    observations: IntArray
    actions: IntArray
    rewards: FloatArray
    memories: IntArray
    ret: float
    discount: float = 1.0

    def __post_init__(self) -> None:
        obs = _readonly(np.array(self.observations, dtype=np.int64).reshape(-1))
        act = _readonly(np.array(self.actions, dtype=np.int64).reshape(-1))
        rew = _readonly(np.array(self.rewards, dtype=np.float64).reshape(-1))
        n = obs.shape[0]
        if act.shape[0] != n or rew.shape[0] != n:
            raise ValueError(
                f"observations, actions and rewards must have one length; got "
                f"{obs.shape[0]}, {act.shape[0]}, {rew.shape[0]}"
            )
        mem_in = self.memories
        mem = (
            np.full(n + 1, PAD, dtype=np.int64)
            if mem_in is None
            else np.array(mem_in, dtype=np.int64).reshape(-1)
        )
        if mem.shape[0] != n + 1:
            raise ValueError(f"memories must have length T + 1 = {n + 1}, got {mem.shape[0]}")
        object.__setattr__(self, "observations", obs)
        object.__setattr__(self, "actions", act)
        object.__setattr__(self, "rewards", rew)
        object.__setattr__(self, "memories", _readonly(mem))
        object.__setattr__(self, "ret", float(self.ret))

    def __len__(self) -> int:
        return int(self.observations.shape[0])

    @classmethod
    def from_arrays(
        cls,
        observations: ArrayLike,
        actions: ArrayLike,
        rewards: ArrayLike,
        memories: ArrayLike | None = None,
        discount: float = 1.0,
    ) -> Episode:
        """An episode whose return is the discounted sum of ``rewards``."""
        return cls(
            observations,  # type: ignore[arg-type]
            actions,  # type: ignore[arg-type]
            rewards,  # type: ignore[arg-type]
            memories,  # type: ignore[arg-type]
            discounted_return(rewards, discount),
            discount,
        )


@dataclass(frozen=True, eq=False)
class Experience:
    r"""A batch of N trials padded to the longest, T steps.

    * ``observations``, ``actions``: ``(N, T)`` int64, ``-1`` past each length;
    * ``rewards``: ``(N, T)`` float64, 0 past each length;
    * ``memories``: ``(N, T + 1)`` int64, ``-1`` where unknown;
    * ``lengths``: ``(N,)``; ``returns``: ``(N,)`` discounted returns
      :math:`R_i = \sum_t \gamma^t r_{i,t}`.
    """

    observations: IntArray
    actions: IntArray
    rewards: FloatArray
    memories: IntArray
    lengths: IntArray
    returns: FloatArray
    discount: float = 1.0

    def __post_init__(self) -> None:
        obs = np.array(self.observations, dtype=np.int64)
        act = np.array(self.actions, dtype=np.int64)
        rew = np.array(self.rewards, dtype=np.float64)
        mem = np.array(self.memories, dtype=np.int64)
        lengths = np.array(self.lengths, dtype=np.int64).reshape(-1)
        returns = np.array(self.returns, dtype=np.float64).reshape(-1)
        if obs.ndim != 2:
            raise ValueError(f"observations must have shape (N, T), got {obs.shape}")
        n, t = obs.shape
        for name, array, shape in (
            ("actions", act, (n, t)),
            ("rewards", rew, (n, t)),
            ("memories", mem, (n, t + 1)),
            ("lengths", lengths, (n,)),
            ("returns", returns, (n,)),
        ):
            if array.shape != shape:
                raise ValueError(f"{name} has shape {array.shape}, expected {shape}")
        if np.any(lengths < 0) or np.any(lengths > t):
            raise ValueError(f"lengths must lie in [0, {t}]")
        if not (0.0 < float(self.discount) <= 1.0):
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        for name, array in (("observation", obs), ("action", act)):
            valid = np.arange(t)[None, :] < lengths[:, None]
            if np.any(array[valid] < 0):
                i, step = np.argwhere(valid & (array < 0))[0]
                raise ValueError(f"episode {i}, step {step}: negative {name} {array[i, step]}")
        for key, array in (
            ("observations", obs),
            ("actions", act),
            ("rewards", rew),
            ("memories", mem),
            ("lengths", lengths),
            ("returns", returns),
        ):
            object.__setattr__(self, key, _readonly(array))
        object.__setattr__(self, "discount", float(self.discount))

    # ------------------------------------------------------------- builders
    @classmethod
    def from_episodes(
        cls, episodes: Sequence[Episode], discount: float | None = None
    ) -> Experience:
        """Stack episodes into one padded batch (returns are kept as stored)."""
        if len(episodes) == 0:
            return cls.empty(discount if discount is not None else 1.0)
        if discount is None:
            discount = episodes[0].discount
        n = len(episodes)
        t = max(len(e) for e in episodes)
        obs = np.full((n, t), PAD, dtype=np.int64)
        act = np.full((n, t), PAD, dtype=np.int64)
        rew = np.zeros((n, t))
        mem = np.full((n, t + 1), PAD, dtype=np.int64)
        lengths = np.zeros(n, dtype=np.int64)
        returns = np.zeros(n)
        for i, e in enumerate(episodes):
            k = len(e)
            obs[i, :k] = e.observations
            act[i, :k] = e.actions
            rew[i, :k] = e.rewards
            mem[i, : k + 1] = e.memories
            lengths[i] = k
            returns[i] = e.ret
        return cls(obs, act, rew, mem, lengths, returns, float(discount))

    @classmethod
    def empty(cls, discount: float = 1.0) -> Experience:
        """A batch of no trials."""
        z = np.zeros((0, 0), dtype=np.int64)
        return cls(
            z,
            z,
            np.zeros((0, 0)),
            np.zeros((0, 1), dtype=np.int64),
            np.zeros(0, np.int64),
            np.zeros(0),
            discount,
        )

    @classmethod
    def concatenate(cls, parts: Sequence[Experience]) -> Experience:
        """Join batches (re-padded to the longest); all must share one discount."""
        parts = [p for p in parts if len(p) > 0] or list(parts[:1])
        if not parts:
            return cls.empty()
        discounts = {p.discount for p in parts}
        if len(discounts) > 1:
            raise ValueError(f"cannot join experience with different discounts {sorted(discounts)}")
        t = max(p.horizon for p in parts)

        def pad(a: np.ndarray, width: int, fill: float) -> np.ndarray:
            out = np.full((a.shape[0], width), fill, dtype=a.dtype)
            out[:, : a.shape[1]] = a
            return out

        return cls(
            np.concatenate([pad(p.observations, t, PAD) for p in parts]),
            np.concatenate([pad(p.actions, t, PAD) for p in parts]),
            np.concatenate([pad(p.rewards, t, 0.0) for p in parts]),
            np.concatenate([pad(p.memories, t + 1, PAD) for p in parts]),
            np.concatenate([p.lengths for p in parts]),
            np.concatenate([p.returns for p in parts]),
            parts[0].discount,
        )

    # -------------------------------------------------------------- access
    def __len__(self) -> int:
        return int(self.observations.shape[0])

    @property
    def horizon(self) -> int:
        """T, the padded length (longest episode)."""
        return int(self.observations.shape[1])

    def episode(self, i: int) -> Episode:
        """Episode ``i`` without padding."""
        k = int(self.lengths[i])
        return Episode(
            self.observations[i, :k],
            self.actions[i, :k],
            self.rewards[i, :k],
            self.memories[i, : k + 1],
            float(self.returns[i]),
            self.discount,
        )

    def __iter__(self) -> Iterator[Episode]:
        return (self.episode(i) for i in range(len(self)))

    def subset(self, index: ArrayLike) -> Experience:
        """The trials at ``index`` (an integer array or slice-like)."""
        idx = np.arange(len(self))[index] if isinstance(index, slice) else np.asarray(index)
        return Experience(
            self.observations[idx],
            self.actions[idx],
            self.rewards[idx],
            self.memories[idx],
            self.lengths[idx],
            self.returns[idx],
            self.discount,
        )

    def check_sizes(self, n_obs: int, n_actions: int, n_memory: int | None = None) -> None:
        """Fail, naming the episode and step, if a symbol is outside the given sizes."""
        valid = np.arange(self.horizon)[None, :] < self.lengths[:, None]
        for name, array, size in (
            ("observation", self.observations, n_obs),
            ("action", self.actions, n_actions),
        ):
            bad = valid & ((array < 0) | (array >= size))
            if np.any(bad):
                i, step = (int(x) for x in np.argwhere(bad)[0])
                raise ValueError(
                    f"episode {i}, step {step}: {name} {array[i, step]} is outside 0..{size - 1}"
                )
        if n_memory is not None:
            mvalid = np.arange(self.horizon + 1)[None, :] <= self.lengths[:, None]
            bad = mvalid & ((self.memories < 0) | (self.memories >= n_memory))
            if np.any(bad):
                i, step = (int(x) for x in np.argwhere(bad)[0])
                raise ValueError(
                    f"episode {i}, step {step}: memory {self.memories[i, step]} is outside "
                    f"0..{n_memory - 1} (memory='observed' needs recorded memory states)"
                )
