"""Each bound against the paper's formula evaluated by hand (literal arithmetic)."""

from __future__ import annotations

import math

import pytest

from scarce import bounds


def test_wis_sensitivity_by_hand() -> None:
    # V c_hi^T / (N c_lo^T + c_hi^T) with N=10, T=2, c=(0.1, 0.9), V=5
    expected = 5 * 0.81 / (10 * 0.01 + 0.81)
    assert bounds.wis_sensitivity(10, 2, 0.1, 0.9, 5.0) == pytest.approx(expected, rel=1e-14)
    expected = 1 * 0.6**3 / (7 * 0.2**3 + 0.6**3)
    assert bounds.wis_sensitivity(7, 3, 0.2, 0.6, 1.0) == pytest.approx(expected, rel=1e-14)


def test_wis_variance_bound_by_hand() -> None:
    # eta = max(0.9^2, 0.9^2) = 0.81; V^2 eta^4 N / (4 (N + eta^2)^2)
    eta = 0.81
    expected = 4.0 * eta**4 * 10 / (4 * (10 + eta**2) ** 2)
    assert bounds.wis_variance_bound(10, 2, 0.1, 0.9, 2.0) == pytest.approx(expected, rel=1e-14)
    # asymmetric: c_lo=0.3 -> (1-0.3)^3 = 0.343 > 0.5^3 = 0.125
    eta = 0.343
    expected = 1.0 * eta**4 * 3 / (4 * (3 + eta**2) ** 2)
    assert bounds.wis_variance_bound(3, 3, 0.3, 0.5, 1.0) == pytest.approx(expected, rel=1e-14)


def test_wis_pac_delta_by_hand() -> None:
    # 4 Ncov exp(-eps^2 (N + eta^2)^2 / (32 V^2 eta^4 N)), eta = 0.9 (T=1)
    eta = 0.9
    expected = 4 * 3.0 * math.exp(-(0.5**2) * (20 + eta**2) ** 2 / (32 * 1.0 * eta**4 * 20))
    got = bounds.wis_pac_delta(20, 0.5, 1, 0.1, 0.9, 1.0, 3.0)
    assert got == pytest.approx(expected, rel=1e-13)
    eta2 = 2**4 * 0.9**4  # the comparison section's eta at T = 4, c_lo = 0.1
    expected = 4 * math.exp(-(0.1**2) * (500 + eta2**2) ** 2 / (32 * 4.0 * eta2**4 * 500))
    got = bounds.wis_pac_delta(500, 0.1, 4, 0.1, 0.9, 2.0, 1.0, eta="uniform-two-action")
    assert got == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("epsilon", "delta", "horizon", "v_max", "cov"),
    [
        (0.1, 0.05, 5, 1.0, 10.0),
        (0.01, 0.01, 20, 13.0, 1e6),
        (0.5, 0.2, 1, 2.0, 1.0),
    ],
)
def test_sample_complexity_is_the_smallest_sufficient_n(
    epsilon: float, delta: float, horizon: int, v_max: float, cov: float
) -> None:
    n = bounds.wis_sample_complexity(epsilon, delta, horizon, 0.1, 0.9, v_max, cov)
    assert bounds.wis_pac_delta(n, epsilon, horizon, 0.1, 0.9, v_max, cov) <= delta
    if n > 1:
        assert bounds.wis_pac_delta(n - 1, epsilon, horizon, 0.1, 0.9, v_max, cov) > delta


def test_sample_complexity_with_large_eta() -> None:
    kwargs = {"eta": "uniform-two-action"}
    n = bounds.wis_sample_complexity(0.1, 0.05, 6, 0.1, 0.9, 1.0, 10.0, **kwargs)  # type: ignore[arg-type]
    eta = (2 * 0.9) ** 6
    assert n >= eta**2
    assert bounds.wis_pac_delta(n, 0.1, 6, 0.1, 0.9, 1.0, 10.0, **kwargs) <= 0.05  # type: ignore[arg-type]
    assert bounds.wis_pac_delta(n - 1, 0.1, 6, 0.1, 0.9, 1.0, 10.0, **kwargs) > 0.05  # type: ignore[arg-type]


def test_table_one_rows_by_hand() -> None:
    # likelihood ratio: (V/eps)^2 2^{4T} (1-c)^{4T} (K + log(8/delta))
    expected = (2 / 0.5) ** 2 * 2**12 * 0.9**12 * (3.0 + math.log(8 / 0.1))
    got = bounds.likelihood_ratio_bound(0.5, 0.1, 3, 0.1, 2.0, 3.0)
    assert got == pytest.approx(expected, rel=1e-12)
    # reusable trajectories: (V/eps)^2 2^{2T} VC (T + log(V/eps) + log(1/delta)) log T
    expected = (2 / 0.5) ** 2 * 2**6 * 4 * (3 + math.log(4) + math.log(10)) * math.log(3)
    got = bounds.reusable_trajectories_bound(0.5, 0.1, 3, 2.0, 4)
    assert got == pytest.approx(expected, rel=1e-12)
    assert bounds.reusable_trajectories_bound(0.5, 0.1, 1, 2.0, 4) == 0.0


def test_huge_values_are_inf_not_errors() -> None:
    assert bounds.likelihood_ratio_bound(0.1, 0.1, 1000, 0.0, 1.0, 1.0) == math.inf


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: bounds.likelihood_ratio_bound(0.0, 0.1, 3, 0.1, 1.0, 1.0),
            r"epsilon must be a finite number > 0, got 0.0",
        ),
        (
            lambda: bounds.likelihood_ratio_bound(0.1, 1.0, 3, 0.1, 1.0, 1.0),
            r"delta must be in \(0, 1\), got 1.0",
        ),
        (
            lambda: bounds.wis_sample_complexity(0.1, 0.0, 3, 0.1, 0.9, 1.0, 1.0),
            r"delta must be in \(0, 1\), got 0.0",
        ),
        (
            lambda: bounds.wis_sensitivity(10, 3, 0.5, 0.5, 1.0),
            r"c_low must be < c_high, got c_low=0.5, c_high=0.5",
        ),
        (lambda: bounds.wis_sensitivity(10, 0, 0.1, 0.9, 1.0), r"horizon must be an integer >= 1"),
        (
            lambda: bounds.wis_sensitivity(10, 2, -0.1, 0.9, 1.0),
            r"c_low must be a probability in \[0, 1\], got -0.1",
        ),
        (
            lambda: bounds.wis_sensitivity(10, 2, 0.1, 1.5, 1.0),
            r"c_high must be a probability in \[0, 1\], got 1.5",
        ),
        (lambda: bounds.wis_sensitivity(0, 2, 0.1, 0.9, 1.0), r"n must be >= 1, got 0"),
        (
            lambda: bounds.wis_variance_bound(5, 2, 0.1, 0.9, -1.0),
            r"v_max must be a finite number > 0, got -1.0",
        ),
        (
            lambda: bounds.wis_pac_delta(5, 0.1, 2, 0.1, 0.9, 1.0, 0.5),
            r"covering_number must be >= 1, got 0.5",
        ),
        (
            lambda: bounds.reusable_trajectories_bound(0.1, 0.1, 3, 1.0, 0),
            r"vc_dim must be a finite number > 0, got 0",
        ),
        (
            lambda: bounds.eta_value(3, 0.1, 0.9, "huge"),  # type: ignore[arg-type]
            r"eta must be 'paper', 'uniform-two-action' or a number > 0",
        ),
    ],
)
def test_out_of_domain_inputs(call: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()  # type: ignore[operator]
