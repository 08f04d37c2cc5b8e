"""Figures. Imported only by the CLI and experiment scripts (the library core never plots)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from scarce import bounds

__all__ = ["plot_bounds"]


def plot_bounds(
    path: str | Path,
    *,
    epsilon: float,
    delta: float,
    v_max: float,
    c_low: float,
    metric_entropy: float,
    vc_dim: float,
    max_horizon: int = 30,
) -> Path:
    """Both Table-1 bounds (log scale) against the horizon T = 1..``max_horizon``; a PNG."""
    horizons = np.arange(1, max_horizon + 1)
    lr = [bounds.likelihood_ratio_bound(epsilon, delta, int(t), c_low, v_max, metric_entropy)
          for t in horizons]  # fmt: skip
    rt = [bounds.reusable_trajectories_bound(epsilon, delta, int(t), v_max, vc_dim)
          for t in horizons]  # fmt: skip
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    ax.semilogy(
        horizons, lr, marker="o", ms=3, label=r"likelihood ratio: $2^{4T}(1-\underline{c})^{4T}$"
    )
    mask = np.array(rt) > 0
    ax.semilogy(horizons[mask], np.array(rt)[mask], marker="s", ms=3,
                label=r"reusable trajectories: $2^{2T}$ VC $\log T$")  # fmt: skip
    ax.set_xlabel("horizon T (steps)")
    ax.set_ylabel("sample size N (trials)")
    ax.set_title(
        rf"Table 1 bounds: $\varepsilon$={epsilon:g}, $\delta$={delta:g}, $V_{{max}}$={v_max:g}, "
        rf"$\underline{{c}}$={c_low:g}",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
