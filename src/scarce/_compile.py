"""Whether numba's on-disk cache holds the compiled kernels (so the CLI can say it compiles)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["kernels_cached"]


def _cached(dispatcher: object) -> bool:
    try:
        index = dispatcher._cache._cache_file._index_path  # type: ignore[attr-defined]
    except AttributeError:  # another numba's internals: assume a warm cache, say nothing
        return True
    return Path(index).exists()


def kernels_cached(n_memory: int = 2, estimator: str = "wis") -> bool:
    """True when the rollout, exact-value and proxy kernels of ``estimator`` are compiled on disk.

    The proxy's kernels follow the estimator (:func:`scarce.estimators.spec`): the
    full-history one for ``n_memory`` memory states (``is``, ``wis``, and ``auto``,
    which starts with WIS), the per-decision one, or ``pdwis-dr``'s forward and
    adjoint passes and control variate. A cold cache (a fresh install, a new
    ``NUMBA_CACHE_DIR``) costs several seconds of compilation at the first call.
    """
    from scarce.estimators import spec
    from scarce.exact import _curve_kernel
    from scarce.policies.kernels import _marginal_objective, _pd_objective
    from scarce.sampling import _rollout_kernel

    kind = spec("wis" if estimator == "auto" else estimator)
    kernels = [_rollout_kernel, _curve_kernel]
    if kind.control:  # pdwis-dr: the forward and adjoint passes and the control variate's
        from scarce.policies.control import _adjoint, _values
        from scarce.policies.kernels import marginal_adjoint, marginal_forward

        kernels += [marginal_forward, marginal_adjoint, _values, _adjoint]
    else:
        proxy = _pd_objective(n_memory) if kind.per_decision else _marginal_objective(n_memory)
        kernels.append(proxy)
    return all(_cached(d) for d in kernels)
