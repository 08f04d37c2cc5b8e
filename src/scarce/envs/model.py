r"""Tabular POMDP models in the layout of Cassandra's ``.POMDP`` format (DESIGN §4)."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from scarce._types import FloatArray, IntArray

__all__ = ["TabularPOMDP", "check_distribution"]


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


def _as_csr(value: object, n_a: int | None) -> sparse.csr_array:
    """A sparse transition matrix of shape ``(A·S, S)`` in canonical form, else an error."""
    if isinstance(value, (list, tuple)) and value and all(sparse.issparse(v) for v in value):
        value = sparse.vstack([sparse.csr_array(v) for v in value], format="csr")
    if not sparse.issparse(value):
        raise ValueError("transitions must be an (A, S, S) array or a scipy.sparse (A·S, S) matrix")
    csr = sparse.csr_array(value, dtype=np.float64)
    if not csr.has_canonical_format or np.any(csr.data == 0.0):
        raise ValueError(
            "sparse transitions must be canonical (sorted indices, no duplicates, no stored "
            "zeros) so that rewards can be aligned with their entries; build them with "
            "TabularPOMDP.from_sparse"
        )
    return csr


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

    **Sparse models** (large problems, DESIGN §4): ``transitions`` may instead
    be a canonical ``scipy.sparse`` matrix of shape ``(A·S, S)`` (row
    ``a·S + s`` holds :math:`T(\cdot \mid s, a)`) and ``rewards`` then has
    shape ``(nnz, O)``: the reward of each stored transition for each
    observation, in the matrix's entry order. :meth:`from_sparse` builds one;
    :attr:`is_sparse` tells which; the methods below work on both.

    ``discount`` is in (0, 1]; ``horizon`` is the number of steps per trial
    (``None`` for none). ``terminal[s]`` (optional, shape ``(S,)``) marks states
    that end a trial: they must be absorbing and pay nothing, so values are the
    same whether a trial stops there or idles on. Arrays are copied and made
    read-only. ``row_tolerance`` is how far a distribution row may sum from 1
    (1e-9 by default; files use 1e-5).
    """

    start: FloatArray
    transitions: FloatArray | sparse.csr_array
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
        observations = _as_float("observations", self.observations, 3)
        initial = _as_float("initial_observations", self.initial_observations, 2)
        n_s = start.shape[0]
        n_o = observations.shape[2]
        is_sparse = sparse.issparse(self.transitions) or (
            isinstance(self.transitions, (list, tuple))
            and bool(self.transitions)
            and sparse.issparse(self.transitions[0])
        )
        if is_sparse:
            csr = _as_csr(self.transitions, None)
            n_a = csr.shape[0] // max(n_s, 1)
            if csr.shape != (n_a * n_s, n_s) or n_a == 0:
                raise ValueError(
                    f"sparse transitions have shape {csr.shape}, expected (A·S, S) with S = {n_s}"
                )
            transitions: FloatArray | sparse.csr_array = csr
            rewards = _as_float("rewards", self.rewards, 2)
            reward_shape: tuple[int, ...] = (csr.nnz, n_o)
        else:
            transitions = _as_float("transitions", self.transitions, 3)
            n_a = transitions.shape[0]
            rewards = _as_float("rewards", self.rewards, 4)
            reward_shape = (n_a, n_s, n_s, n_o)
            if transitions.shape != (n_a, n_s, n_s):
                raise ValueError(
                    f"transitions has shape {transitions.shape}, expected {(n_a, n_s, n_s)} "
                    f"for {n_s} states, {n_a} actions, {n_o} observations"
                )
        expected = {
            "observations": (observations, (n_a, n_s, n_o)),
            "rewards": (rewards, reward_shape),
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
        if isinstance(transitions, np.ndarray):
            check_distribution("transitions", transitions, tol)
        else:
            _check_sparse_rows(transitions, n_s, tol)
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
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "transitions", transitions)
        object.__setattr__(self, "observations", observations)
        object.__setattr__(self, "rewards", rewards)
        object.__setattr__(self, "initial_observations", initial)
        for s in (int(x) for x in np.flatnonzero(term)):
            absorbing = all(self._row(a, s) == ((s,), (1.0,)) for a in range(n_a))
            if not absorbing or np.any(self._row_rewards(s) != 0.0):
                raise ValueError(
                    f"terminal state {s} must be absorbing with zero reward "
                    f"(transitions[:, {s}, {s}] == 1 and rewards[:, {s}] == 0)"
                )
        term.setflags(write=False)
        object.__setattr__(self, "terminal", term)
        object.__setattr__(self, "discount", float(self.discount))
        if self.horizon is not None:
            object.__setattr__(self, "horizon", int(self.horizon))

    @classmethod
    def from_sparse(
        cls,
        start: ArrayLike,
        transitions: Sequence[sparse.sparray | sparse.spmatrix],
        observations: ArrayLike,
        rewards: Callable[[IntArray, IntArray, IntArray], FloatArray] | float,
        initial_observations: ArrayLike,
        **fields: Any,
    ) -> TabularPOMDP:
        r"""A sparse model from one ``(S, S)`` sparse matrix per action.

        ``rewards(a, s, s2)`` receives the index arrays of the stored
        transitions (shape ``(nnz,)`` each) and returns their rewards, shape
        ``(nnz,)`` or ``(nnz, O)``; a number is a constant reward. Other fields
        as for the constructor.
        """
        blocks = [sparse.csr_array(t, dtype=np.float64) for t in transitions]
        csr = sparse.vstack(blocks, format="csr")
        csr.sum_duplicates()
        csr.eliminate_zeros()
        csr.sort_indices()
        obs = np.asarray(observations, dtype=np.float64)
        n_s, n_o = csr.shape[1], obs.shape[-1]
        rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
        a, s = np.divmod(rows, n_s)
        if callable(rewards):
            values = np.asarray(rewards(a, s, csr.indices), dtype=np.float64)
        else:
            values = np.full(csr.nnz, float(rewards))
        if values.ndim == 1:
            values = np.repeat(values[:, None], n_o, axis=1)
        return cls(
            start=np.asarray(start, dtype=np.float64),
            transitions=csr,
            observations=obs,
            rewards=values,
            initial_observations=np.asarray(initial_observations, np.float64),
            **fields,
        )

    @property
    def is_sparse(self) -> bool:
        """Whether transitions are stored sparse (``(A·S, S)`` CSR) rather than dense."""
        return not isinstance(self.transitions, np.ndarray)

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return int(self.start.shape[0])

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self.observations.shape[0])

    @property
    def n_observations(self) -> int:
        """Number of observations O."""
        return int(self.observations.shape[2])

    @functools.cached_property
    def transition_matrix(self) -> sparse.csr_array:
        """Transitions as a canonical CSR matrix of shape ``(A·S, S)`` (row ``a·S + s``)."""
        if isinstance(self.transitions, np.ndarray):
            n_a, n_s = self.n_actions, self.n_states
            return sparse.csr_array(self.transitions.reshape(n_a * n_s, n_s))
        return self.transitions

    @functools.cached_property
    def entry_rewards(self) -> FloatArray:
        """Reward of every stored transition for every observation, shape ``(nnz, O)``.

        Entry ``k`` belongs to the ``k``-th stored entry of :attr:`transition_matrix`.
        """
        if isinstance(self.transitions, np.ndarray):
            csr = self.transition_matrix
            rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
            flat = self.rewards.reshape(csr.shape[0], self.n_states, self.n_observations)
            out = np.ascontiguousarray(flat[rows, csr.indices])
            out.setflags(write=False)
            return out
        return self.rewards

    @functools.cached_property
    def transition_observation(self) -> sparse.csr_array:
        r"""One step of the (state, observation) chain, CSR of shape ``(A·S, S·O)``.

        Entry (row ``a·S + s``, column ``s'·O + o'``) is
        :math:`T(s' \mid s, a)\, O(o' \mid a, s')`.
        """
        csr = self.transition_matrix
        n_s, n_o = self.n_states, self.n_observations
        rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
        a = rows // n_s
        values = csr.data[:, None] * self.observations[a, csr.indices]  # (nnz, O)
        k, o = np.nonzero(values)
        out = sparse.csr_array(
            (values[k, o], (rows[k], csr.indices[k] * n_o + o)), shape=(csr.shape[0], n_s * n_o)
        )
        out.sort_indices()
        return out

    @functools.cached_property
    def observation_transition(self) -> sparse.csr_array:
        """:attr:`transition_observation` transposed, CSR of shape ``(S·O, A·S)``: the
        occupancy's step (built once per model, not once per step)."""
        return sparse.csr_array(self.transition_observation.T)

    def _row(self, a: int, s: int) -> tuple[tuple[int, ...], tuple[float, ...]]:
        csr = self.transition_matrix
        lo, hi = csr.indptr[a * self.n_states + s], csr.indptr[a * self.n_states + s + 1]
        return tuple(int(i) for i in csr.indices[lo:hi]), tuple(float(x) for x in csr.data[lo:hi])

    def _row_rewards(self, s: int) -> FloatArray:
        """Rewards of every stored transition out of ``s`` (any action)."""
        csr = self.transition_matrix
        parts = [
            self.entry_rewards[
                csr.indptr[a * self.n_states + s] : csr.indptr[a * self.n_states + s + 1]
            ]
            for a in range(self.n_actions)
        ]
        return np.concatenate(parts) if parts else np.zeros(0)

    def to_sparse(self) -> TabularPOMDP:
        """The same model stored sparse (a no-op for a sparse model)."""
        if self.is_sparse:
            return self
        return self.replace(transitions=self.transition_matrix, rewards=self.entry_rewards)

    def to_dense(self) -> TabularPOMDP:
        """The same model stored dense (:math:`A S^2 O` rewards: small models only).

        Rewards of transitions a sparse model does not store are 0.
        """
        if not self.is_sparse:
            return self
        csr = self.transition_matrix
        n_a, n_s, n_o = self.n_actions, self.n_states, self.n_observations
        rewards = np.zeros((n_a * n_s, n_s, n_o))
        rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
        rewards[rows, csr.indices] = self.rewards
        return self.replace(
            transitions=self.dense_transitions(), rewards=rewards.reshape(n_a, n_s, n_s, n_o)
        )

    def dense_transitions(self) -> FloatArray:
        """Transitions as a dense ``(A, S, S)`` array (a copy for sparse models: S² per action)."""
        if isinstance(self.transitions, np.ndarray):
            return self.transitions
        return self.transitions.toarray().reshape(self.n_actions, self.n_states, self.n_states)

    def expected_rewards(self) -> FloatArray:
        r"""Expected reward of acting ``a`` in ``s``, shape ``(A, S)`` (computed once, read-only).

        :math:`\bar r(a, s) = \sum_{s', o} T(s'|s,a)\, O(o|a,s')\, R(a,s,s',o)`.
        """
        return self._expected_rewards

    @functools.cached_property
    def _expected_rewards(self) -> FloatArray:
        out = self._compute_expected_rewards()
        out.setflags(write=False)
        return out

    def _compute_expected_rewards(self) -> FloatArray:
        if isinstance(self.transitions, np.ndarray):
            return np.einsum("ast,ato,asto->as", self.transitions, self.observations, self.rewards)
        csr = self.transition_matrix
        rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
        a = rows // self.n_states
        per_entry = csr.data * np.einsum(
            "ko,ko->k", self.observations[a, csr.indices], self.rewards
        )
        out = np.bincount(rows, weights=per_entry, minlength=csr.shape[0]).astype(np.float64)
        return out.reshape(self.n_actions, self.n_states)

    def reward_range(self) -> tuple[float, float]:
        """Smallest and largest reward of any reachable-in-principle step."""
        return float(self.rewards.min()), float(self.rewards.max())

    def replace(self, **changes: object) -> TabularPOMDP:
        """A copy with some fields changed (``dataclasses.replace``)."""
        from dataclasses import replace

        return replace(self, **changes)  # type: ignore[arg-type]


def _check_sparse_rows(csr: sparse.csr_array, n_s: int, tolerance: float) -> None:
    """Every row of a sparse transition matrix is a distribution; errors name (action, state)."""
    if not np.all(np.isfinite(csr.data)):
        raise ValueError("transitions contain a non-finite probability")
    if np.any(csr.data < 0):
        k = int(np.flatnonzero(csr.data < 0)[0])
        row = int(np.searchsorted(csr.indptr, k, side="right") - 1)
        raise ValueError(
            f"transitions{list(divmod(row, n_s))} has a negative probability "
            f"{csr.data[k]:.6g} at index {csr.indices[k]}; probabilities must be >= 0"
        )
    rows = np.repeat(np.arange(csr.shape[0]), np.diff(csr.indptr))
    sums = np.bincount(rows, weights=csr.data, minlength=csr.shape[0])
    bad = np.flatnonzero(np.abs(sums - 1.0) > tolerance)
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"transitions{list(divmod(row, n_s))} sums to {sums[row]:.12g}, not 1 "
            f"(tolerance {tolerance:g}); every row must be a probability distribution"
        )
