"""Figures. Imported only by the CLI and experiment scripts (the library core never plots)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from scarce import bounds

__all__ = ["plot_bandit", "plot_bounds", "plot_load_unload", "plot_race", "plot_race_ppo"]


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
    lr = [
        bounds.likelihood_ratio_bound(epsilon, delta, int(t), c_low, v_max, metric_entropy)
        for t in horizons
    ]
    rt = [
        bounds.reusable_trajectories_bound(epsilon, delta, int(t), v_max, vc_dim) for t in horizons
    ]
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    ax.semilogy(
        horizons, lr, marker="o", ms=3, label=r"likelihood ratio: $2^{4T}(1-\underline{c})^{4T}$"
    )
    mask = np.array(rt) > 0
    ax.semilogy(
        horizons[mask],
        np.array(rt)[mask],
        marker="s",
        ms=3,
        label=r"reusable trajectories: $2^{2T}$ VC $\log T$",
    )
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


def plot_bandit(path: str | Path, summary: list) -> Path:
    """Two heat maps (HT, HF): mean exact value of θ* over (trials N, p*) — paper Figure 3."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    titles = {"bandit-ht": "HT: hidden treasure", "bandit-hf": "HF: hidden failure"}
    for ax, problem in zip(axes, ("bandit-ht", "bandit-hf"), strict=True):
        rows = [s for s in summary if s.problem == problem]
        if not rows:
            ax.set_axis_off()
            continue
        ps = sorted({s.p_star for s in rows})
        ns = sorted({s.n for s in rows})
        grid = np.full((len(ps), len(ns)), np.nan)
        for s in rows:
            grid[ps.index(s.p_star), ns.index(s.n)] = s.mean
        im = ax.imshow(
            grid,
            origin="lower",
            aspect="auto",
            cmap="viridis",
            vmin=0.1,
            vmax=0.9,
            extent=(ns[0] - 0.5, ns[-1] + 0.5, -0.5, len(ps) - 0.5),
        )
        ax.set_yticks(range(len(ps)), [f"{p:g}" for p in ps])
        ax.set_xlabel("number of trials N")
        ax.set_ylabel("p* (probability of exploiting θ*)")
        runs = rows[0].runs
        ax.set_title(f"{titles[problem]} — mean over {runs} runs", fontsize=10)
        fig.colorbar(im, ax=ax, label="true value of θ* (= P(a1))")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_load_unload(path: str | Path, summary: list, optimum: float) -> Path:
    """Mean exact value of θ* vs trials, one line per series, shaded ±1 SE — paper Figure 5."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    order = ["reactive", "fsc-2", "fsc-3", "fsc-4", "reinforce fsc-2"]
    names = sorted({s.series for s in summary}, key=lambda n: [*order, n].index(n))
    for name in names:
        rows = sorted((s for s in summary if s.series == name), key=lambda s: s.n)
        n = np.array([s.n for s in rows])
        mean = np.array([s.mean for s in rows])
        se = np.array([s.se for s in rows])
        style = "--" if "reinforce" in name else "-"
        (line,) = ax.plot(n, mean, style, lw=1.6, label=name)
        ax.fill_between(n, mean - se, mean + se, color=line.get_color(), alpha=0.2, lw=0)
    ax.axhline(optimum, color="k", ls=":", lw=1, label=f"optimum {optimum:g}")
    runs = summary[0].runs if summary else 0
    ax.set_xlabel("number of trials")
    ax.set_ylabel("exact value of θ* (expected deliveries in 100 steps)")
    ax.set_title(f"load-unload, p* = 0.5 — mean ± s.e. over {runs} runs", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _score_panel(
    ax: Any, axes: Any, problem: str, threshold: float, xlabel: str, ylabel: str, low: float
) -> None:
    """A race panel's frame: title, the threshold dotted, the y label on the first column only
    (the panels sit close), scores from ``low`` to just above 1."""
    ax.axhline(threshold, color="k", ls=":", lw=1)
    ax.set_title(problem, fontsize=10)
    ax.set_xlabel(xlabel)
    if ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    ax.set_ylim(low, 1.05)
    ax.grid(True, alpha=0.3)


def plot_race(
    path: str | Path, lines: list, threshold: float = 0.9, highlight: str | None = None
) -> Path:
    """One panel per problem: mean score of θ* vs trials, one line per configuration.

    Each configuration keeps one colour in every panel: tab20's ten dark hues, then its
    ten light ones (dashed beyond twenty, and for the paper's and REINFORCE's rows).
    ``highlight``: a configuration drawn thick and black on top of the others (with or
    without the paired rows' suffix), e.g. learn's defaults. The legend takes as many
    columns as its longest label leaves room for.
    """
    problems = list(dict.fromkeys(ln.problem for ln in lines))
    configs = list(dict.fromkeys(ln.config for ln in lines))
    tab20 = plt.get_cmap("tab20")
    order = [*range(0, 20, 2), *range(1, 20, 2)]  # dark hues first, then their light pairs
    color = {c: tab20(order[i % 20]) for i, c in enumerate(configs)}
    dashed = {c for i, c in enumerate(configs) if i >= 20 or c in ("paper", "reinforce")}
    cols = min(3, len(problems))
    rows = -(-len(problems) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False, constrained_layout=True
    )
    for ax, problem in zip(axes.flat, problems, strict=False):
        for ln in (x for x in lines if x.problem == problem):
            n = np.arange(1, ln.mean_curve.size + 1)
            style = "--" if ln.config in dashed else "-"
            if highlight is not None and ln.config.split("+")[0] == highlight:
                label = f"{ln.config} (learn's defaults)"
                ax.plot(n, ln.mean_curve, "-", lw=2.8, color="k", label=label, zorder=5)
                continue
            ax.plot(n, ln.mean_curve, style, lw=1.4, color=color[ln.config], label=ln.config)
        _score_panel(ax, axes, problem, threshold, "number of trials", "score of θ*", -0.2)
    for ax in list(axes.flat)[len(problems) :]:
        ax.set_axis_off()
    handles, labels = axes.flat[0].get_legend_handles_labels()
    longest = max((len(label) for label in labels), default=1)
    room = int(4.6 * cols * 72 / (0.55 * 9 * longest + 40))  # points across / points a label
    fig.legend(
        handles, labels, loc="outside lower center", ncols=max(1, min(len(labels), 7, room)),
        fontsize=9,
    )  # fmt: skip
    seeds = lines[0].seeds if lines else 0
    fig.suptitle(
        f"sample-efficiency race — mean score of θ* over {seeds} seeds (0: uniform, "
        "1: the optimum); dotted: 90 %",
        fontsize=11,
    )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


#: The lowest score :func:`plot_race_ppo` shows (PPO's early scores reach far below it).
_PPO_FLOOR = -0.6


def plot_race_ppo(
    path: str | Path,
    learner: Mapping[str, Sequence[np.ndarray]],
    ppo: Mapping[str, Mapping[str, Sequence[Sequence[tuple[int, float]]]]],
    scale: Mapping[str, tuple[float, float]],
    *,
    learner_label: str = "scarce (learn's defaults)",
    threshold: float = 0.9,
) -> Path:
    r"""One panel per problem: the learner's mean score per trial against recurrent PPO's
    mean score per training episode (trials and episodes on one axis: one of each is one
    episode in the world).

    ``learner[problem]``: mean score curves, shape ``(trials,)``, drawn in order (a longer
    run after a shorter one shows where the shorter stops). ``ppo[label][problem]``: one
    curve per PPO seed, ``(episodes, value)`` checkpoints, scored as
    :math:`(v - V_\text{uniform}) / (V^* - V_\text{uniform})` with
    ``scale[problem] = (V_uniform, V*)``; the mean over seeds is drawn, with each seed
    faint beside it.
    """
    problems = [p for p in learner if p in scale]
    if not problems:
        raise ValueError("no problem has both a learner curve and a scale")
    cols = min(4, len(problems))
    rows = -(-len(problems) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.8 * cols, 3.1 * rows), squeeze=False, constrained_layout=True
    )
    colours = ["tab:red", "tab:blue", "tab:green", "tab:purple"]
    for ax, problem in zip(axes.flat, problems, strict=False):
        low, high = scale[problem]
        for k, curve in enumerate(learner[problem]):
            n = np.arange(1, len(curve) + 1)
            label = learner_label if k == 0 else None
            ax.plot(n, curve, "-", color="k", lw=2.4 if k == 0 else 1.4, label=label, zorder=5)
        for (name, by_problem), colour in zip(ppo.items(), colours, strict=False):
            curves = by_problem.get(problem)
            if not curves:
                continue
            episodes = np.array([e for e, _ in curves[0]], dtype=float)
            scores = (np.array([[v for _, v in c] for c in curves]) - low) / (high - low)
            mean = np.maximum(scores.mean(axis=0), _PPO_FLOOR)  # drawn at the edge below it
            for seed_scores in np.maximum(scores, _PPO_FLOOR):
                ax.plot(episodes, seed_scores, "-", color=colour, lw=0.7, alpha=0.3)
            ax.plot(episodes, mean, "o-", color=colour, lw=1.6, ms=4, label=name)
        ylabel = "score (0: uniform, 1: optimum)"
        xlabel = "trials / training episodes"
        _score_panel(ax, axes, problem, threshold, xlabel, ylabel, _PPO_FLOOR)
    for ax in list(axes.flat)[len(problems) :]:
        ax.set_axis_off()
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=max(1, len(labels)), fontsize=9)
    fig.suptitle(
        "scarce against recurrent PPO: mean score after each trial / training episode; "
        f"dotted: 90 % (PPO scores below {_PPO_FLOOR} drawn at the edge)",
        fontsize=10,
    )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
