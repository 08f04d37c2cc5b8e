from __future__ import annotations

import numpy as np
import pytest

from scarce import FiniteStateController, ReactivePolicy, parse_policy
from scarce.policies.likelihood import action_entropy


@pytest.mark.parametrize("m", [1, 2, 3, 4])
@pytest.mark.parametrize("floor", [0.0, 0.2])
def test_probabilities_are_distributions_with_floor(m: int, floor: float) -> None:
    policy = FiniteStateController(5, 2, m, floor=floor)
    theta = policy.random_params(np.random.default_rng(m))
    assert theta.shape == (policy.n_params,) == (m * 5 * 2 * m,)
    p = policy.probabilities(theta)
    assert p.shape == (m, 5, 2, m)
    np.testing.assert_allclose(p.sum(axis=(2, 3)), 1.0, atol=1e-12)
    assert p.min() >= floor / (2 * m) - 1e-15


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("floor", [0.0, 0.3])
def test_params_inverts_probabilities(m: int, floor: float) -> None:
    policy = FiniteStateController(4, 3, m, floor=floor)
    rng = np.random.default_rng(10 + m)
    p = policy.probabilities(policy.random_params(rng))
    np.testing.assert_allclose(policy.probabilities(policy.params(p)), p, rtol=1e-10, atol=1e-14)


def test_zero_probability_maps_to_finite_tiny_logit() -> None:
    policy = ReactivePolicy(2, 3)
    table = np.array([[1.0, 0.0, 0.0], [0.2, 0.0, 0.8]])
    theta = policy.params(table)
    assert np.all(np.isfinite(theta))
    p = policy.probabilities(theta)[0, :, :, 0]
    assert p[0, 1] < 1e-12 and p[1, 1] < 1e-12
    np.testing.assert_allclose(p, table, atol=1e-12)


def test_zero_probability_rejected_with_floor() -> None:
    policy = ReactivePolicy(1, 2, floor=0.2)
    with pytest.raises(ValueError, match=r"below the floor 0.1"):
        policy.params(np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(
        policy.probabilities(policy.params(np.array([[0.9, 0.1]])))[0, 0, :, 0], [0.9, 0.1]
    )


def test_reactive_floor_gives_paper_bandit_interval() -> None:
    policy = ReactivePolicy(1, 2, floor=0.2)
    for theta in ([50.0, -50.0], [-50.0, 50.0]):
        p = policy.probabilities(np.array(theta))[0, 0, 0, 0]
        assert 0.1 - 1e-12 <= p <= 0.9 + 1e-12


def test_random_params_is_uniform_on_the_simplex() -> None:
    # Dirichlet(1) over 2 choices: P(a1) is Uniform(0, 1): mean 1/2, variance 1/12.
    policy = ReactivePolicy(1, 2)
    rng = np.random.default_rng(0)
    p = np.array([policy.probabilities(policy.random_params(rng))[0, 0, 0, 0] for _ in range(4000)])
    assert abs(p.mean() - 0.5) < 4 * np.sqrt(1 / 12 / 4000)
    assert abs(p.var() - 1 / 12) < 0.01


def test_random_params_needs_a_generator() -> None:
    with pytest.raises(TypeError, match=r"numpy\.random\.Generator"):
        ReactivePolicy(1, 2).random_params(0)  # type: ignore[arg-type]


def test_reactive_signature_and_spec() -> None:
    policy = ReactivePolicy(5, 2, 0.1)
    assert policy.floor == 0.1 and policy.n_memory == 1 and policy.spec == "reactive"
    assert FiniteStateController(5, 2, 3).spec == "fsc:3"
    assert parse_policy("fsc:2", 5, 2) == FiniteStateController(5, 2, 2)
    assert parse_policy("reactive", 5, 2) == ReactivePolicy(5, 2)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: FiniteStateController(0, 2), r"n_obs must be a positive integer, got 0"),
        (lambda: FiniteStateController(3, 2, 2, floor=1.0), r"floor must be in \[0, 1\)"),
        (
            lambda: FiniteStateController(3, 2, 2, memory="hidden"),  # type: ignore[arg-type]
            r"memory must be 'marginal' or 'observed'",
        ),
        (
            lambda: FiniteStateController(3, 2, 2).probabilities(np.zeros(5)),
            r"theta must be a vector of length 24 for 2-memory FSC \(O=3, A=2, floor=0\), "
            r"got shape \(5,\)",
        ),
        (
            lambda: FiniteStateController(3, 2, 2).params(np.ones((2, 3, 2, 3))),
            r"probabilities must have shape \(2, 3, 2, 2\)",
        ),
        (
            lambda: ReactivePolicy(2, 2).params(np.array([[0.5, 0.6], [0.5, 0.5]])),
            r"probabilities\[0, 0\] sums to 1.1",
        ),
        (
            lambda: ReactivePolicy(2, 2).params(np.array([[1.5, -0.5], [0.5, 0.5]])),
            r"negative probability",
        ),
        (lambda: parse_policy("lstm", 2, 2), r"unknown policy 'lstm'; use 'reactive' or 'fsc:M'"),
        (lambda: parse_policy("fsc:0", 2, 2), r"unknown policy 'fsc:0'"),
    ],
)
def test_bad_input_is_rejected(call: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()  # type: ignore[operator]


@pytest.mark.parametrize(
    "policy",
    [
        ReactivePolicy(3, 4),
        FiniteStateController(3, 2, 2),
        FiniteStateController(2, 3, 3, floor=0.1),
    ],
    ids=["reactive", "fsc2", "fsc3-floor"],
)
def test_action_entropy_and_its_gradient(policy: FiniteStateController) -> None:
    # the mean entropy of p(a|m,o) = sum over m' of pi(a, m'|m, o): log A for the uniform
    # controller, 0 for a deterministic one (floor 0), gradient = finite differences
    theta = policy.random_params(np.random.default_rng(3))
    h, grad = action_entropy(policy, theta)
    pa = policy.probabilities(theta).sum(axis=-1)
    assert h == pytest.approx(float(-(pa * np.log(pa)).sum(axis=-1).mean()), rel=1e-12)
    assert action_entropy(policy, policy.uniform_params())[0] == pytest.approx(
        np.log(policy.n_actions), rel=1e-12
    )
    if policy.floor == 0.0:
        table = np.zeros((policy.n_memory, policy.n_obs, policy.n_actions, policy.n_memory))
        table[..., 0, 0] = 1.0  # always action 0, memory 0
        sharp = policy.params(table)
        assert action_entropy(policy, sharp)[0] < 1e-9
    step = 1e-6
    fd = np.array(
        [
            (
                action_entropy(policy, theta + step * e)[0]
                - action_entropy(policy, theta - step * e)[0]
            )
            / (2 * step)
            for e in np.eye(policy.n_params)
        ]
    )
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
