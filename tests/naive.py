"""The paper's naive `evaluate` routine (Table `evaluate`), written plainly for tests.

Policy factors are explicit sums over memory sequences (so only for tiny T),
with their derivatives from the chain rule on each product term. Nothing here
is shared with the library's likelihood code.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np

from scarce import Episode, FiniteStateController
from scarce._types import FloatArray
from scarce.envs.model import TabularPOMDP


def _row_softmax(policy: FiniteStateController, theta: np.ndarray) -> np.ndarray:
    z = theta.reshape(policy.shape)
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def phi_and_gradient(
    policy: FiniteStateController, theta: np.ndarray, episode: Episode, steps: int | None = None
) -> tuple[float, np.ndarray]:
    """Φ(h|θ) over the first ``steps`` steps and dΦ/dθ, by explicit sums."""
    sigma = _row_softmax(policy, theta)  # (M, O, K)
    eps, k_all = policy.floor, policy.n_choices
    pi = (1 - eps) * sigma + eps / k_all
    n_mem = policy.n_memory
    t_len = len(episode) if steps is None else steps
    obs, act = episode.observations[:t_len], episode.actions[:t_len]
    if n_mem == 1:
        sequences: Sequence[tuple[int, ...]] = [(0,) * t_len]
    elif policy.memory == "observed":
        sequences = [tuple(int(x) for x in episode.memories[1 : t_len + 1])]
    else:
        sequences = list(itertools.product(range(n_mem), repeat=t_len))
    total = 0.0
    grad = np.zeros(policy.shape)
    for seq in sequences:
        m = int(episode.memories[0]) if policy.memory == "observed" and n_mem > 1 else 0
        p = 1.0
        dlog = np.zeros(policy.shape)
        for t in range(t_len):
            k = int(act[t]) * n_mem + seq[t]
            o = int(obs[t])
            p *= pi[m, o, k]
            # d log pi_k / d z_j = (1 - eps) sigma_k (delta_kj - sigma_j) / pi_k
            row = -(1 - eps) * sigma[m, o, k] * sigma[m, o] / pi[m, o, k]
            row[k] += (1 - eps) * sigma[m, o, k] / pi[m, o, k]
            dlog[m, o] += row
            m = seq[t]
        total += p
        grad += p * dlog
    return total, grad.reshape(-1)


def window_phi(
    policy: FiniteStateController,
    theta: np.ndarray,
    episode: Episode,
    steps: int,
    window: int | None,
) -> tuple[float, np.ndarray]:
    """Likelihood of the decisions in ``(steps - window, steps]`` given those before, and its
    gradient (all of the first ``steps`` if ``window`` is None); a trial's steps past its end
    are no decisions."""
    hi = min(steps, len(episode))
    f, df = phi_and_gradient(policy, theta, episode, hi)
    if window is None:
        return f, df
    lo = min(max(steps - window, 0), len(episode))
    g, dg = phi_and_gradient(policy, theta, episode, lo)
    return f / g, (df * g - f * dg) / g**2


def naive_evaluate(
    policy: FiniteStateController,
    data: Sequence[tuple[np.ndarray, float, Episode]],
    theta: np.ndarray,
    estimator: str = "wis",
    window: int | None = None,
) -> tuple[float, np.ndarray]:
    """Value and gradient of ``theta`` from ``data = [(θ_i, R_i, h_i)]`` by the double loop
    (per-decision estimators with a ``window``: each ratio over the last decisions only)."""
    n = len(data)
    if estimator in ("is", "wis"):
        v_num, kappa = 0.0, 0.0
        phis, dphis, dens, rets = [], [], [], []
        for _, r_i, h_i in data:
            den = 0.0
            for th_j, _, _ in data:  # the inner loop the library caches away
                den += phi_and_gradient(policy, th_j, h_i)[0]
            den /= n
            f, df = phi_and_gradient(policy, theta, h_i)
            phis.append(f)
            dphis.append(df)
            dens.append(den)
            rets.append(r_i)
            kappa += f / den
            v_num += r_i * f / den
        if estimator == "is":
            value = v_num / n
            grad = sum(r * df / d for r, df, d in zip(rets, dphis, dens, strict=True)) / n
            return value, np.asarray(grad)
        value = v_num / kappa
        grad = sum((r - value) * df / d for r, df, d in zip(rets, dphis, dens, strict=True))
        return value, np.asarray(grad) / kappa
    # per-decision: prefix weights with prefix mixture denominators
    t_max = max(len(h) for _, _, h in data)
    value = 0.0
    grad = np.zeros(policy.n_params)
    for t in range(t_max):
        ws, dws, rs = [], [], []
        for _, _, h_i in data:
            den = np.mean([window_phi(policy, th_j, h_i, t + 1, window)[0] for th_j, _, _ in data])
            f, df = window_phi(policy, theta, h_i, t + 1, window)
            ws.append(f / den)
            dws.append(df / den)
            rew = h_i.rewards[t] * h_i.discount**t if t < len(h_i) else 0.0
            rs.append(rew)
        w, dw, r = np.array(ws), np.array(dws), np.array(rs)
        if estimator == "pdis":
            value += float(r @ w) / n
            grad += r @ dw / n
        elif estimator == "pdwis-floor" and w.sum() < n:  # the floor: PDIS around the mean
            base = float(r.mean())
            value += base + float((r - base) @ w) / n
            grad += (r - base) @ dw / n
        else:
            v_t = float(r @ w) / w.sum()
            value += v_t
            grad += (r - v_t) @ dw / w.sum()
    return value, grad


def naive_dr(
    policy: FiniteStateController,
    data: Sequence[tuple[np.ndarray, float, Episode]],
    theta: np.ndarray,
    beta: float = 0.5,
    window: int | None = None,
    q_of: Callable[[int, int], np.ndarray] | None = None,
    u: np.ndarray | None = None,
) -> float:
    r"""``pdwis-dr`` by its definition: explicit prefix weights, the control variate's
    :math:`V_{i,t} = \sum_a \hat Q_{i,t}(a)\,\Phi(h_{<t}, o_t, a)/\Phi(h_{<t})` by
    re-scoring each history with every action at step t, and :math:`\hat Q` by averaging
    returns-to-go per (o, a) times ``beta`` — or ``q_of(i, t)``, trial i's β·Q̂ at step t
    ``(A,)``, if given. ``u`` ``(N,)``: the weight each trial carries in every step's weighted
    sums (1s by default; Q̂ and the mixture denominators do not see it)."""
    u = np.ones(len(data)) if u is None else np.asarray(u, dtype=float)
    n_obs, n_act = policy.n_obs, policy.n_actions
    total, count = np.zeros((n_obs, n_act)), np.zeros((n_obs, n_act))
    for _, _, h in data:
        for t in range(len(h)):
            togo = sum(h.rewards[k] * h.discount ** (k - t) for k in range(t, len(h)))
            total[h.observations[t], h.actions[t]] += togo
            count[h.observations[t], h.actions[t]] += 1
    table = beta * np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    if q_of is None:

        def q_of(i: int, t: int) -> np.ndarray:
            return table[data[i][2].observations[t]]

    def weight(h: Episode, steps: int) -> float:
        den = np.mean([window_phi(policy, th, h, steps, window)[0] for th, _, _ in data])
        return window_phi(policy, theta, h, steps, window)[0] / den

    value = 0.0
    for t in range(max(len(h) for _, _, h in data)):
        before, after, v, x = [], [], [], []
        for i, (_, _, h) in enumerate(data):
            before.append(weight(h, t))
            after.append(weight(h, t + 1))
            if t >= len(h):
                v.append(0.0)
                x.append(0.0)
                continue
            gamma_t = h.discount**t
            a = int(h.actions[t])
            q = q_of(i, t)
            past = phi_and_gradient(policy, theta, h, t)[0]
            alt = 0.0
            for b in range(n_act):
                acts = np.array(h.actions).copy()
                acts[t] = b
                other = Episode(h.observations, acts, h.rewards, h.memories, h.ret, h.discount)
                alt += q[b] * phi_and_gradient(policy, theta, other, t + 1)[0] / past
            v.append(gamma_t * alt)
            x.append(gamma_t * (h.rewards[t] - q[a]))
        wb, wa = u * np.array(before), u * np.array(after)
        value += float(wb @ np.array(v)) / wb.sum() + float(wa @ np.array(x)) / wa.sum()
    return value


def naive_em_step(
    model: TabularPOMDP, variance: float, data: Sequence[Episode], pseudo: float
) -> tuple[TabularPOMDP, float, float, FloatArray]:
    r"""One Baum-Welch step of :func:`scarce.fit_model`'s input-output HMM by enumerating
    every hidden path :math:`s_0 \ldots s_L` of every trial (so only for tiny S and L).

    A path's weight is start(s₀) first_obs(s₀, o₀) Πₜ T(sₜ₊₁|sₜ, aₜ)
    N(rₜ; R[aₜ, sₜ, sₜ₊₁], var) O(oₜ₊₁|aₜ, sₜ₊₁) (no observation after the last step);
    the posterior counts, plus ``pseudo`` on every probability table, give the next model.
    Returns (next model, next variance, the trials' log-likelihood under ``model``, the
    expected visits of each (action, state) under ``model`` ``(A, S)``).
    """
    n_s, n_a, n_o = model.n_states, model.n_actions, model.n_observations
    trans, emit, reward = np.asarray(model.transitions), model.observations, model.rewards[..., 0]
    c0, c_first = np.zeros(n_s), np.full((n_s, n_o), pseudo)
    c_trans, c_r, c_r2 = (np.zeros((n_a, n_s, n_s)) for _ in range(3))
    c_obs = np.full((n_a, n_s, n_o), pseudo)
    loglik, n_steps = 0.0, 0
    for h in data:
        o, a, r, n = h.observations, h.actions, h.rewards, len(h)
        n_steps += n
        paths = list(itertools.product(range(n_s), repeat=n + 1))
        w = np.empty(len(paths))
        for j, p in enumerate(paths):
            x = model.start[p[0]] * model.initial_observations[p[0], o[0]]
            for t in range(n):
                d = r[t] - reward[a[t], p[t], p[t + 1]]
                x *= trans[a[t], p[t], p[t + 1]] * np.exp(-0.5 * d * d / variance)
                if t + 1 < n:
                    x *= emit[a[t], p[t + 1], o[t + 1]]
            w[j] = x
        loglik += np.log(w.sum())
        for p, post in zip(paths, w / w.sum(), strict=True):
            c0[p[0]] += post
            c_first[p[0], o[0]] += post
            for t in range(n):
                c_trans[a[t], p[t], p[t + 1]] += post
                c_r[a[t], p[t], p[t + 1]] += post * r[t]
                c_r2[a[t], p[t], p[t + 1]] += post * r[t] ** 2
                if t + 1 < n:
                    c_obs[a[t], p[t + 1], o[t + 1]] += post
    loglik -= 0.5 * np.log(2 * np.pi * variance) * n_steps
    mean = c_r / (c_trans + 1e-9)
    var = float((c_r2 - 2 * mean * c_r + mean**2 * c_trans).sum()) / n_steps
    fitted = TabularPOMDP(
        start=(c0 + pseudo) / (c0.sum() + pseudo * n_s),
        transitions=(c_trans + pseudo) / (c_trans + pseudo).sum(axis=2, keepdims=True),
        observations=c_obs / c_obs.sum(axis=2, keepdims=True),
        rewards=np.broadcast_to(mean[..., None], (n_a, n_s, n_s, n_o)).copy(),
        initial_observations=c_first / c_first.sum(axis=1, keepdims=True),
        discount=model.discount,
        horizon=model.horizon,
        name="naive",
    )
    return fitted, var, loglik, c_trans.sum(axis=2)
