"""The report's tables, as numbers (for results.json and the summary) and as Markdown.

- rewards:    the paper's Tables 12/13/15 — average episode reward in the report window, per team (mean over
              the team's agents) and summed over all agents, mean ± std over seeds;
- q:          Table 14 — RMSE and mean bias of the critic's Q estimate against the true return, agent-averaged,
              from each run's final eval row (primary view: min of twin critics, or the single critic);
- task:       MACCSP task completion (window mean of episode rows / last eval row), when recorded;
- crossplay:  adversary-team and good-team mean reward per (adversary algorithm, good algorithm).
"""

from __future__ import annotations

import math
from typing import Any

from common.experiments import paper
from common.experiments.runs import RunData, final_q, mean_std, task_completion, window_reward

Stat = tuple[float, float, int]  # mean, std over seeds, number of seeds


def fmt(stat: Stat, digits: int = 2) -> str:
    mean, std, n = stat
    if n == 0 or not math.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f}" if n == 1 else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _paper(value: float | None) -> str:
    return "—" if value is None else f"{value:.10g}"


def reward_stats(by_algo: dict[str, list[RunData]], window: float) -> dict[str, dict[str, Any]]:
    """algo -> {"sum": Stat, <team>: Stat, "seeds": n, "episodes": window episodes per seed (mean)}."""
    out: dict[str, dict[str, Any]] = {}
    for algo in paper.ordered(list(by_algo)):
        runs = by_algo[algo]
        row: dict[str, Any] = {t: mean_std([window_reward(r, t, window) for r in runs])
                               for t in ["sum", *runs[0].teams]}
        row["seeds"] = len(runs)
        row["episodes"] = round(sum(len(r.window(window)) for r in runs) / len(runs), 1)
        out[algo] = row
    return out


def reward_markdown(env: str, stats: dict[str, dict[str, Any]], teams: list[str]) -> str:
    table = paper.REWARD_TABLE.get(env, "paper")
    head = ["Algorithm", f"paper ({table})", "sum over agents", *[f"{t} (team mean)" for t in teams], "seeds",
            "episodes in window / seed"]
    lines = [_row(head), _row(["---"] * len(head))]
    for algo, s in stats.items():
        lines.append(_row([paper.label(algo), _paper(paper.REWARD.get(env, {}).get(algo)), fmt(s["sum"]),
                           *[fmt(s[t]) for t in teams], str(s["seeds"]), f"{s['episodes']:g}"]))
    return "\n".join(lines)


def q_stats(by_algo: dict[str, list[RunData]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for algo in paper.ordered(list(by_algo)):
        finals = [(r, final_q(r)) for r in by_algo[algo]]
        finals = [(r, f) for r, f in finals if f is not None]
        row: dict[str, Any] = {k: mean_std([f[k] for _, f in finals])
                               for k in ("rmse", "bias", "q_estimate", "true_return")}
        row["view"] = sorted({r.evals[-1]["view"] for r, _ in finals})
        row["eval_step"] = sorted({r.evals[-1]["step"] for r, _ in finals})
        out[algo] = row
    return out


def q_markdown(env: str, stats: dict[str, dict[str, Any]]) -> str:
    head = ["Algorithm", "paper RMSE (Table 14)" if env in paper.RMSE else "paper RMSE", "RMSE", "mean bias (Q − G)",
            "mean Q estimate", "mean true return", "critic view", "eval at step"]
    lines = [_row(head), _row(["---"] * len(head))]
    for algo, s in stats.items():
        lines.append(_row([paper.label(algo), _paper(paper.RMSE.get(env, {}).get(algo)), fmt(s["rmse"], 3),
                           fmt(s["bias"], 3), fmt(s["q_estimate"], 3), fmt(s["true_return"], 3),
                           ", ".join(s["view"]), ", ".join(map(str, s["eval_step"]))]))
    return "\n".join(lines)


def task_stats(by_algo: dict[str, list[RunData]], window: float) -> dict[str, dict[str, Stat]] | None:
    """algo -> {"window": Stat, "final_eval": Stat}, or None when no run recorded task completion."""
    found = {algo: [task_completion(r, window) for r in runs] for algo, runs in by_algo.items()}
    if not any(t is not None for lst in found.values() for t in lst):
        return None
    return {algo: {k: mean_std([t[k] for t in found[algo] if t is not None]) for k in ("window", "final_eval")}
            for algo in paper.ordered(list(by_algo))}


def task_markdown(stats: dict[str, dict[str, Stat]] | None) -> str:
    if stats is None:
        return ("Task completion: **not recorded** — the runs' metrics carry no `task_completed` / "
                "`task_completion` field (the MACCSP env reports it in its step infos; the trainer does not "
                "yet write it to metrics.jsonl).")
    head = ["Algorithm", "completion rate, window (training episodes)", "completion rate, final eval"]
    lines = [_row(head), _row(["---"] * len(head))]
    for algo, s in stats.items():
        lines.append(_row([paper.label(algo), fmt(s["window"], 3), fmt(s["final_eval"], 3)]))
    return "\n".join(lines)


def crossplay_markdown(result: dict[str, Any]) -> str:
    """One matrix per team: rows = adversary-team algorithm, columns = good-team algorithm."""
    first, second = result["teams"]
    algos = paper.ordered(list(result["pairs"]))
    blocks = []
    for team in (first, second):
        head = [f"{first} algo ↓ / {second} algo →", *[paper.label(a) for a in algos]]
        lines = [f"Mean episode reward of the **{team}** team (team mean; mean ± std over seeds):", "",
                 _row(head), _row(["---"] * len(head))]
        for a in algos:
            lines.append(_row([paper.label(a), *[fmt(result["pairs"][a][b][team]) for b in algos]]))
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"
