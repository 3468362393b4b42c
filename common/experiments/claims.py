"""The report's Summary: for each claim of the paper, whether our numbers support it, generated from the tables.

Claims checked (only orderings; the paper does not say how it aggregates over agents or episodes):
1. Average reward (Tables 12/13/15): ECL-MAD3PG is best, and the paper's full ordering of the four
   algorithms holds. Judged on the reward summed over all agents (openai/maddpg's convention, which the paper
   builds on); the per-team orderings are stated beside it.
2. Overestimation (Table 14): ECL-MAD3PG's Q RMSE is below MADDPG's.
3. MACCSP task completion (Fig. 12b): ECL-MAD3PG completes the task most often (only if recorded).
Claims 1 and 2, and sample efficiency (area under the learning curve), are also judged with intervals
(efficiency.py): supported / not supported / inconclusive from ECL-MAD3PG's difference to each baseline.
"Within seed noise" marks a margin smaller than the larger of the two seed standard deviations. These orderings
are of the seed means only ("by the means"); the verdicts in bold are the interval ones (efficiency.py).
Only the paper's four algorithms enter the orderings; a suite's other variants are judged by the ablation
table (ablation.py), whose plain-words sentences the summary repeats.
"""

from __future__ import annotations

import math
from typing import Any

from common.experiments import efficiency, paper

Stat = tuple[float, float, int]


def _order(stats: dict[str, dict[str, Any]], key: str, higher_is_better: bool = True) -> list[str]:
    """The paper's algorithms among `stats`, best first (other variants are the ablation table's business)."""
    valid = [a for a, s in stats.items() if a in paper.ALGO_LABEL and s[key][2] > 0 and math.isfinite(s[key][0])]
    return sorted(valid, key=lambda a: -stats[a][key][0] if higher_is_better else stats[a][key][0])


def _names(algos: list[str]) -> str:
    return " > ".join(paper.label(a) for a in algos)


def _noise(a: Stat, b: Stat) -> str:
    margin, std = abs(a[0] - b[0]), max(a[1], b[1])
    if min(a[2], b[2]) < 2:
        return f"margin {margin:.3g}; one seed, so no spread to compare it with"
    return f"margin {margin:.3g}, " + ("within seed noise" if margin <= std else f"larger than the seed std {std:.3g}")


def _top_claim(stats: dict[str, dict[str, Any]], ours: list[str]) -> str:
    if "ecl_mad3pg" not in ours:
        return "ECL-MAD3PG best: not checkable (no ECL-MAD3PG runs)"
    best, runner_up = ours[0], next(a for a in ours if a != "ecl_mad3pg")
    ecl = stats["ecl_mad3pg"]["sum"]
    if best == "ecl_mad3pg":
        return (f"ECL-MAD3PG has the highest average reward by the means (over {paper.label(runner_up)}: "
                f"{_noise(ecl, stats[runner_up]['sum'])}): supported by the means")
    return (f"ECL-MAD3PG is not the best by the means ({paper.label(best)} is ahead: "
            f"{_noise(ecl, stats[best]['sum'])}): not supported by the means")


def reward_claim(env: str, stats: dict[str, dict[str, Any]], teams: list[str]) -> str:
    ours = _order(stats, "sum")
    claimed = [a for a in paper.paper_ordering(env) if a in ours]
    table = paper.REWARD_TABLE.get(env, "the paper")
    if len(ours) < 2:
        return f"Average reward ({table}): not checkable — at least two algorithms are needed."
    full = "matches" if ours == claimed else "does not match"
    per_team = "; ".join(f"{t}: {_names(_order(stats, t))}" for t in teams)
    return (f"Average reward ({table}, summed over agents): {_top_claim(stats, ours)}. Our ordering "
            f"{_names(ours)} {full} the paper's {_names(claimed)}. Per-team orderings — {per_team}.")


def rmse_claim(env: str, stats: dict[str, dict[str, Any]]) -> str:
    if "ecl_mad3pg" not in stats or "maddpg" not in stats:
        return "Q RMSE (Table 14): not checkable — needs both ECL-MAD3PG and MADDPG runs."
    ecl, base = stats["ecl_mad3pg"]["rmse"], stats["maddpg"]["rmse"]
    if not (ecl[2] and base[2]):
        return "Q RMSE (Table 14): not checkable — no eval rows."
    verdict = "supported by the means" if ecl[0] < base[0] else "not supported by the means"
    return (f"Q RMSE (Table 14): ECL-MAD3PG's {ecl[0]:.3g} vs MADDPG's {base[0]:.3g} "
            f"(paper: {paper.RMSE.get(env, {}).get('ecl_mad3pg', '—')} vs {paper.RMSE.get(env, {}).get('maddpg', '—')}"
            f"; {_noise(ecl, base)}): ECL-MAD3PG RMSE < MADDPG RMSE {verdict}.")


def task_claim(stats: dict[str, dict[str, Stat]] | None) -> str:
    if stats is None:
        return "Task completion (Fig. 12b): not recorded — the claim cannot be checked."
    ours = sorted((a for a in stats if stats[a]["window"][2]), key=lambda a: -stats[a]["window"][0])
    if not ours:
        return "Task completion (Fig. 12b): not recorded in the window — the claim cannot be checked."
    if "ecl_mad3pg" not in ours or len(ours) < 2:
        return "Task completion (Fig. 12b): not checkable — needs ECL-MAD3PG and a baseline."
    ecl = stats["ecl_mad3pg"]["window"][0]
    best_other = max(stats[a]["window"][0] for a in ours if a != "ecl_mad3pg")
    verdict = ("**supported**" if ecl > best_other else
               "**not supported** (tied)" if ecl == best_other else "**not supported**")
    rates = ", ".join(f"{paper.label(a)} {stats[a]['window'][0]:.3f}" for a in ours)
    return f"Task completion (Fig. 12b), window rate: {rates}; ECL-MAD3PG highest {verdict}."


def crossplay_note(result: dict[str, Any]) -> str:
    """Which algorithm's team does best on average over all opponents (not a paper claim; context)."""
    first, second = result["teams"]
    pairs = result["pairs"]
    algos = list(pairs)
    as_first = {a: sum(pairs[a][b][first][0] for b in algos) / len(algos) for a in algos}
    as_second = {b: sum(pairs[a][b][second][0] for a in algos) / len(algos) for b in algos}
    best_first, best_second = max(as_first, key=as_first.get), max(as_second, key=as_second.get)
    return (f"Cross-play (context, not a paper claim): averaged over opponents, the best {first} team is "
            f"{paper.label(best_first)}'s ({as_first[best_first]:.3g}) and the best {second} team is "
            f"{paper.label(best_second)}'s ({as_second[best_second]:.3g}).")


def summary(sections: dict[str, dict[str, Any]], budget: str) -> str:
    """One paragraph per env from the per-env stats collected by the report."""
    lines = [f"Generated from the numbers below ({budget}); the paper trained for millions of rounds, so these "
             "runs test whether its orderings appear at our budget, not its magnitudes."]
    for env, s in sections.items():
        parts = [reward_claim(env, s["rewards"], s["teams"])]
        if s.get("reward_effects"):
            parts.append(efficiency.claim_sentence("With intervals: ECL-MAD3PG has more window reward (summed over "
                                                   "agents) than every baseline", s["reward_effects"], budget))
        if s.get("auc") and s["auc"]["vs_ours"]:
            vs = {v: e["sum"] for v, e in s["auc"]["vs_ours"].items() if v in paper.ALGO_LABEL}
            parts.append(efficiency.claim_sentence("Sample efficiency (Fig. 10/11's curves, as AUC summed over "
                                                   "agents): ECL-MAD3PG learns faster than every baseline", vs,
                                                   budget))
        if env in paper.RMSE:
            parts.append(rmse_claim(env, s["q"]))
            if s.get("rmse_effects"):
                parts.append(efficiency.claim_sentence("With intervals (lower is better): ECL-MAD3PG's Q RMSE is "
                                                       "below MADDPG's", s["rmse_effects"], budget))
        if env == "maccsp":
            parts.append(task_claim(s["task"]))
        if s.get("crossplay"):
            parts.append(crossplay_note(s["crossplay"]))
        if s.get("ablation"):
            parts += [f"Ablation: {line}" for line in s["ablation"]["sentences"]]
        lines.append(f"- **{env}**")
        lines += [f"  - {p}" for p in parts]
    return "\n".join(lines)
