r"""Reactive policies and finite-state controllers (DESIGN §3).

A controller with M memory states acts on observation ``o`` in memory ``m`` by
drawing the pair (action ``a``, next memory ``m'``) from
:math:`\pi(a, m' \mid m, o)`. The parameters are one flat vector ``theta`` of
logits, viewed as shape ``(M, O, K)`` with ``K = A * M`` choices per row
(index ``k = a * M + m'``). Probabilities are

.. math:: \pi = (1 - \varepsilon)\,\mathrm{softmax}(\theta) + \varepsilon / K,

so every probability is at least :math:`\varepsilon/K` (the paper's
:math:`\underline{c}`). A reactive policy is the controller with M = 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from scarce._types import FloatArray
from scarce.envs.model import check_distribution

__all__ = ["FiniteStateController", "MemoryMode", "ReactivePolicy", "parse_policy"]

#: How FSC likelihoods treat memory: marginalised (DESIGN §3) or as observed (ablation).
MemoryMode = Literal["marginal", "observed"]

#: Logit gap that puts a zero probability below 1e-12 after the softmax.
_ZERO_LOGIT_GAP = 30.0
#: Slack when checking that probabilities respect the floor.
_FLOOR_SLACK = 1e-12


@dataclass(frozen=True)
class FiniteStateController:
    r"""Stochastic finite-state controller :math:`\pi(a, m' \mid m, o)`.

    Parameters
    ----------
    n_obs, n_actions:
        Sizes of the observation and action spaces.
    n_memory:
        Number of memory states M (memory starts in state 0).
    floor:
        :math:`\varepsilon \in [0, 1)`; every probability is at least
        :math:`\varepsilon / (A M)`.
    memory:
        ``"marginal"`` (default): likelihoods sum over memory sequences, since
        the agent's memory does not act on the environment. ``"observed"``:
        the recorded memory choices are treated as actions (ablation only).
    """

    n_obs: int
    n_actions: int
    n_memory: int = 2
    floor: float = 0.0
    memory: MemoryMode = "marginal"

    def __post_init__(self) -> None:
        for key in ("n_obs", "n_actions", "n_memory"):
            value = getattr(self, key)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{key} must be a positive integer, got {value!r}")
            object.__setattr__(self, key, int(value))
        if not (0.0 <= float(self.floor) < 1.0):
            raise ValueError(f"floor must be in [0, 1), got {self.floor!r}")
        object.__setattr__(self, "floor", float(self.floor))
        if self.memory not in ("marginal", "observed"):
            raise ValueError(f"memory must be 'marginal' or 'observed', got {self.memory!r}")

    # ----------------------------------------------------------------- sizes
    @property
    def n_choices(self) -> int:
        """K = A·M: the number of (action, next memory) pairs per row."""
        return self.n_actions * self.n_memory

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape ``(M, O, K)`` of the logits view of ``theta``."""
        return (self.n_memory, self.n_obs, self.n_choices)

    @property
    def n_params(self) -> int:
        """Length of the flat parameter vector ``theta``."""
        return self.n_memory * self.n_obs * self.n_choices

    @property
    def spec(self) -> str:
        """Short name as used on the command line: ``reactive`` or ``fsc:M``."""
        return "reactive" if self.n_memory == 1 else f"fsc:{self.n_memory}"

    @property
    def min_probability(self) -> float:
        r"""Lower bound :math:`\varepsilon/K` on every probability."""
        return self.floor / self.n_choices

    # ------------------------------------------------------------ parameters
    def check_theta(self, theta: ArrayLike) -> FloatArray:
        """``theta`` as a float vector of length ``n_params``, or a clear error."""
        array = np.asarray(theta, dtype=np.float64)
        if array.ndim != 1 or array.shape[0] != self.n_params:
            raise ValueError(
                f"theta must be a vector of length {self.n_params} for {self.describe()}, "
                f"got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError("theta contains non-finite values")
        return array

    def logits(self, theta: ArrayLike) -> FloatArray:
        """The logits view of ``theta``, shape ``(M, O, K)``."""
        return self.check_theta(theta).reshape(self.shape)

    def log_probabilities(self, theta: ArrayLike) -> FloatArray:
        r""":math:`\log \pi(a, m' \mid m, o)`, shape ``(M, O, A, M)``; finite for any theta."""
        return self._log_probabilities(self.check_theta(theta))

    def _log_probabilities(self, theta: FloatArray) -> FloatArray:
        """:meth:`log_probabilities` for checked parameters; ``theta`` may be ``(..., P)``."""
        lead = theta.shape[:-1]
        z = theta.reshape(*lead, *self.shape)
        log_soft = z - _logsumexp_last(z)
        if self.floor > 0.0:
            log_soft = np.logaddexp(np.log1p(-self.floor) + log_soft, np.log(self.min_probability))
        return log_soft.reshape(*lead, self.n_memory, self.n_obs, self.n_actions, self.n_memory)

    def probabilities(self, theta: ArrayLike) -> FloatArray:
        r""":math:`\pi(a, m' \mid m, o)`, shape ``(M, O, A, M)``; rows sum to 1 over (a, m')."""
        return np.exp(self.log_probabilities(theta))

    def params(self, probabilities: ArrayLike) -> FloatArray:
        """Inverse of :meth:`probabilities`: the ``theta`` of a table of shape ``(M, O, A, M)``.

        Reactive policies also accept shape ``(O, A)``. With ``floor = 0`` a
        probability of 0 maps to a finite logit whose softmax is below 1e-12;
        with ``floor > 0`` every probability must be at least ``floor / K``.
        """
        p = np.array(probabilities, dtype=np.float64)
        full = (self.n_memory, self.n_obs, self.n_actions, self.n_memory)
        if self.n_memory == 1 and p.shape == (self.n_obs, self.n_actions):
            p = p.reshape(full)
        if p.shape != full:
            raise ValueError(
                f"probabilities must have shape {full} (M, O, A, M) for {self.describe()}, "
                f"got {p.shape}"
            )
        rows = p.reshape(self.shape)
        check_distribution("probabilities", rows, tolerance=1e-9)
        lo = self.min_probability
        if np.any(rows < lo - _FLOOR_SLACK):
            idx = tuple(int(i) for i in np.argwhere(rows < lo - _FLOOR_SLACK)[0])
            raise ValueError(
                f"probabilities{list(idx[:-1])} has {rows[idx]:.3g} below the floor "
                f"{lo:.3g} = floor/K; with floor={self.floor} every probability must be >= {lo:.3g}"
            )
        soft = np.clip((rows - lo) / (1.0 - self.floor), 0.0, None)
        soft /= soft.sum(axis=-1, keepdims=True)
        positive = soft > 1e-300
        with np.errstate(divide="ignore"):
            logs = np.where(positive, np.log(np.where(positive, soft, 1.0)), -np.inf)
        top = logs.max(axis=-1, keepdims=True)
        low = np.where(positive, logs, np.inf).min(axis=-1, keepdims=True)
        zero_logit = np.minimum(top - _ZERO_LOGIT_GAP, low - 1.0)
        logits = np.where(positive, logs, zero_logit)
        logits -= logits.mean(axis=-1, keepdims=True)
        return logits.reshape(-1)

    def random_params(self, rng: np.random.Generator) -> FloatArray:
        """Parameters of a policy drawn uniformly from the policy space.

        Each row of the softmax part is Dirichlet(1) (uniform on the simplex);
        the floor is then mixed in by :meth:`probabilities`.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
        soft = rng.dirichlet(np.ones(self.n_choices), size=(self.n_memory, self.n_obs))
        soft = np.maximum(soft, 1e-300)
        logits = np.log(soft)
        logits -= logits.mean(axis=-1, keepdims=True)
        return logits.reshape(-1)

    def uniform_params(self) -> FloatArray:
        """Parameters of the uniform policy (all logits 0)."""
        return np.zeros(self.n_params)

    # --------------------------------------------------------------- helpers
    def describe(self) -> str:
        """Human-readable description with sizes."""
        kind = "reactive policy" if self.n_memory == 1 else f"{self.n_memory}-memory FSC"
        return f"{kind} (O={self.n_obs}, A={self.n_actions}, floor={self.floor:g})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (without parameters)."""
        return {
            "class": type(self).__name__,
            "n_obs": self.n_obs,
            "n_actions": self.n_actions,
            "n_memory": self.n_memory,
            "floor": self.floor,
            "memory": self.memory,
        }


@dataclass(frozen=True)
class ReactivePolicy(FiniteStateController):
    r"""Reactive (memoryless) policy :math:`\pi(a \mid o)`: an FSC with one memory state."""

    n_memory: int = field(default=1, init=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_memory != 1:
            raise ValueError(
                "a ReactivePolicy has exactly one memory state; use FiniteStateController"
            )


def parse_policy(
    spec: str, n_obs: int, n_actions: int, *, floor: float = 0.0, memory: MemoryMode = "marginal"
) -> FiniteStateController:
    """Build a policy from a spec string: ``reactive`` or ``fsc:M`` (M ≥ 1)."""
    text = spec.strip().lower()
    if text == "reactive":
        return ReactivePolicy(n_obs, n_actions, floor=floor)
    if text.startswith("fsc:"):
        try:
            m = int(text[4:])
        except ValueError:
            m = 0
        if m >= 1:
            if m == 1:
                return ReactivePolicy(n_obs, n_actions, floor=floor)
            return FiniteStateController(n_obs, n_actions, m, floor=floor, memory=memory)
    raise ValueError(f"unknown policy {spec!r}; use 'reactive' or 'fsc:M' with M >= 1 (e.g. fsc:2)")


def _logsumexp_last(z: FloatArray) -> FloatArray:
    top = z.max(axis=-1, keepdims=True)
    return top + np.log(np.exp(z - top).sum(axis=-1, keepdims=True))
