"""Speed of the proxy (issue 3): evaluate vs N, the paper's naive routine, and add.

Load-unload, FSC-2 (marginal memory), T = 100. Prints:

* evaluate (value + gradient) time vs N, and its ratio to one bare forward
  pass over the same data (target at N = 10^4: <= 3x);
* the paper's naive double loop (Table `evaluate`, plain numpy) at N = 500 and
  the speed-up of the cached proxy (target >= 100x);
* the time of one `add` at N and at 2N (target: ratio <= 2.3);
* per-decision estimators (pdwis, pdis, pdwis-dr) against wis on the same N trials
  (target: <= 1.5x), with and without the lower-bound gradient.

    python benchmarks/proxy_speed.py [--max-n 10000] [--only per-decision]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

import scarce
from scarce.policies.kernels import marginal_forward_full
from scarce.policies.likelihood import _blocks, encode

POLICY = scarce.FiniteStateController(5, 2, 2)


def best_time(fn: Callable[[], object], repeats: int = 5) -> float:
    """Smallest wall time of ``repeats`` calls (after one warm-up call)."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def build(n: int, n_policies: int, rng: np.random.Generator) -> tuple[scarce.Proxy, list]:
    """A proxy with ``n`` trials from ``n_policies`` random behaviour policies."""
    env = scarce.make("load-unload")
    proxy = scarce.Proxy(POLICY)
    thetas = []
    per = n // n_policies
    for _ in range(n_policies):
        th = POLICY.random_params(rng)
        proxy.extend(th, scarce.rollouts(env, POLICY, th, per, rng))
        thetas += [th] * per
    return proxy, thetas


def naive_evaluate(
    thetas: list[np.ndarray], exp: scarce.Experience, theta: np.ndarray
) -> tuple[float, np.ndarray]:
    """The paper's Table `evaluate` as written: a double loop over (i, j), plain numpy.

    Phi(h | theta) by a forward recursion over memory in probability space
    (no underflow at T = 100), its derivative by forward-mode accumulation.
    """
    n = len(exp)

    def phi(th: np.ndarray, i: int, grad: bool = False) -> tuple[float, np.ndarray | None]:
        pi = POLICY.probabilities(th)  # (M, O, A, M)
        alpha = np.array([1.0, 0.0])
        dalpha = np.zeros((2, POLICY.n_params)) if grad else None
        sig = pi.reshape(POLICY.shape)
        for o, a in zip(exp.observations[i], exp.actions[i], strict=True):
            b = pi[:, o, a, :]
            if grad:
                assert dalpha is not None
                db = np.zeros((2, 2, POLICY.n_params))
                for m in range(2):
                    for k in range(2):
                        kk = a * 2 + k
                        d = -sig[m, o, kk] * sig[m, o]
                        d[kk] += sig[m, o, kk]
                        idx = np.ravel_multi_index((m, o, 0), POLICY.shape)
                        db[m, k, idx : idx + POLICY.n_choices] = d
                dalpha = np.einsum("m,mkp->kp", alpha, db) + b.T @ dalpha
            alpha = alpha @ b
        return float(alpha.sum()), (dalpha.sum(axis=0) if grad else None)

    den = np.zeros(n)
    for i in range(n):
        for j in range(n):
            den[i] += phi(thetas[j], i)[0]
    value_num, kappa, dphis, ret = 0.0, 0.0, [], exp.returns
    for i in range(n):
        f, df = phi(theta, i, grad=True)
        kappa += f / den[i]
        value_num += ret[i] * f / den[i]
        dphis.append(df)
    value = value_num / kappa
    grad = sum((ret[i] - value) * dphis[i] / den[i] for i in range(n)) / kappa
    return value, np.asarray(grad)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--max-n", type=int, default=10_000)
    parser.add_argument("--naive-n", type=int, default=500)
    parser.add_argument(
        "--only", choices=["per-decision"], help="run only this section (same data and seed)"
    )
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    target = POLICY.random_params(rng)
    if args.only != "per-decision":
        general_sections(args, rng, target)
    per_decision_section(args.max_n, rng, target)


def general_sections(
    args: argparse.Namespace, rng: np.random.Generator, target: np.ndarray
) -> None:
    """Evaluate vs N, the naive routine, and add at N and 2N."""

    print("evaluate (value + gradient) vs N — load-unload, FSC-2, T = 100")
    print(f"{'N':>7} {'evaluate ms':>12} {'forward ms':>11} {'ratio':>6}")
    sizes = [n for n in (100, 1000, 10_000, 100_000) if n <= args.max_n]
    for n in sizes:
        proxy, _ = build(n, min(100, n), rng)
        data = encode(POLICY, proxy.experience)
        alpha = np.empty((n, data.horizon + 1, 2))
        out = np.empty(n)

        def bare(data=data, alpha=alpha, out=out) -> None:  # type: ignore[no-untyped-def]
            # the probabilities and one compiled forward pass: what evaluate needs for its value
            b, _ = _blocks(POLICY.log_probabilities(target))
            marginal_forward_full(data.block, data.lengths, b, alpha, out)

        t_eval = best_time(lambda: proxy.evaluate(target))  # noqa: B023
        t_fwd = best_time(bare)
        print(f"{n:>7} {1e3 * t_eval:>12.2f} {1e3 * t_fwd:>11.2f} {t_eval / t_fwd:>6.2f}")

    n = args.naive_n
    proxy, thetas = build(n, 10, rng)
    exp = proxy.experience
    t0 = time.perf_counter()
    value, grad = naive_evaluate(thetas, exp, target)
    t_naive = time.perf_counter() - t0
    est = proxy.evaluate(target)
    t_fast = best_time(lambda: proxy.evaluate(target))
    agree = abs(est.value - value) <= 1e-9 * max(1.0, abs(value)) and np.allclose(
        est.gradient, grad, rtol=1e-7, atol=1e-10
    )
    print(
        f"\nnaive double loop at N = {n}: {t_naive:.2f} s; proxy.evaluate {1e3 * t_fast:.2f} ms; "
        f"speed-up {t_naive / t_fast:,.0f}x (target >= 100x); results agree: {agree}"
    )

    print("\nadd one trial at N and 2N (distinct behaviour policy each time)")
    env = scarce.make("load-unload")
    times = {}
    for n in (args.max_n // 2, args.max_n):
        proxy, _ = build(n, 100, rng)
        samples = []
        for _ in range(5):
            th = POLICY.random_params(rng)
            ep = scarce.sample(env, POLICY, th, rng)
            t0 = time.perf_counter()
            proxy.add(th, ep)
            samples.append(time.perf_counter() - t0)
        times[n] = min(samples)
        print(f"  N = {n:>6}: {1e3 * times[n]:.2f} ms")
    lo, hi = sorted(times)
    print(f"  ratio add(2N)/add(N) = {times[hi] / times[lo]:.2f} (target <= 2.3)")


def per_decision_section(n: int, rng: np.random.Generator, target: np.ndarray) -> None:
    """Per-decision estimators against WIS on the same ``n`` trials (best of 15 calls each)."""
    print(f"\nper-decision vs full-history estimators at N = {n} (the same trials)")
    wis, _ = build(n, 100, rng)
    exp, thetas_all = wis.experience, wis.behaviour_thetas
    t_wis = best_time(lambda: wis.evaluate(target), 15)
    for name in ("pdwis", "pdwis-floor", "pdis"):
        pd = scarce.Proxy(POLICY, name)
        pd.extend(thetas_all, exp)
        t_pd = best_time(lambda pd=pd: pd.evaluate(target), 15)  # type: ignore[misc]
        t_lcb = best_time(lambda pd=pd: pd.evaluate(target, lcb=1.0))  # type: ignore[misc]
        print(
            f"  {name}: {1e3 * t_pd:.2f} ms ({t_pd / t_wis:.2f}x wis, {1e3 * t_wis:.2f} ms; "
            f"target <= 1.5x); with lcb {1e3 * t_lcb:.2f} ms"
        )
    dr = scarce.Proxy(POLICY, "pdwis-dr")  # numpy composition around two compiled passes
    dr.extend(thetas_all, exp)
    t_dr = best_time(lambda: dr.evaluate(target), 15)
    print(f"  pdwis-dr: {1e3 * t_dr:.2f} ms ({t_dr / t_wis:.2f}x wis; no lcb)")


if __name__ == "__main__":
    main()
