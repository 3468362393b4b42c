"""PNG figures for the report (matplotlib, Agg backend): the paper's Figures 10, 5/11 and 12 from our runs.

- rewards_<env>.png (Fig. 10): episode reward over env steps per team and summed over agents, one line per
  algorithm = mean over seeds of the reward binned by env step, band = 95% t-interval of the mean over seeds;
  dashed line = start of the report's averaging window.
- q_<env>.png (Figs. 5/11): critic Q estimate (solid) against the true discounted return (dashed) at every
  eval, mean over each team's agents, one panel per (team, algorithm), band = 95% t-interval of the mean over seeds.
- rmse_<env>.png: RMSE of Q estimate against true return over training, mean over agents, per algorithm.
- task_<env>.png (Fig. 12b): MACCSP task completion rate over env steps, when the runs recorded it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402

from common.experiments.paper import label, ordered  # noqa: E402
from common.experiments.runs import RunData, episode_value, task_value  # noqa: E402

BINS = 50
"""At most this many points per curve; fewer when runs have few episodes (at least ~4 episodes per bin)."""


def _edges(by_algo: dict[str, list[RunData]], rows_per_run: int) -> np.ndarray:
    total = max(r.total_steps for runs in by_algo.values() for r in runs)
    return np.linspace(0, total, int(np.clip(rows_per_run // 4, 2, BINS)) + 1)


def _binned(steps: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    idx = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, len(edges) - 2)
    sums = np.bincount(idx, values, minlength=len(edges) - 1)
    counts = np.bincount(idx, minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def _band(ax: plt.Axes, x: np.ndarray, per_seed: np.ndarray, name: str, color: str, style: str = "-") -> None:
    """Mean line and 95% confidence band of the mean over the rows (seeds) of `per_seed`, ignoring NaN:
    mean ± t(0.975, n−1)·sd/√n with n the seeds that reached the point (no band where n < 2)."""
    from scipy import stats as scipy_stats

    if per_seed.size == 0 or np.all(np.isnan(per_seed)):
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: a bin no seed reached
        mean, std = np.nanmean(per_seed, 0), np.nanstd(per_seed, 0, ddof=1)  # ddof 1 as in the tables
    n = np.sum(np.isfinite(per_seed), 0)
    keep = np.isfinite(mean)  # a point no seed reached would break the line into invisible pieces
    half = np.where(n >= 2, scipy_stats.t.ppf(0.975, np.maximum(n - 1, 1)) * np.nan_to_num(std) / np.sqrt(
        np.maximum(n, 1)), 0.0)
    x, mean, half = x[keep], mean[keep], half[keep]
    ax.plot(x, mean, style, color=color, label=name, linewidth=1.2, marker="." if len(x) < 20 else None)
    if per_seed.shape[0] > 1:
        ax.fill_between(x, mean - half, mean + half, color=color, alpha=0.2, linewidth=0)


def _colors(algos: list[str]) -> dict[str, str]:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {a: cycle[i % len(cycle)] for i, a in enumerate(algos)}


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reward_curves(env: str, by_algo: dict[str, list[RunData]], window: float, path: Path) -> Path:
    algos = ordered(list(by_algo))
    total = max(r.total_steps for runs in by_algo.values() for r in runs)
    edges = _edges(by_algo, min(len(r.episodes) for runs in by_algo.values() for r in runs))
    centers = (edges[:-1] + edges[1:]) / 2
    panels = [*next(iter(by_algo.values()))[0].teams, "sum"]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.8), squeeze=False)
    colors = _colors(algos)
    for ax, team in zip(axes[0], panels, strict=True):
        for algo in algos:
            rows = [np.asarray([[r["step"], episode_value(r, team)] for r in run.episodes]) for run in by_algo[algo]]
            per_seed = np.stack([_binned(m[:, 0], m[:, 1], edges) for m in rows if m.size])
            _band(ax, centers, per_seed, label(algo), colors[algo])
        ax.axvline((1 - window) * total, color="grey", linestyle="--", linewidth=0.8)
        ax.set_title(f"{env}: {'sum over agents' if team == 'sum' else team + ' (team mean)'}")
        ax.set_xlabel("env steps")
        ax.set_ylabel("episode reward")
        ax.legend(fontsize=8)
    return _save(fig, path)


def _eval_team(run: RunData, team_agents: tuple[str, ...] | list[str], key: str) -> tuple[np.ndarray, np.ndarray]:
    steps = np.asarray([r["step"] for r in run.evals], np.float64)
    vals = np.asarray([np.mean([r["q"][r["view"]][a][key] for a in team_agents]) for r in run.evals])
    return steps, vals


def _on_grid(pairs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Align (steps, values) of several seeds on the union of their steps (NaN where a seed has none)."""
    grid = np.unique(np.concatenate([s for s, _ in pairs])) if pairs else np.zeros(0)
    out = np.full((len(pairs), len(grid)), np.nan)
    for i, (s, v) in enumerate(pairs):
        out[i, np.searchsorted(grid, s)] = v
    return grid, out


def q_curves(env: str, by_algo: dict[str, list[RunData]], path: Path) -> Path:
    algos = ordered(list(by_algo))
    teams = next(iter(by_algo.values()))[0].members()
    fig, axes = plt.subplots(len(teams), len(algos), figsize=(4 * len(algos), 3.2 * len(teams)), squeeze=False)
    for row, (team, agents) in enumerate(teams.items()):
        for col, algo in enumerate(algos):
            ax = axes[row][col]
            for key, style, color in (("q_estimate", "-", "tab:red"), ("true_return", "--", "tab:blue")):
                grid, per_seed = _on_grid([_eval_team(r, agents, key) for r in by_algo[algo] if r.evals])
                _band(ax, grid, per_seed, key.replace("_", " "), color, style)
            ax.set_title(f"{label(algo)}: {team}", fontsize=10)
            ax.set_xlabel("env steps")
            ax.legend(fontsize=8)
        axes[row][0].set_ylabel("value")
    fig.suptitle(f"{env}: Q estimate vs true return (greedy eval)")
    return _save(fig, path)


def rmse_curves(env: str, by_algo: dict[str, list[RunData]], path: Path) -> Path:
    algos = ordered(list(by_algo))
    colors = _colors(algos)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for algo in algos:
        runs = [r for r in by_algo[algo] if r.evals]
        agents = [a for members in runs[0].members().values() for a in members] if runs else []
        grid, per_seed = _on_grid([_eval_team(r, agents, "rmse") for r in runs])
        _band(ax, grid, per_seed, label(algo), colors[algo])
    ax.set_title(f"{env}: RMSE of Q estimate vs true return")
    ax.set_xlabel("env steps")
    ax.set_ylabel("RMSE (mean over agents)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _task_points(run: RunData) -> np.ndarray:
    """[k, 2] (step, completion) from episode rows, else from eval rows."""
    for rows in (run.episodes, run.evals):
        pts = [[r["step"], v] for r in rows if (v := task_value(r)) is not None]
        if pts:
            return np.asarray(pts)
    return np.zeros((0, 2))


def task_curves(env: str, by_algo: dict[str, list[RunData]], path: Path) -> Path | None:
    """Task completion rate over training, or None when no run recorded it."""
    algos = ordered(list(by_algo))
    points = {a: [_task_points(r) for r in by_algo[a]] for a in algos}
    if not any(p.size for lst in points.values() for p in lst):
        return None
    edges = _edges(by_algo, min(len(p) for lst in points.values() for p in lst if p.size))
    colors = _colors(algos)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for algo in algos:
        seeds = [p for p in points[algo] if p.size]
        if seeds:
            per_seed = np.stack([_binned(p[:, 0], p[:, 1], edges) for p in seeds])
            _band(ax, (edges[:-1] + edges[1:]) / 2, per_seed, label(algo), colors[algo])
    ax.set_title(f"{env}: task completion")
    ax.set_xlabel("env steps")
    ax.set_ylabel("completion rate")
    ax.legend(fontsize=8)
    return _save(fig, path)
