from __future__ import annotations

import numpy as np
import pytest

from scarce import estimators as est


@pytest.fixture
def data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    return rng.normal(size=12) * 3, rng.normal(size=12)


def test_is_and_wis_match_their_formulas(data: tuple[np.ndarray, np.ndarray]) -> None:
    lw, r = data
    w = np.exp(lw)
    assert est.importance_sampling(lw, r).value == pytest.approx(np.mean(w * r), rel=1e-12)
    out = est.weighted_importance_sampling(lw, r)
    v = np.sum(w * r) / np.sum(w)
    assert out.value == pytest.approx(v, rel=1e-12)
    np.testing.assert_allclose(out.coef, w * (r - v) / w.sum(), rtol=1e-12)
    assert out.ess == pytest.approx(w.sum() ** 2 / (w**2).sum(), rel=1e-12)


def test_wis_and_ess_are_shift_invariant_and_survive_huge_log_weights(
    data: tuple[np.ndarray, np.ndarray],
) -> None:
    lw, r = data
    base = est.weighted_importance_sampling(lw, r)
    far = est.weighted_importance_sampling(lw - 5000.0, r)  # exp would underflow to 0
    assert far.value == pytest.approx(base.value, rel=1e-12)
    assert far.ess == pytest.approx(base.ess, rel=1e-12)
    assert est.importance_sampling(lw + 10.0, r).value == pytest.approx(
        np.exp(10.0) * est.importance_sampling(lw, r).value, rel=1e-12
    )


def test_zero_weights() -> None:
    lw = np.array([-np.inf, -np.inf])
    out = est.weighted_importance_sampling(lw, np.array([1.0, 2.0]))
    assert out.value == 0.0 and out.ess == 0.0 and np.all(out.coef == 0)
    out = est.weighted_importance_sampling(np.array([-np.inf, 0.0]), np.array([5.0, 2.0]))
    assert out.value == 2.0 and out.ess == 1.0


def test_per_decision_formulas() -> None:
    rng = np.random.default_rng(1)
    lw = np.cumsum(rng.normal(size=(6, 4)), axis=1)
    r = rng.normal(size=(6, 4))
    w = np.exp(lw)
    pdis = est.per_decision_importance_sampling(lw, r)
    assert pdis.value == pytest.approx(np.sum(w * r) / 6, rel=1e-12)
    pdwis = est.weighted_per_decision_importance_sampling(lw, r)
    assert pdwis.value == pytest.approx(np.sum((w * r).sum(0) / w.sum(0)), rel=1e-12)
    # one step of PDIS is IS
    one = est.per_decision_importance_sampling(lw[:, :1], r[:, :1])
    assert one.value == pytest.approx(est.importance_sampling(lw[:, 0], r[:, 0]).value)


def test_mixture_denominator() -> None:
    ll = np.log(np.array([[0.1, 0.3], [0.5, 0.5], [1e-320, 1e-320]]) + 0.0)
    with np.errstate(divide="ignore"):
        expected = np.log(np.array([0.2, 0.5, 1e-320]))
    np.testing.assert_allclose(est.log_mixture_denominator(ll), expected, rtol=1e-9)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((np.zeros(3), np.zeros(4)), r"must both have shape \(N,\); got \(3,\) and \(4,\)"),
        ((np.array([0.0, np.nan]), np.zeros(2)), r"log weights must be finite or -inf"),
        ((np.array([0.0, np.inf]), np.zeros(2)), r"log weights must be finite or -inf"),
    ],
)
def test_bad_input(args: tuple[np.ndarray, np.ndarray], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        est.weighted_importance_sampling(*args)


def test_unknown_estimator_name() -> None:
    with pytest.raises(
        ValueError,
        match=(
            r"unknown estimator 'ips'; choose one of is, wis, pdis, pdwis, pdwis-floor, pdwis-dr$"
        ),
    ):
        est.estimate("ips", np.zeros(2), np.zeros(2))


@pytest.mark.parametrize("name", ["is", "wis"])
def test_compiled_full_history_path_equals_the_reference(name: str) -> None:
    rng = np.random.default_rng(3)
    loglik = rng.normal(size=30) * 5 - 100
    log_den = rng.normal(size=30) * 5 - 100
    r = rng.normal(size=30)
    out, log_mean = est.full_history_estimate(name, loglik, log_den, r)
    ref = est.estimate(name, loglik - log_den, r)
    assert out.value == pytest.approx(ref.value, rel=1e-12)
    np.testing.assert_allclose(out.coef, ref.coef, rtol=1e-10, atol=1e-14 * np.abs(ref.coef).max())
    assert out.ess == pytest.approx(ref.ess, rel=1e-12)
    lw = loglik - log_den
    assert log_mean == pytest.approx(np.log(np.mean(np.exp(lw - lw.max()))) + lw.max())


def test_floored_per_decision_formula() -> None:
    rng = np.random.default_rng(0)
    lw = np.cumsum(rng.normal(0.0, 1.0, size=(6, 4)), axis=1)
    r = rng.normal(size=(6, 4))
    w = np.exp(lw)
    out = est.floored_per_decision_importance_sampling(lw, r)
    total = w.sum(0)
    assert total.min() < 6 < total.max()  # both kinds of step
    base = r.mean(0)
    expected = np.where(total < 6, base + ((r - base) * w).sum(0) / 6, (w * r).sum(0) / total)
    assert out.value == pytest.approx(expected.sum(), rel=1e-12)
    # weights that sum to at least N everywhere: PDWIS exactly
    big = lw - lw.max(axis=0) + np.log(6.0) + 1.0
    plain = est.weighted_per_decision_importance_sampling(big, r)
    assert est.floored_per_decision_importance_sampling(big, r).value == pytest.approx(plain.value)
    # no weight at all: the mean stored reward of every step
    none = est.floored_per_decision_importance_sampling(np.full((6, 4), -np.inf), r)
    assert none.value == pytest.approx(r.mean(0).sum())
