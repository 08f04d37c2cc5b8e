"""The one set of argument checks: each raises ``ValueError`` naming the argument and value."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "check_non_negative_int",
    "check_positive",
    "check_positive_int",
    "check_probability",
    "check_trial_counts",
]


def check_probability(name: str, value: Any) -> None:
    """``value`` is a number in [0, 1]."""
    if not (0.0 <= float(value) <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")


def check_positive(name: str, value: Any) -> None:
    """``value`` is a number > 0."""
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def check_positive_int(name: str, value: Any) -> None:
    """``value`` is an integer >= 1 (an integral float such as 3.0 passes)."""
    if int(value) != value or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def check_non_negative_int(name: str, value: Any) -> None:
    """``value`` is an integer >= 0."""
    if int(value) != value or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")


def check_trial_counts(name: str, values: Any) -> tuple[int, ...]:
    """``values`` as a tuple of positive integers, trial counts such as ``(25, 40, 60)``."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (tuple, list)):
        raise ValueError(
            f"{name} must be a tuple of trial counts such as (25, 40, 60), got {values!r}"
        )
    for n in values:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(
                f"{name} must hold positive integers (the trial count at which to plan), "
                f"got {n!r} in {values!r}"
            )
    return tuple(int(n) for n in values)
