r"""Sample-complexity bounds for likelihood-ratio estimators (paper §5; DESIGN §7).

Natural logarithms throughout. Notation: N trials of horizon T, every action
probability in :math:`[\underline c, \overline c]` (``c_low``, ``c_high``),
returns in :math:`[0, V_{max}]`, and

.. math:: \eta = \max(\overline c^{\,T}, (1 - \underline c)^T)

as in §5. The comparison of §5.1 (a uniform two-action sampling policy) uses
:math:`\eta = 2^T (1 - \underline c)^T` instead: pass ``eta="uniform-two-action"``
(or any positive number) to the functions that take ``eta``.

* :func:`wis_sensitivity` — how far one trajectory can move the WIS estimate;
* :func:`wis_variance_bound` — Devroye's bound on its variance;
* :func:`wis_pac_delta` / :func:`wis_sample_complexity` — McDiarmid's PAC bound
  and its inversion for N;
* :func:`likelihood_ratio_bound`, :func:`reusable_trajectories_bound` — the two
  rows of Table 1.
"""

from __future__ import annotations

import math
from typing import Literal

__all__ = [
    "EtaChoice",
    "eta_value",
    "likelihood_ratio_bound",
    "reusable_trajectories_bound",
    "wis_pac_delta",
    "wis_sample_complexity",
    "wis_sensitivity",
    "wis_variance_bound",
]

EtaChoice = Literal["paper", "uniform-two-action"] | float

#: Largest N the inversion searches before declaring the target unreachable.
MAX_SAMPLES = 10**300


# ------------------------------------------------------------------ checking
def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _horizon(value: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {value!r}")
    return int(value)


def _probability(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return float(value)


def _delta(value: float) -> float:
    if not (isinstance(value, int | float) and 0.0 < value < 1.0):
        raise ValueError(f"delta must be in (0, 1), got {value!r}")
    return float(value)


def _c_pair(c_low: float, c_high: float) -> tuple[float, float]:
    lo = _probability("c_low", c_low)
    hi = _probability("c_high", c_high)
    if not lo < hi:
        raise ValueError(f"c_low must be < c_high, got c_low={lo!r}, c_high={hi!r}")
    return lo, hi


def _samples(n: float) -> float:
    if not (isinstance(n, int | float) and math.isfinite(n) and n >= 1):
        raise ValueError(f"n must be >= 1, got {n!r}")
    return float(n)


def eta_value(horizon: int, c_low: float, c_high: float, eta: EtaChoice = "paper") -> float:
    r""":math:`\eta`: ``"paper"`` gives :math:`\max(\overline c^T, (1-\underline c)^T)` (§5),
    ``"uniform-two-action"`` gives :math:`2^T(1-\underline c)^T` (§5.1); a number is used as is."""
    t = _horizon(horizon)
    lo, hi = _c_pair(c_low, c_high)
    if eta == "paper":
        return max(hi**t, (1.0 - lo) ** t)
    if eta == "uniform-two-action":
        return math.exp(t * (math.log(2.0) + math.log1p(-lo))) if lo < 1 else 0.0
    if isinstance(eta, str):
        raise ValueError(f"eta must be 'paper', 'uniform-two-action' or a number > 0, got {eta!r}")
    return _positive("eta", eta)


# -------------------------------------------------------------------- bounds
def wis_sensitivity(n: float, horizon: int, c_low: float, c_high: float, v_max: float) -> float:
    r"""Largest change of the WIS estimate when one of N trajectories is replaced:

    .. math:: \frac{V_{max}\,\overline c^{\,T}}{N \underline c^{\,T} + \overline c^{\,T}}.
    """
    n = _samples(n)
    t = _horizon(horizon)
    lo, hi = _c_pair(c_low, c_high)
    v = _positive("v_max", v_max)
    return v * hi**t / (n * lo**t + hi**t)


def wis_variance_bound(
    n: float, horizon: int, c_low: float, c_high: float, v_max: float, *, eta: EtaChoice = "paper"
) -> float:
    r"""Devroye's bound on the variance of the WIS estimate (§5):

    .. math:: \mathrm{Var}\,\hat V^{WIS} \le \frac{V_{max}^2\,\eta^4 N}{4 (N + \eta^2)^2}.
    """
    n = _samples(n)
    v = _positive("v_max", v_max)
    e = eta_value(horizon, c_low, c_high, eta)
    return v * v * e**4 * n / (4.0 * (n + e * e) ** 2)


def _log_pac_delta(n: float, epsilon: float, v: float, e: float, covering: float) -> float:
    return math.log(4.0 * covering) - epsilon**2 * (n + e * e) ** 2 / (32.0 * v * v * e**4 * n)


def wis_pac_delta(
    n: float,
    epsilon: float,
    horizon: int,
    c_low: float,
    c_high: float,
    v_max: float,
    covering_number: float,
    *,
    eta: EtaChoice = "paper",
) -> float:
    r"""McDiarmid's bound on the probability that some policy's WIS estimate errs by > ε:

    .. math:: \delta \le 4\,\mathcal N(\Theta, \varepsilon/8)
              \exp\left[-\frac{\varepsilon^2 (N + \eta^2)^2}{32 V_{max}^2 \eta^4 N}\right].

    ``covering_number`` is :math:`\mathcal N(\Theta, \varepsilon/8) \ge 1`. The value
    may exceed 1 (the bound is then vacuous).
    """
    n = _samples(n)
    eps = _positive("epsilon", epsilon)
    v = _positive("v_max", v_max)
    e = eta_value(horizon, c_low, c_high, eta)
    if not covering_number >= 1:
        raise ValueError(f"covering_number must be >= 1, got {covering_number!r}")
    return math.exp(_log_pac_delta(n, eps, v, e, float(covering_number)))


def wis_sample_complexity(
    epsilon: float,
    delta: float,
    horizon: int,
    c_low: float,
    c_high: float,
    v_max: float,
    covering_number: float,
    *,
    eta: EtaChoice = "paper",
) -> int:
    r"""Smallest N with :func:`wis_pac_delta` ≤ ``delta``, by exact integer search.

    :math:`(N + \eta^2)^2 / N` decreases up to :math:`N = \eta^2` and increases
    after it, so the bound on δ is monotone (decreasing) only for
    :math:`N \ge \eta^2`; the search runs there (from ``max(1, ceil(η²))``).
    Raises ``ValueError`` when no N up to 1e300 reaches ``delta``.
    """
    eps = _positive("epsilon", epsilon)
    d = _delta(delta)
    v = _positive("v_max", v_max)
    e = eta_value(horizon, c_low, c_high, eta)
    if not covering_number >= 1:
        raise ValueError(f"covering_number must be >= 1, got {covering_number!r}")
    cov = float(covering_number)
    log_d = math.log(d)

    def ok(n: int) -> bool:
        return _log_pac_delta(float(n), eps, v, e, cov) <= log_d

    lo = max(1, math.ceil(e * e))
    if ok(lo):
        return lo
    hi = lo
    while not ok(hi):
        if hi > MAX_SAMPLES:
            raise ValueError(
                f"no N <= 1e300 brings the WIS PAC bound to delta={d} "
                f"(epsilon={eps}, eta={e:.3g}); loosen epsilon or delta"
            )
        lo, hi = hi, hi * 2
    while hi - lo > 1:  # invariant: not ok(lo), ok(hi)
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _finite_exp(log_value: float) -> float:
    try:
        return math.exp(log_value)
    except OverflowError:
        return math.inf


def likelihood_ratio_bound(
    epsilon: float,
    delta: float,
    horizon: int,
    c_low: float,
    v_max: float,
    metric_entropy: float,
) -> float:
    r"""Table 1, row "likelihood ratio":

    .. math:: N \ge \left(\frac{V_{max}}{\varepsilon}\right)^2 2^{4T} (1-\underline c)^{4T}
              \left(\mathcal K(\Theta) + \log(8/\delta)\right).

    Returns ``inf`` when the value exceeds the float range.
    """
    eps = _positive("epsilon", epsilon)
    d = _delta(delta)
    t = _horizon(horizon)
    lo = _probability("c_low", c_low)
    if lo >= 1.0:
        raise ValueError(f"c_low must be < 1, got {c_low!r}")
    v = _positive("v_max", v_max)
    if not metric_entropy >= 0:
        raise ValueError(f"metric_entropy must be >= 0, got {metric_entropy!r}")
    log_value = (
        2 * math.log(v / eps)
        + 4 * t * math.log(2.0)
        + 4 * t * math.log1p(-lo)
        + math.log(metric_entropy + math.log(8.0 / d))
    )
    return _finite_exp(log_value)


def reusable_trajectories_bound(
    epsilon: float, delta: float, horizon: int, v_max: float, vc_dim: float
) -> float:
    r"""Table 1, row "reusable trajectories" (Kearns, Mansour & Ng):

    .. math:: N \ge \left(\frac{V_{max}}{\varepsilon}\right)^2 2^{2T}\,VC(\Theta)
              \left(T + \log\frac{V_{max}}{\varepsilon} + \log\frac1\delta\right) \log T.

    As printed, the factor :math:`\log T` makes the bound 0 at T = 1.
    Returns ``inf`` when the value exceeds the float range.
    """
    eps = _positive("epsilon", epsilon)
    d = _delta(delta)
    t = _horizon(horizon)
    v = _positive("v_max", v_max)
    vc = _positive("vc_dim", vc_dim)
    inner = t + math.log(v / eps) + math.log(1.0 / d)
    if t == 1:
        return 0.0
    if inner <= 0:
        raise ValueError(
            f"T + log(V_max/epsilon) + log(1/delta) = {inner:.3g} <= 0: the bound is undefined"
        )
    log_value = (
        2 * math.log(v / eps)
        + 2 * t * math.log(2.0)
        + math.log(vc)
        + math.log(inner)
        + math.log(math.log(t))
    )
    return _finite_exp(log_value)
