r"""``optimize``: the new θ* from the stored trials (paper §3, Table ``learn``).

:class:`FullOptimizer` optimises the proxy estimate fully (L-BFGS-B from the
previous θ*, the best trial's behaviour policy and random restarts), as the
paper does; :class:`GridSearch` is exhaustive over one-dimensional policy
spaces (the bandits); :class:`GradientStep` is REINFORCE's single step;
:class:`AdamStep` climbs the full-history estimate by Adam steps
(``algorithm="proxy-gradient"``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from scipy.optimize import Bounds, minimize

from scarce._types import FloatArray
from scarce._validate import (
    check_non_negative_int,
    check_positive,
    check_positive_int,
    check_probability,
)
from scarce.envs.model import TabularPOMDP
from scarce.fitting import ModelControl
from scarce.planning import climb, exact_value_and_gradient
from scarce.policies.fsc import FiniteStateController
from scarce.policies.likelihood import action_entropy
from scarce.proxy import Estimate, Proxy

__all__ = [
    "AdamStep",
    "FullOptimizer",
    "GradientStep",
    "GridSearch",
    "ModelPlan",
    "Optimize",
    "first_near_max",
    "fitted_model_gradient",
    "fitted_model_plan",
    "fitted_value",
    "is_one_dimensional",
]


class Optimize(Protocol):
    """``optimize``: the new θ* and the proxy's estimate of it."""

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]: ...


@dataclass(frozen=True)
class FullOptimizer:
    r"""Full optimisation of the proxy estimate (paper §3): L-BFGS-B on the logits.

    Starts from the previous θ*, from the behaviour policy of the best return
    seen, and from ``restarts`` uniformly random policies; the best estimate
    wins (the previous θ* is kept unless beaten). Each climb stops after
    ``max_iter`` iterations or when an iteration gains less than ``tol``
    relative to the estimate (scipy's ``ftol``). Logits are boxed to
    ``[-logit_bound, logit_bound]`` so near-deterministic policies stay finite.

    A candidate replaces θ* if its estimate is higher by more than
    ``improvement × max(1, |estimate of θ*|)``, or, within that margin, if it
    puts more absolute weight on the data (larger ``log_mean_weight``). The WIS
    estimate has plateaus — every policy that reproduces the best stored
    trajectories, however unlikely in absolute terms, scores their return —
    and comparing raw estimates lets rounding noise walk θ* along them to
    policies that are far worse in truth; the tie-break walks towards the
    policies that reproduce those trajectories most reliably.

    Two guards against the other failure mode of WIS, an estimate that rests
    on one or two trajectories (paper §6):

    * ``lcb`` = λ > 0 maximises the lower confidence bound
      :math:`\hat V - \lambda\,\widehat{se}` instead of :math:`\hat V`
      (:func:`scarce.estimators.standard_error`); λ = 0 is the paper's optimiser;
    * ``min_ess`` (off by default): a candidate must also have an effective
      sample size of at least ``min(min_ess, ESS of θ*)``.
    """

    restarts: int = 2
    max_iter: int = 60
    logit_bound: float = 10.0
    tol: float = 1e-8
    min_ess: float = 0.0
    improvement: float = 1e-6
    lcb: float = 0.0

    def __post_init__(self) -> None:
        check_non_negative_int("restarts", self.restarts)
        check_positive_int("max_iter", self.max_iter)
        check_positive("logit_bound", self.logit_bound)
        if not 0 < self.tol < 1:
            raise ValueError(f"tol must be in (0, 1), got {self.tol!r}")
        if not self.lcb >= 0:
            raise ValueError(f"lcb must be >= 0, got {self.lcb!r}")

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        policy = proxy.policy
        b = self.logit_bound
        starts = [np.clip(theta_star, -b, b)]
        returns = proxy.experience.returns
        if len(returns):
            best = proxy.behaviour_thetas[int(np.argmax(returns))]
            # logged trials (NaN rows) have no parameters to start from
            if np.all(np.isfinite(best)) and not np.array_equal(best, theta_star):
                starts.append(np.clip(best, -b, b))
        starts += [np.clip(policy.random_params(rng), -b, b) for _ in range(self.restarts)]
        bounds = Bounds(np.full(policy.n_params, -b), np.full(policy.n_params, b))

        lam = self.lcb

        def objective(x: FloatArray) -> tuple[float, FloatArray]:
            est = proxy.evaluate(x, lcb=lam)
            return -est.lower_bound(lam), -est.gradient

        best_theta = starts[0]
        best_est = proxy.evaluate(best_theta, gradient=False)
        ess_floor = min(self.min_ess, best_est.ess)
        for x0 in starts:
            res = minimize(
                objective,
                x0,
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": self.max_iter, "ftol": self.tol, "gtol": 1e-10},
            )
            theta = np.asarray(res.x, dtype=np.float64)
            est = proxy.evaluate(theta, gradient=False)
            top, new = best_est.lower_bound(lam), est.lower_bound(lam)
            margin = self.improvement * max(1.0, abs(top))
            better = new > top + margin or (
                new >= top - margin and est.log_mean_weight > best_est.log_mean_weight + 1e-9
            )
            if better and est.ess >= ess_floor:
                best_theta, best_est = theta, est
        return best_theta, proxy.evaluate(best_theta)


def fitted_model_gradient(proxy: Proxy, theta: FloatArray) -> FloatArray:
    r""":math:`\nabla V_{\hat M}(\theta)`, shape ``(P,)``: the exact gradient of θ's value in
    the model of the proxy's control variate (the known one, or the current fit) over the
    longest stored trial's steps."""
    need = (
        "model_gradient needs the proxy's model control: estimator='pdwis-dr' with "
        "control='model' (a ModelControl), or model_gradient=0"
    )
    horizon = int(proxy.experience.lengths.max())
    return exact_value_and_gradient(control_model(proxy, need), proxy.policy, theta, horizon)[1]


def control_model(proxy: Proxy, need: str) -> TabularPOMDP:
    """The model of the proxy's control variate: the known one, or the current fit to the
    stored trials (refitted if they grew); ``ValueError(need)`` without a model control."""
    control = proxy.control
    if not isinstance(control, ModelControl):
        raise ValueError(need)
    if control.model is not None:
        return control.model
    proxy.model_action_values()  # the fit to the stored trials, refitted if they grew
    fit = proxy.fitted_model
    assert fit is not None
    return fit.model


class ModelPlan(NamedTuple):
    """Result of :func:`fitted_model_plan`: the plan and what the fitted model says of it.

    ``theta``: the best controller found in the fit, shape ``(P,)``; ``value``: its value
    in the fit; ``incumbent``: the value in the fit of the controller planned from.
    """

    theta: FloatArray
    value: float
    incumbent: float


def fitted_model_plan(
    proxy: Proxy,
    theta: FloatArray,
    starts: list[FloatArray],
    bound: float,
    max_iter: int = 100,
    model: TabularPOMDP | None = None,
    from_theta: bool = True,
    anneal: Sequence[float] = (),
) -> ModelPlan:
    r"""Plan in the proxy's fitted model (:func:`control_model`): L-BFGS-B on the fit's
    exact value — infinite-horizon discounted for a discounted fit, else over the longest
    stored trial's steps — with logits boxed to ±``bound``, from ``theta`` and each of
    ``starts`` (each shape ``(P,)``), ``max_iter`` iterations each; the best end wins.
    ``model``: plan in this model instead (e.g. a fit of its own to the stored trials);
    ``from_theta`` False: climb from ``starts`` only, away from ``theta``'s hill of the fit
    (``theta`` is still the incumbent); ``anneal``: L2 weights each climb passes through
    first (:func:`~scarce.planning.climb`)."""
    if model is None:
        model = control_model(proxy, "planning needs the proxy's model control (control='model')")
    horizon = _plan_horizon(proxy, model)
    theta = np.asarray(theta, dtype=np.float64)
    incumbent = fitted_value(proxy, model, theta)
    if not from_theta and not starts:
        raise ValueError("a plan away from theta needs at least one fresh start")
    first = [theta] if from_theta else []
    best, values = climb(
        model, proxy.policy, [*first, *starts], horizon, bound, max_iter, anneal=anneal
    )
    best_value = float(values.max())
    if best_value <= incumbent:  # (θ* may lie outside the box: its climb can end lower)
        best, best_value = theta, incumbent
    return ModelPlan(best, float(best_value), float(incumbent))


def _plan_horizon(proxy: Proxy, model: TabularPOMDP) -> int | None:
    # discounted: the infinite-horizon value, a linear solve (7x cheaper on 4x3 than 90 steps)
    return None if model.discount < 1.0 else int(proxy.experience.lengths.max())


def fitted_value(proxy: Proxy, model: TabularPOMDP | None, theta: FloatArray) -> float:
    """``theta``'s exact value in ``model`` (None: the proxy's fit) as
    :func:`fitted_model_plan` scores a plan."""
    if model is None:
        model = control_model(proxy, "planning needs the proxy's model control (control='model')")
    horizon = _plan_horizon(proxy, model)
    theta = np.asarray(theta, dtype=np.float64)
    return float(exact_value_and_gradient(model, proxy.policy, theta, horizon)[0])


@dataclass(frozen=True)
class GridSearch:
    """Exhaustive optimisation for one-dimensional policy spaces (one observation, two actions).

    The policy is then one number p = P(a1) in [ε/2, 1 − ε/2]; the proxy is
    evaluated on ``points`` evenly spaced values including both ends, and the
    first point within ``1e-9 × max(1, |best|)`` of the best value wins (so a
    flat estimate gives the lowest p, not a point picked by rounding noise).
    For horizon-1 problems (the paper's bandits) the WIS estimate is a ratio
    of functions linear in p, so its maximum lies at an end and the search is
    exact.
    """

    points: int = 101

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        policy = proxy.policy
        if not is_one_dimensional(policy):
            raise ValueError("GridSearch needs a one-observation, two-action reactive policy")
        thetas = _grid(policy, self.points)
        values = proxy.values(thetas)
        best = first_near_max(values)
        return thetas[best], proxy.evaluate(thetas[best])


def first_near_max(values: FloatArray, rtol: float = 1e-9) -> int:
    """Index of the first value within ``rtol × max(1, |max|)`` of the maximum."""
    top = float(np.max(values))
    return int(np.flatnonzero(values >= top - rtol * max(1.0, abs(top)))[0])


@functools.lru_cache(maxsize=16)
def _grid(policy: FiniteStateController, points: int) -> FloatArray:
    lo = policy.min_probability
    p = np.linspace(lo, 1 - lo, points)
    grid = np.stack([policy.params(np.array([[q, 1 - q]])) for q in p])
    grid.setflags(write=False)
    return grid


def is_one_dimensional(policy: FiniteStateController) -> bool:
    """True for a reactive policy with one observation and two actions (the bandits)."""
    return policy.n_memory == 1 and policy.n_obs == 1 and policy.n_actions == 2


@dataclass
class GradientStep:
    r"""One step of gradient ascent on the IS estimate (REINFORCE's ``optimize``).

    Step size :math:`\text{lr} / \sqrt{i}`. With ``baseline`` the returns are
    centred on the running mean of all returns seen so far in the run, which
    lowers the variance without biasing the gradient. The returns seen are
    state: :func:`scarce.learn` calls :meth:`reset` at the start of every run.
    """

    lr: float = 0.1
    baseline: bool = True
    _history: list[float] = field(default_factory=list, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_positive("lr", self.lr)

    def reset(self) -> None:
        """Forget the returns seen (a new run starts)."""
        self._history = []

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        exp = proxy.experience
        self._history.extend(float(r) for r in exp.returns[-1:])
        b = float(np.mean(self._history[:-1])) if self.baseline and len(self._history) > 1 else 0.0
        est = proxy.evaluate(theta_star)
        # IS weight of each stored trial for θ*: Φ(h|θ*) / Φ'(h)
        w = np.exp(proxy.log_weights(theta_star))
        grad = proxy.score(theta_star, w * (exp.returns - b) / len(exp))
        step = self.lr / np.sqrt(i)
        return theta_star + step * grad, Estimate(
            est.value, grad, est.ess, est.n, est.log_mean_weight
        )


@dataclass
class AdamStep:
    r"""Adam steps up the proxy's estimate at θ* (``algorithm="proxy-gradient"``).

    Off-policy policy gradient that keeps every trial: each call takes
    ``steps`` Adam steps (β₁ = ``beta1``, 0.9, and β₂ = ``beta2``, 0.999;
    Kingma & Ba 2015) of size ``lr`` along the gradient of the proxy's
    estimate — the estimator over the mixture of *all* behaviour policies
    tried, paper §3, not only the last trial as REINFORCE — and clips the
    logits to ±``bound``:

    .. math:: m \leftarrow \beta_1 m + (1-\beta_1) g, \quad
              v \leftarrow \beta_2 v + (1-\beta_2) g^2, \quad
              \theta \leftarrow \mathrm{clip}\Big(\theta + \mathrm{lr}\,
              \frac{m / (1-\beta_1^t)}{\sqrt{v / (1-\beta_2^t)} + 10^{-12}},
              \pm\mathrm{bound}\Big).

    θ* stays stochastic (the box keeps every choice's probability above about
    e^{-2·bound}), so each trial, run with θ*, informs about the policies near
    it, and the per-decision weights stay tame. ``entropy`` = τ > 0 adds
    :math:`\tau\,\mathrm{sd}(R)\,\nabla H(\theta)` to each gradient: the mean
    entropy of the action choice (:func:`scarce.policies.likelihood.action_entropy`)
    in the units of the stored returns' spread, against settling early on a
    deterministic policy whose trials all say the same. ``model_gradient`` = α > 0
    (needs the proxy's model control, ``pdwis-dr`` with
    :class:`~scarce.ModelControl`) climbs the blend

    .. math:: g = (1-\alpha)\,\nabla\hat V_{\mathrm{DR}}(\theta)
              + \alpha\,\nabla V_{\hat M}(\theta)

    of the estimate's gradient and the exact gradient of θ's value in the
    fitted model :math:`\hat M` over the trials' horizon
    (:func:`scarce.planning.exact_value_and_gradient`): the model's gradient
    has no sampling noise but the model's bias, the estimate's the reverse —
    a fixed-weight shrinkage of the one toward the other, as MAGIC (Thomas &
    Brunskill 2016) blends model and importance sampling for values.
    ``model_shrink`` = c > 0 chooses α at each step from the data instead, as
    James and Stein's positive-part estimator shrinks toward a target:

    .. math:: \alpha = \min\Big(1, \frac{c\,\mathrm{tr}\,\hat\Sigma}
              {\|\nabla\hat V_{\mathrm{DR}} - \nabla V_{\hat M}\|^2}\Big),

    :math:`\hat\Sigma` the estimate's gradient covariance from
    ``noise_draws`` random sign vectors (:meth:`scarce.Proxy.gradient_noise`):
    a noisy estimate close to the model's leans on the model, a precise one
    far from it keeps its own direction (:attr:`alphas` records each α).
    ``snr`` = c > 0 scales each coordinate's Adam step by
    :math:`g_k^2 / (g_k^2 + c\,\hat\Sigma_{kk})`, so logits whose gradient is
    mostly noise move less (Adam's normalised step otherwise moves every logit
    by about ``lr``, signal or not); ``snr_floor`` = f keeps at least the share
    f of every step, :math:`f + (1 - f)\,g_k^2/(g_k^2 + c\,\hat\Sigma_{kk})`.
    ``model_test`` = z₀ > 0 uses the fitted model as a proposal the trials must
    confirm: the step Adam would take along the model's gradient (rescaled to
    the estimate's gradient's length), d, is taken (the moments fed that
    gradient) if the estimate's slope along
    it is significantly positive,
    :math:`\nabla\hat V_{\mathrm{DR}}\cdot d > z_0\sqrt{d^\top\hat\Sigma d}`
    (:meth:`scarce.GradientNoise.along`), else the estimate's own step
    (:attr:`alphas` records 1 or 0). ``model_fallback`` = c > 0 takes the model's
    step also where the test fails for want of power: the estimate's gradient short
    next to its noise, :math:`\|\nabla\hat V_{\mathrm{DR}}\|^2 \le c\,\mathrm{tr}\,\hat\Sigma`,
    and its slope along d not negative (:attr:`alphas` records ½) — late in a run the
    fitted model's gradient points nearer the true one than a gradient estimated
    from weights that have degenerated along the trials. The estimate returned stays the proxy's.
    The moments and the step count t persist across the trials of a run;
    :func:`scarce.learn` calls :meth:`reset` at the start of each. A gradient
    that is not finite leaves θ* where it is. Offline learning (stored trials,
    none new) is one call, a few steps: to optimise logged data fully use
    ``algorithm="proxy"``.
    """

    lr: float = 0.1
    steps: int = 1
    bound: float = 5.0
    entropy: float = 0.0
    model_gradient: float = 0.0
    model_shrink: float = 0.0
    snr: float = 0.0
    snr_floor: float = 0.0
    noise_draws: int = 8
    model_test: float = 0.0
    model_fallback: float = 0.0
    beta1: float = 0.9
    beta2: float = 0.999
    _m: FloatArray | None = field(default=None, init=False, repr=False, compare=False)
    _v: FloatArray | None = field(default=None, init=False, repr=False, compare=False)
    _t: int = field(default=0, init=False, repr=False, compare=False)
    _alphas: list[float] = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_positive("lr", self.lr)
        check_positive_int("steps", self.steps)
        check_positive("bound", self.bound)
        if not self.entropy >= 0.0:
            raise ValueError(f"entropy must be >= 0, got {self.entropy!r}")
        check_probability("model_gradient", self.model_gradient)
        if not self.model_shrink >= 0.0:
            raise ValueError(f"model_shrink must be >= 0, got {self.model_shrink!r}")
        if self.model_shrink and self.model_gradient:
            raise ValueError(
                "model_gradient fixes the model's share and model_shrink chooses it from the "
                "gradient's noise: pass one of them, the other 0"
            )
        if not self.snr >= 0.0:
            raise ValueError(f"snr must be >= 0, got {self.snr!r}")
        check_probability("snr_floor", self.snr_floor)
        check_positive_int("noise_draws", self.noise_draws)
        for name in ("beta1", "beta2"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)!r}")
        if not self.model_test >= 0.0:
            raise ValueError(f"model_test must be >= 0, got {self.model_test!r}")
        if not self.model_fallback >= 0.0:
            raise ValueError(f"model_fallback must be >= 0, got {self.model_fallback!r}")
        if self.model_fallback and not self.model_test:
            raise ValueError(
                "model_fallback takes the model's step where model_test cannot confirm it: "
                "pass model_test > 0 with it, or model_fallback=0"
            )
        if self.model_test and (self.model_gradient or self.model_shrink or self.snr):
            raise ValueError(
                "model_test chooses between the model's step and the estimate's: pass "
                "model_gradient, model_shrink and snr as 0 with it"
            )

    @property
    def alphas(self) -> tuple[float, ...]:
        """The model's share α in each step of this run (``model_shrink`` or ``model_test``:
        1 confirmed, ½ taken by ``model_fallback``, 0 the estimate's step)."""
        return tuple(self._alphas)

    def reset(self) -> None:
        """Forget the moments (a new run starts)."""
        self._m, self._v, self._t = None, None, 0
        self._alphas = []

    def _noisy_gradient(
        self, proxy: Proxy, theta: FloatArray, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray]:
        """The gradient to climb and the share of each coordinate's step to take."""
        noise = proxy.gradient_noise(theta, rng, draws=self.noise_draws)
        g = noise.gradient
        share = np.ones_like(g)
        if self.snr:  # a coordinate whose gradient is mostly noise moves less
            signal = g * g
            total = signal + self.snr * noise.variance
            share = np.divide(signal, total, out=np.ones_like(g), where=total > 0)
            share = self.snr_floor + (1.0 - self.snr_floor) * share
        if self.model_shrink:
            g_model = fitted_model_gradient(proxy, theta)
            gap = float(np.sum((g - g_model) ** 2))
            c = self.model_shrink * noise.trace
            a = 1.0 if gap <= c else c / gap
            self._alphas.append(a)
            g = g + a * (g_model - g)
        return g, share

    def _moments(self, g: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Adam's moments after one more gradient ``g``, the bias-corrected m̂ and the
        step's denominator √v̂ + 10⁻¹² (the direction is m̂ over it); the state is not changed."""
        assert self._m is not None and self._v is not None
        b1, b2, t = self.beta1, self.beta2, self._t + 1
        m = b1 * self._m + (1 - b1) * g
        v = b2 * self._v + (1 - b2) * g * g
        return m, v, m / (1 - b1**t), np.sqrt(v / (1 - b2**t)) + 1e-12

    def _tested_gradient(
        self, proxy: Proxy, theta: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        """The model's gradient if the trials confirm Adam's step along it, else the estimate's."""
        noise = proxy.gradient_noise(theta, rng, draws=self.noise_draws)
        g = noise.gradient
        g_model = fitted_model_gradient(proxy, theta)
        if not np.all(np.isfinite(g_model)):  # no proposal to test
            self._alphas.append(0.0)
            return g
        # the model's direction at the estimate's length: Adam's moments stay in one scale
        size = float(np.linalg.norm(g_model))
        if size > 0.0:
            g_model = g_model * (float(np.linalg.norm(g)) / size)
        _, _, m_hat, denominator = self._moments(g_model)
        d = m_hat / denominator
        slope, spread = float(g @ d), np.sqrt(noise.along(d))
        share = 1.0 if slope > self.model_test * spread else 0.0
        if not share and self.model_fallback and slope >= 0.0:
            # unconfirmed for want of power: the estimate's gradient short next to its noise
            share = 0.5 if float(g @ g) <= self.model_fallback * noise.trace else 0.0
        self._alphas.append(share)
        return g_model if share else g

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        theta = np.asarray(theta_star, dtype=np.float64).copy()
        if self._m is None or self._v is None:
            self._m, self._v = np.zeros_like(theta), np.zeros_like(theta)
        # the entropy bonus in the returns' own units: the same τ on every problem
        tau = self.entropy * float(np.std(proxy.experience.returns)) if self.entropy else 0.0
        for _ in range(self.steps):
            share: FloatArray | float = 1.0
            if self.model_test:
                g = self._tested_gradient(proxy, theta, rng)
            elif self.model_shrink or self.snr:
                g, share = self._noisy_gradient(proxy, theta, rng)
            else:
                g = proxy.evaluate(theta).gradient  # (fits the model control first, if due)
            if self.model_gradient:
                a = self.model_gradient
                g = (1.0 - a) * g + a * fitted_model_gradient(proxy, theta)
            if tau > 0.0:
                g = g + tau * action_entropy(proxy.policy, theta)[1]
            if not np.all(np.isfinite(g)):
                break
            self._m, self._v, m_hat, denominator = self._moments(g)
            self._t += 1
            theta = np.clip(theta + self.lr * share * m_hat / denominator, -self.bound, self.bound)
        return theta, proxy.evaluate(theta, gradient=False)  # the next call takes the gradient
