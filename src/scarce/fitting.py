r"""A POMDP fitted to trials: an input-output hidden Markov model learned by EM.

The model has ``n_states`` hidden states that need not be the problem's: a
start distribution, a first-observation distribution ``(S, O)``, transitions
``T[a, s, s']``, observations ``O[a, s', o]`` (what is seen after acting *a*
and arriving in *s'*), and the reward as a Gaussian emission with mean
``R[a, s, s']`` and one variance. :func:`fit_model` runs Baum-Welch with the
actions as inputs (Bengio & Frasconi 1995) — the scaled forward-backward pass,
then the expected counts — with a small pseudo-count on every table so no row
is empty. EM never lowers the trials' likelihood (``tests/test_fitting.py``).

The fitted model is not learned *from* (an optimiser would exploit its errors:
``benchmarks/model_pilot.py``): it serves as the doubly-robust control variate
of ``pdwis-dr`` (``Proxy(..., control=ModelControl())``), whose weights keep the
estimate honest however wrong the model is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from scarce._types import FloatArray
from scarce._validate import check_non_negative_int, check_positive_int
from scarce.envs.model import TabularPOMDP
from scarce.experience import Experience

__all__ = ["FittedModel", "ModelControl", "fit_model", "fit_models"]

#: Pseudo-count added to every probability table's expected counts.
PSEUDO = 1e-3
#: The model control fits afresh (``ModelControl.restarts``) once the trials grow by this factor.
RESTART_GROWTH = 1.5
#: A history start's tables are this share a random start's (so its restarts differ).
HISTORY_NOISE = 0.2
#: Lloyd iterations of the weighted k-means that clusters a history start's suffixes.
KMEANS_ITER = 30


@dataclass(frozen=True)
class ModelControl:
    """``pdwis-dr``'s control variate from a model fitted to the stored trials.

    ``states``: hidden states of the fitted model (12, chosen on the tuning
    seeds of issue 15; 8 before); ``first_iterations`` EM
    steps on a fit from random starts, ``iterations`` on each refit
    (warm-started from the last fit when trials are added); ``restarts``:
    how many random starts each fresh fit tries (the one of highest
    likelihood kept), on the first trial and again whenever the trials have
    grown by half since the last fresh fit, the warm-started refit competing
    too — EM warm-started from a fit on a few trials stays in that fit's
    local optimum (``restarts=0``: the first fit only, one start);
    ``seed``: the random starts'; ``lean``: how far each random start's
    observation rows lean to one observation per state (:func:`fit_models`; 0:
    plain random starts); ``history``: d > 0 starts EM instead from the trials'
    histories clustered by their last d steps (:func:`fit_models`; 0: random
    starts); ``weight``: β, the control variate's
    coefficient (the table's is ½). ``model``: a known model to use instead
    of fitting one (e.g. the true one, for the ceiling of what a fitted
    model can give; the fitting fields are then unused).
    """

    states: int = 12
    iterations: int = 10
    first_iterations: int = 20
    restarts: int = 3
    seed: int = 0
    weight: float = 1.0
    lean: float = 0.0
    history: int = 0
    model: TabularPOMDP | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_positive_int("states", self.states)
        check_positive_int("iterations", self.iterations)
        check_positive_int("first_iterations", self.first_iterations)
        check_non_negative_int("restarts", self.restarts)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed must be an int, got {self.seed!r}")
        if not 0.0 <= self.weight <= 1.0:
            raise ValueError(f"weight must be in [0, 1], got {self.weight!r}")
        check_lean("lean", self.lean)
        check_history("history", self.history, self.lean)


class FittedModel(NamedTuple):
    """Result of :func:`fit_model`.

    ``model``: the fitted POMDP (``discount`` the trials', ``horizon`` their
    longest length; rewards the same for every next observation);
    ``reward_variance``: the Gaussian reward emission's variance;
    ``log_likelihood``: the trials' log-likelihood under the model as it was
    before the last M step (the reward as a density); ``visits``: the expected
    number of times each action was taken in each hidden state, ``(A, S)``, under
    the same model (how much the trials say about each of the model's rows).
    """

    model: TabularPOMDP
    reward_variance: float
    log_likelihood: float
    visits: FloatArray | None = None


def check_lean(name: str, lean: float) -> None:
    """``lean`` must be a number in [0, 1)."""
    if (
        isinstance(lean, bool)
        or not isinstance(lean, (int, float, np.floating))
        or not 0.0 <= lean < 1.0
    ):
        raise ValueError(
            f"{name} must be in [0, 1) (0: plain random starts; 0.5: each state's observation "
            f"rows half one observation), got {lean!r}"
        )


def check_history(name: str, history: int, lean: float = 0.0) -> None:
    """``history`` must be an int >= 0, and not combined with leaning random starts."""
    if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or history < 0:
        raise ValueError(
            f"{name} must be an int >= 0 (0: random starts; d: the trials' histories "
            f"clustered by their last d steps), got {history!r}"
        )
    if history and lean:
        raise ValueError(
            f"{name}={history} starts EM from the trials' histories, which lean={lean!r} does "
            "not apply to: set one of them to 0"
        )


def _random_start(
    n_states: int,
    n_obs: int,
    n_actions: int,
    rng: np.random.Generator,
    scale: float,
    lean: float = 0.0,
) -> tuple[FloatArray, ...]:
    """Random tables to start EM from; with ``lean`` > 0 each state's observation rows are
    ``(1 - lean)`` times a random row plus ``lean`` times one observation, ``s mod O`` (no
    more draws: ``lean=0`` is the plain random start)."""
    s, a, o = n_states, n_actions, n_obs
    tables = (  # drawn in this order, lean or not
        rng.dirichlet(np.ones(s)),
        rng.dirichlet(np.ones(o), size=s),
        rng.dirichlet(np.ones(s), size=(a, s)),
        rng.dirichlet(np.ones(o), size=(a, s)),
        0.1 * scale * rng.standard_normal((a, s, s)),
        np.array(scale**2),
    )
    if not lean:
        return tables
    peak = np.eye(o)[np.arange(s) % o]  # (S, O): state s leans to observation s mod O
    first, first_obs, trans, emit, reward, var = tables
    return (
        first,
        (1.0 - lean) * first_obs + lean * peak,
        trans,
        (1.0 - lean) * emit + lean * peak[None],
        reward,
        var,
    )


def _history_starts(
    experience: Experience,
    valid: np.ndarray,
    n_states: int,
    n_obs: int,
    n_actions: int,
    rng: np.random.Generator,
    scale: float,
    depth: int,
    restarts: int,
) -> list[tuple[FloatArray, ...]]:
    r"""EM starts from the trials' own histories, one per restart.

    Each step's suffix — its observation and the ``depth`` (action, observation) pairs
    before it — is a key; the keys are clustered into ``n_states`` by weighted k-means
    (k-means++ seeding from ``rng``, fresh for each restart) on what follows them: the
    next observation's frequencies after each action, smoothed toward all keys', beside
    the key's own observation. Every step then takes its key's cluster as its hidden
    state, the tables are counted from those states (plus ``PSEUDO``), and mixed
    ``HISTORY_NOISE`` of the way to a random start. Histories that predict alike start as
    one state, so EM begins near a model whose states carry what the trials remember
    (histories are alike when their futures are, as in predictive-state and spectral
    learning of HMMs), not at a random one.
    """
    obs, act, rew = experience.observations, experience.actions, experience.rewards
    n, t_max = obs.shape
    steps = np.arange(t_max)[None, :]
    cols = [np.where(valid, obs, 0)]
    for j in range(1, depth + 1):  # the pair j steps back, 0 before the trial's start
        back = (steps >= j) & valid
        pair = np.roll(act, j, axis=1) * n_obs + np.roll(obs, j, axis=1) + 1
        cols.append(np.where(back, pair, 0))
    keys, inverse = np.unique(np.stack(cols, axis=-1)[valid], axis=0, return_inverse=True)
    key = np.zeros((n, t_max), dtype=np.int64)
    key[valid] = inverse.reshape(-1)
    n_keys = keys.shape[0]
    nxt = np.zeros_like(valid)
    nxt[:, :-1] = valid[:, 1:]  # steps followed by an observation
    o_next = np.roll(obs, -1, axis=1)
    follow = np.zeros((n_keys, n_actions, n_obs))
    np.add.at(follow, (key[nxt], act[nxt], o_next[nxt]), 1.0)
    weight = follow.sum(axis=(1, 2)) + 1.0
    overall = follow.sum(axis=0) + PSEUDO
    overall /= overall.sum(axis=1, keepdims=True)
    predict = (follow + overall[None]) / (follow.sum(axis=2, keepdims=True) + 1.0)
    features = np.concatenate(
        [predict.reshape(n_keys, -1), 2.0 * np.eye(n_obs)[keys[:, 0]]], axis=1
    )
    last = valid & ~nxt
    tried = np.bincount(act[valid], minlength=n_actions)
    mean_reward = np.zeros(n_actions)  # each action's, where no step of a cell shows one
    np.divide(
        np.bincount(act[valid], weights=rew[valid], minlength=n_actions),
        tried,
        out=mean_reward,
        where=tried > 0,
    )
    variance = np.array(max(float(np.var(rew[valid])), (0.02 * scale) ** 2))
    s = n_states
    starts = []
    for _ in range(restarts):
        label = _weighted_kmeans(features, weight, min(s, n_keys), rng)
        z = np.where(valid, label[key], 0)
        z_next = np.roll(z, -1, axis=1)
        first = np.bincount(z[:, 0], minlength=s) + PSEUDO
        first_obs = np.full((s, n_obs), PSEUDO)
        np.add.at(first_obs, (z[:, 0], obs[:, 0]), 1.0)
        trans = np.full((n_actions, s, s), PSEUDO)
        np.add.at(trans, (act[nxt], z[nxt], z_next[nxt]), 1.0)
        emit = np.full((n_actions, s, n_obs), PSEUDO)
        np.add.at(emit, (act[nxt], z_next[nxt], o_next[nxt]), 1.0)
        r_sum, r_count = np.zeros((n_actions, s, s)), np.zeros((n_actions, s, s))
        np.add.at(r_sum, (act[nxt], z[nxt], z_next[nxt]), rew[nxt])
        np.add.at(r_count, (act[nxt], z[nxt], z_next[nxt]), 1.0)
        np.add.at(r_sum, (act[last], z[last]), rew[last][:, None])  # next state unseen
        np.add.at(r_count, (act[last], z[last]), 1.0)
        reward = np.where(r_count > 0, r_sum / np.maximum(r_count, 1.0), mean_reward[:, None, None])
        hard = (
            first / first.sum(),
            first_obs / first_obs.sum(axis=1, keepdims=True),
            trans / trans.sum(axis=2, keepdims=True),
            emit / emit.sum(axis=2, keepdims=True),
        )
        noise = _random_start(s, n_obs, n_actions, rng, scale)
        mixed = tuple(
            (1.0 - HISTORY_NOISE) * h + HISTORY_NOISE * r
            for h, r in zip(hard, noise[:4], strict=True)
        )
        starts.append((*mixed, reward, variance))
    return starts


def _weighted_kmeans(
    features: FloatArray, weight: FloatArray, k: int, rng: np.random.Generator
) -> np.ndarray:
    """Cluster labels ``(K,)`` of the rows of ``features`` ``(K, F)`` into ``k`` clusters:
    k-means++ seeding by ``weight`` ``(K,)``, then ``KMEANS_ITER`` weighted Lloyd steps."""
    centers = features[[rng.choice(len(weight), p=weight / weight.sum())]]
    for _ in range(1, k):
        gap = ((features[:, None] - centers[None]) ** 2).sum(axis=2).min(axis=1) * weight
        pick = (
            rng.choice(len(weight), p=gap / gap.sum())
            if gap.sum() > 0
            else rng.integers(len(weight))
        )
        centers = np.vstack([centers, features[pick]])
    label = np.zeros(len(weight), dtype=np.int64)
    for _ in range(KMEANS_ITER):
        label = ((features[:, None] - centers[None]) ** 2).sum(axis=2).argmin(axis=1)
        mass = np.bincount(label, weights=weight, minlength=k)
        sums = np.zeros_like(centers)
        np.add.at(sums, label, weight[:, None] * features)
        moved = np.where(mass[:, None] > 0, sums / np.maximum(mass, 1e-300)[:, None], centers)
        if np.allclose(moved, centers):
            break
        centers = moved
    return label


@njit(cache=True)
def _step_factors(base, emit_obs, code_reward, code_act, code_obs, fac, fac_t):  # type: ignore[no-untyped-def]
    """fac[u, s, s'] = base[k, a, s, s'] O(o'|a, s') + 1e-200 for each step code u = (k, a, o')
    (``base`` holds T(s'|s, a) N(r_k; R[a, s, s'], var), scaled so the largest reward term
    is 1; no observation term at a trial's last step, o' = -1); ``fac_t`` its transpose."""
    n_s = fac.shape[1]
    for u in range(fac.shape[0]):
        k_r, a, o = code_reward[u], code_act[u], code_obs[u]
        for s in range(n_s):
            for k in range(n_s):
                e = emit_obs[a, k, o] if o >= 0 else 1.0
                x = base[k_r, a, s, k] * e + 1e-200
                fac[u, s, k] = x
                fac_t[u, k, s] = x


@njit(cache=True)
def _e_step(code, obs0, lengths, code_shift, start, first_obs, fac, fac_t, out0, out_first, gram):  # type: ignore[no-untyped-def]
    r"""One scaled forward-backward pass over every trial; returns the trials' log-likelihood
    (without the Gaussian's normaliser).

    Adds the start posteriors to ``out0`` (S,) and ``out_first`` (S, O), and to
    ``gram[u]`` (U, S, S) the sum, over the steps of code ``u``, of
    :math:`\hat\alpha_t(s) \hat\beta_{t+1}(s') / c_{t+1}`: the step's posterior
    :math:`\xi_t(s, s')` is that times ``fac[u, s, s']``, so the transition, reward and
    observation counts follow once per code (:func:`_counts`), not once per step.
    ``code[i, t]`` indexes the step's factor ``fac[u]`` (``fac_t`` its transpose), whose
    reward term is scaled by ``exp(-code_shift[u])``."""
    n, t_max = code.shape
    n_s = start.shape[0]
    alpha = np.empty((t_max + 1, n_s))
    beta = np.empty((t_max + 1, n_s))
    c = np.empty(t_max + 1)
    loglik = 0.0
    for i in range(n):
        length = lengths[i]
        o0 = obs0[i]
        z = 0.0
        for s in range(n_s):
            alpha[0, s] = start[s] * first_obs[s, o0]
            z += alpha[0, s]
        c[0] = z
        for s in range(n_s):
            alpha[0, s] /= z
        loglik += np.log(z)
        for t in range(length):
            u = code[i, t]
            loglik += code_shift[u]
            z = 0.0
            for k in range(n_s):
                acc = 0.0
                for s in range(n_s):
                    acc += alpha[t, s] * fac_t[u, k, s]
                alpha[t + 1, k] = acc
                z += acc
            z += 1e-300
            c[t + 1] = z
            loglik += np.log(z)
            for k in range(n_s):
                alpha[t + 1, k] /= z
        for s in range(n_s):
            beta[length, s] = 1.0
        for t in range(length - 1, -1, -1):
            u = code[i, t]
            inv = 1.0 / c[t + 1]
            for s in range(n_s):
                acc = 0.0
                for k in range(n_s):
                    acc += fac[u, s, k] * beta[t + 1, k]
                beta[t, s] = acc * inv
                ai = alpha[t, s] * inv
                for k in range(n_s):
                    gram[u, s, k] += ai * beta[t + 1, k]
        for s in range(n_s):
            g = alpha[0, s] * beta[0, s]
            out0[s] += g
            out_first[s, o0] += g
    return loglik


@njit(cache=True)
def _counts(fac, gram, code_act, code_obs, code_r, out_trans, out_obs, out_r, out_r2):  # type: ignore[no-untyped-def]
    """Adds each code's posterior ξ = fac ⊙ gram to the transition counts of its action,
    its reward r and r² times ξ to the reward sums, and ξ's column sums (the next state's
    posterior) to the counts of its next observation."""
    n_s = fac.shape[1]
    for u in range(fac.shape[0]):
        a, o, r = code_act[u], code_obs[u], code_r[u]
        for s in range(n_s):
            for k in range(n_s):
                x = fac[u, s, k] * gram[u, s, k]
                out_trans[a, s, k] += x
                out_r[a, s, k] += x * r
                out_r2[a, s, k] += x * r * r
                if o >= 0:
                    out_obs[a, k, o] += x


def fit_model(
    experience: Experience,
    n_obs: int,
    n_actions: int,
    *,
    n_states: int = 8,
    iterations: int = 20,
    rng: np.random.Generator | None = None,
    start: FittedModel | None = None,
    restarts: int = 1,
    lean: float = 0.0,
    history: int = 0,
) -> FittedModel:
    r"""Fit an input-output HMM of ``n_states`` states to ``experience`` by ``iterations`` EM steps.

    Starts from ``start`` (a previous fit, e.g. on fewer trials) if given, else
    from ``restarts`` random starts drawn in turn with ``rng`` (required then),
    leaning by ``lean`` or from the trials' histories (``history``, :func:`fit_models`),
    keeping the fit of highest likelihood
    (:func:`fit_models` keeps them all).
    Observations must be in ``[0, n_obs)`` and actions in ``[0, n_actions)``.
    """
    return fit_models(
        experience,
        n_obs,
        n_actions,
        n_states=n_states,
        iterations=iterations,
        rng=rng,
        start=start,
        restarts=restarts,
        lean=lean,
        history=history,
    )[0]


def fit_models(
    experience: Experience,
    n_obs: int,
    n_actions: int,
    *,
    n_states: int = 8,
    iterations: int = 20,
    rng: np.random.Generator | None = None,
    start: FittedModel | None = None,
    restarts: int = 1,
    lean: float = 0.0,
    history: int = 0,
) -> tuple[FittedModel, ...]:
    r"""Fits of an input-output HMM of ``n_states`` states to ``experience``, ``iterations`` EM
    steps from each start, likeliest first (ties in the order of the starts).

    Starts from ``start`` (a previous fit, e.g. on fewer trials) if given, else
    from ``restarts`` random starts drawn in turn with ``rng`` (required then),
    one fit each; ``lean`` in [0, 1): how far each random start's observation rows lean
    to one observation per state (state *s* to observation *s* mod ``n_obs``), so that EM
    begins from states that tell the observations apart — on 4x3 its fits are likelier
    and their plans better than from plain random starts, whose EM stays in local optima
    far below the true model's likelihood (issue 15). ``history`` d > 0: each start is
    instead the trials' histories clustered by their last d steps into states (a fresh
    clustering per restart; ``_history_starts``), which on 4x3 reaches likelier fits still
    and plans near the true model's. Observations must be in
    ``[0, n_obs)`` and actions in ``[0, n_actions)``.
    """
    check_positive_int("iterations", iterations)
    check_positive_int("restarts", restarts)
    check_lean("lean", lean)
    check_history("history", history, lean)
    obs, act, rew, lengths = (
        experience.observations,
        experience.actions,
        experience.rewards,
        experience.lengths,
    )
    n, t_max = obs.shape
    if n == 0:
        raise ValueError("fit_model needs at least one trial")
    valid = np.arange(t_max)[None, :] < lengths[:, None]
    if obs[valid].max(initial=0) >= n_obs or act[valid].max(initial=0) >= n_actions:
        raise ValueError(
            f"the trials' observations or actions do not fit {n_obs} observations and "
            f"{n_actions} actions"
        )
    scale = float(np.ptp(rew[valid])) + 1.0 if valid.any() else 1.0
    if start is None:
        check_positive_int("n_states", n_states)
        if rng is None:
            raise ValueError("fit_model needs rng for its random start (or a previous fit)")
        if history:
            starts = _history_starts(
                experience, valid, n_states, n_obs, n_actions, rng, scale, history, restarts
            )
        else:
            starts = [
                _random_start(n_states, n_obs, n_actions, rng, scale, lean) for _ in range(restarts)
            ]
    else:
        m = start.model
        if m.n_observations != n_obs or m.n_actions != n_actions:
            raise ValueError("start was fitted for other observations or actions")
        starts = [
            (
                m.start,
                m.initial_observations,
                np.asarray(m.transitions),
                m.observations,
                m.rewards[..., 0],
                np.array(start.reward_variance),
            )
        ]
    steps = _Steps.of(experience, valid, scale)
    fits = [_em(steps, tables, iterations) for tables in starts]
    return tuple(sorted(fits, key=lambda fit: fit.log_likelihood, reverse=True))


class _Steps(NamedTuple):
    """The trials as the E step reads them: each step by its code ``code[i, t]`` (0 past
    each end) into the distinct (reward index, action, next observation) triples
    ``code_reward``, ``code_act``, ``code_obs`` (-1 at a trial's last step)."""

    obs0: np.ndarray
    lengths: np.ndarray
    r_values: FloatArray
    code: np.ndarray
    code_reward: np.ndarray
    code_act: np.ndarray
    code_obs: np.ndarray
    n_steps: int
    min_var: float
    discount: float

    @classmethod
    def of(cls, experience: Experience, valid: np.ndarray, scale: float) -> _Steps:
        rew = np.where(valid, experience.rewards, 0.0)
        r_values, r_index = np.unique(rew, return_inverse=True)
        nxt = np.zeros_like(valid)
        nxt[:, :-1] = valid[:, 1:]
        o_next = np.where(nxt, np.roll(experience.observations, -1, axis=1), -1)
        triples = np.stack([r_index.reshape(rew.shape), experience.actions, o_next], axis=-1)
        distinct, inverse = np.unique(triples[valid], axis=0, return_inverse=True)
        code = np.zeros(rew.shape, dtype=np.int64)
        code[valid] = inverse.reshape(-1)
        code_reward, code_act, code_obs = (
            np.ascontiguousarray(distinct[:, j], dtype=np.int64) for j in range(3)
        )
        return cls(
            np.ascontiguousarray(experience.observations[:, 0], dtype=np.int64),
            np.ascontiguousarray(experience.lengths, dtype=np.int64),
            r_values,
            code,
            code_reward,
            code_act,
            code_obs,
            int(valid.sum()),
            (0.02 * scale) ** 2 + 1e-12,
            experience.discount,
        )


def _em(d: _Steps, tables: tuple[FloatArray, ...], iterations: int) -> FittedModel:
    """``iterations`` EM steps from ``tables`` (start, first observation, transitions,
    observations, reward means, reward variance)."""
    n_actions, n_states, n_obs = tables[3].shape
    first, first_obs, trans, emit_obs, reward, var = (np.array(x, dtype=np.float64) for x in tables)
    r_values, n_steps = d.r_values, d.n_steps
    code_r = r_values[d.code_reward]
    fac = np.empty((d.code_act.shape[0], n_states, n_states))
    fac_t = np.empty_like(fac)
    loglik = -np.inf
    for _ in range(iterations):
        c0 = np.zeros(n_states)
        c_first = np.full((n_states, n_obs), PSEUDO)
        c_trans = np.zeros((n_actions, n_states, n_states))
        c_obs = np.full((n_actions, n_states, n_obs), PSEUDO)
        c_r, c_r2 = np.zeros_like(c_trans), np.zeros_like(c_trans)
        gram = np.zeros_like(fac)
        v = float(var)
        log_r = -0.5 * (r_values[:, None, None, None] - reward[None]) ** 2 / v  # (K, A, S, S)
        shift = log_r.max(axis=(2, 3))  # per reward and action: no underflow
        base = trans[None] * np.exp(log_r - shift[..., None, None])
        _step_factors(base, emit_obs, d.code_reward, d.code_act, d.code_obs, fac, fac_t)
        loglik = _e_step(
            d.code,
            d.obs0,
            d.lengths,
            shift[d.code_reward, d.code_act],
            first,
            first_obs,
            fac,
            fac_t,
            c0,
            c_first,
            gram,
        )
        _counts(fac, gram, d.code_act, d.code_obs, code_r, c_trans, c_obs, c_r, c_r2)
        loglik -= 0.5 * np.log(2 * np.pi * v) * n_steps
        first = (c0 + PSEUDO) / (c0.sum() + PSEUDO * n_states)
        first_obs = c_first / c_first.sum(axis=1, keepdims=True)
        weight = c_trans + 1e-9
        trans = (c_trans + PSEUDO) / (c_trans + PSEUDO).sum(axis=2, keepdims=True)
        emit_obs = c_obs / c_obs.sum(axis=2, keepdims=True)
        reward = c_r / weight
        # sum of xi (r - R)^2 from the sufficient statistics
        err = c_r2 - 2 * reward * c_r + reward**2 * c_trans
        var = np.array(max(float(err.sum()) / n_steps, d.min_var))
    model = TabularPOMDP(
        start=first,
        transitions=trans,
        observations=emit_obs,
        rewards=np.broadcast_to(reward[..., None], (*reward.shape, n_obs)).copy(),
        initial_observations=first_obs,
        discount=d.discount,
        horizon=int(d.lengths.max()),
        name="fitted",
    )
    # the last E step's visits of each (action, state), under the model the likelihood is of
    return FittedModel(model, float(var), loglik, c_trans.sum(axis=2))
