"""Turn a suite's finished runs into docs/results/<suite>/: README.md, results.json, PNG plots, configs.

    ecl report runs/experiments/paper-mpe [--out docs/results/paper-mpe] [--window 0.5] [--crossplay-episodes 20]

Reads every run directory under RUNS_DIR that has a DONE marker (see runner.py), groups them by (env,
variant, seed) from their resolved config.yaml and DONE (a plain algorithm's variant is its name), and writes:
- README.md: Summary (claims.py), setup, reward table per env (Tables 12/13/15), Q RMSE/bias (Table 14),
  the ablation table when the suite names a `baseline` (ablation.py), MACCSP task completion, cross-play on
  competitive envs, plots, hyperparameters that differ between runs, the runs with their exact training
  commands, and the git commits;
- results.json: every number in the tables; configs/<run_id>.yaml: each run's resolved config; suite.yaml.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import yaml

from common.experiments import ablation, arms, claims, efficiency, paper, plots, tables
from common.experiments.crossplay import crossplay, is_competitive
from common.experiments.provenance import describe, git_commit
from common.experiments.runs import RunData, find_runs, group, unfinished_runs
from common.experiments.suite import REPO_ROOT, Suite, suite_from_dict

UNTRACKED_KEYS = ("seed", "run_id", "runs_dir")
UNUSED_PREFIXES = ("cluster.",)
"""Config sections `ecl train` never reads (the services' settings), left out of the hyperparameter table."""


class ReportError(RuntimeError):
    """Nothing to report (no finished runs) or an unreadable runs directory."""


def rel(text: str) -> str:
    """Paths as a reader at the repository root would type them."""
    return text.replace(f"{REPO_ROOT}/", "")


def _invocations(runs_dir: Path) -> list[dict[str, Any]]:
    path = runs_dir / "experiment.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _suite(runs_dir: Path) -> dict[str, Any]:
    path = runs_dir / "suite.yaml"
    return (yaml.safe_load(path.read_text()) or {}) if path.exists() else {}


def _parsed(suite: dict[str, Any]) -> Suite:
    try:
        return suite_from_dict(suite, "suite.yaml")
    except ValueError as exc:  # ConfigError
        raise ReportError(f"cannot read the suite's variants: {exc}") from exc


def _ablation_spec(suite: dict[str, Any]) -> tuple[str, dict[str, str]] | None:
    """The suite's baseline and each variant's title, when the suite asks for an ablation table."""
    if not suite.get("baseline"):
        return None
    parsed = _parsed(suite)
    return parsed.baseline, {v.name: v.title for v in parsed.all_variants}


def _arms_spec(suite: dict[str, Any]) -> tuple[list[str], dict[str, str]] | None:
    """The suite's arms and each variant's base-algorithm title, when it asks for an arm comparison."""
    if not suite.get("arms"):
        return None
    parsed = _parsed(suite)
    return list(parsed.arms), {v.algo: paper.ALGO_LABEL.get(v.algo, v.algo) for v in parsed.all_variants}


def _ablation(by_algo: dict[str, list[RunData]], window: float, teams: list[str],
              spec: tuple[str, dict[str, str]] | None, budget: str) -> dict[str, Any] | None:
    if spec is None:
        return None
    in_suite_order = {v: by_algo[v] for v in [*spec[1], *by_algo] if v in by_algo}
    found = ablation.ablation_stats(in_suite_order, spec[0], window, teams)
    if found is None:
        return None
    return {**found, "titles": spec[1], "sentences": ablation.sentences(found, spec[1], budget)}


def _section(env: str, by_algo: dict[str, list[RunData]], window: float, out: Path, episodes: int,
             spec: tuple[str, dict[str, str]] | None = None, budget: str = "",
             arm_spec: tuple[list[str], dict[str, str]] | None = None) -> dict:
    """Every number and figure for one env."""
    teams = next(iter(by_algo.values()))[0].teams
    section: dict[str, Any] = {"teams": teams, "rewards": tables.reward_stats(by_algo, window),
                               "q": tables.q_stats(by_algo), "task": tables.task_stats(by_algo, window),
                               "ablation": _ablation(by_algo, window, teams, spec, budget),
                               "arms": arms.arm_stats(by_algo, arm_spec[0], window) if arm_spec else None,
                               "auc": efficiency.auc_stats(by_algo, teams),
                               "reward_effects": efficiency.reward_effects(by_algo, window),
                               "rmse_effects": efficiency.rmse_effect(by_algo)}
    if arm_spec:
        section["arm_titles"] = arm_spec[1]
    figures = [plots.reward_curves(env, by_algo, window, out / f"rewards_{env}.png"),
               plots.q_curves(env, by_algo, out / f"q_{env}.png"),
               plots.rmse_curves(env, by_algo, out / f"rmse_{env}.png")]
    task_png = plots.task_curves(env, by_algo, out / f"task_{env}.png")
    section["figures"] = [p.name for p in [*figures, task_png] if p is not None]
    competitive = all(is_competitive(r) for runs in by_algo.values() for r in runs)
    section["crossplay"] = crossplay(by_algo, episodes) if competitive and episodes > 0 else None
    return section


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and k != "kwargs":
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _hyperparameters(runs: list[RunData]) -> str:
    """Keys whose value differs between runs (seed and paths aside) and the values common to all."""
    flat = {r.run_dir.name: _flat(r.config) for r in runs}
    keys = sorted(k for k in {k for f in flat.values() for k in f} - set(UNTRACKED_KEYS)
                  if not k.startswith(UNUSED_PREFIXES))
    varying = [k for k in keys if len({json.dumps(f.get(k), sort_keys=True) for f in flat.values()}) > 1]
    common = [k for k in keys if k not in varying]
    cells = {}
    for r in runs:
        cells.setdefault((r.env, r.variant), [json.dumps(flat[r.run_dir.name].get(k)) for k in varying])
    lines = ["| env | algorithm | " + " | ".join(f"`{k}`" for k in varying) + " |",
             "|" + " --- |" * (len(varying) + 2)]
    lines += [f"| {env} | {paper.label(algo)} | " + " | ".join(vals) + " |" for (env, algo), vals in cells.items()]
    first = flat[runs[0].run_dir.name]
    same = ", ".join(f"`{k}`={json.dumps(first[k])}" for k in common)
    return ("Values that differ between runs (besides the seed):\n\n" + "\n".join(lines) +
            f"\n\nThe same in every run: {same}. (`cluster.*` is not used by `ecl train`; see the configs.)")


def _runs_table(runs: list[RunData]) -> str:
    lines = ["| run | env | algorithm | seed | env steps | episodes | train wall time | commit | config |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        d = r.done or {}
        commit = describe({"commit": d.get("commit"), "dirty": d.get("dirty")})
        lines.append(f"| {r.run_dir.name} | {r.env} | {paper.label(r.variant)} | {r.seed} "
                     f"| {d.get('total_steps', '—')} | {len(r.episodes)} | {d.get('wall_s', 0) / 60:.1f} min "
                     f"| {commit[:12]}"
                     f"{'+dirty' if d.get('dirty') else ''} | [config](configs/{r.run_dir.name}.yaml) |")
    return "\n".join(lines)


def _commands(runs: list[RunData], invocations: list[dict[str, Any]], report_cmd: str) -> str:
    out = ["```"]
    seen: dict[str, list[dict[str, Any]]] = {}
    for inv in invocations:  # the same command re-run to resume or to skip: one line, with its count
        seen.setdefault(rel(" ".join(inv["argv"])), []).append(inv)
    for cmd, invs in seen.items():
        times = f"{invs[0]['time']}" + (f" .. {invs[-1]['time']}, {len(invs)} invocations" if len(invs) > 1 else "")
        out.append(f"{cmd}    # {times}, commit {describe(invs[-1])}")
    out += [report_cmd, "```", "", "<details><summary>Each run's training commands (in order; a resumed run has "
            "several)</summary>", "", "```"]
    for r in runs:
        for cmd in (r.done or {}).get("commands", []):
            out.append(rel(" ".join(cmd)))
    out += ["```", "", "</details>"]
    return "\n".join(out)


def _env_markdown(env: str, s: dict[str, Any], window: float) -> list[str]:
    table = paper.REWARD_TABLE.get(env, "—")
    md = [f"## {env}", "", f"### Average reward ({table})", "",
          f"Mean episode reward over the episodes that end in the last {window:.0%} of training (paper window: "
          f"{paper.REWARD_WINDOW.get(env, '—')}); mean ± std over seeds.", "",
          tables.reward_markdown(env, s["rewards"], s["teams"]), "",
          "### Sample efficiency: area under the learning curve", "",
          "AUC = a run's mean episode reward over all of training (the area under its per-episode learning curve "
          "divided by its length); mean over seeds with a 95% bootstrap interval. The last columns: ECL-MAD3PG's "
          "AUC minus the row's, its 95% bootstrap interval and Welch's p; helps/hurts (for ECL-MAD3PG) only when "
          "the interval excludes 0 and p < 0.05.", "", efficiency.auc_markdown(s["auc"]), "",
          "### Q estimate against the true return" + (" (Table 14)" if env in paper.RMSE else ""), "",
          "From each run's final eval row: greedy episodes continued past the time limit until γ^k < 0.01; RMSE and "
          "bias of the critic's Q(s_t, a_t) against the discounted return G_t, averaged over agents, then over "
          "seeds.", "", tables.q_markdown(env, s["q"]), ""]
    if s.get("ablation"):
        a = s["ablation"]
        base = a["titles"].get(a["baseline"], a["baseline"])
        md += [f"### Ablation: each component against {base}", "",
               f"Difference of the seed means from {base} (reward: the window mean above; Q RMSE: final eval), "
               f"95% bootstrap interval over seeds ({a['resamples']} resamples, seed {a['seed']}) and Welch's t-test "
               "p; a component helps or hurts when its interval excludes 0 and Welch's p < 0.05 (one comparison at the "
               "5% level each, not corrected for the number of rows).", "",
               ablation.ablation_markdown(a, a["titles"]), ""] + [f"- {line}" for line in a["sentences"]] + [""]
    if s.get("arms"):
        md += [f"### Does {' vs '.join(s['arms']['arms'])} change who wins?", "",
               "Window reward summed over agents, mean over seeds with a 95% bootstrap interval of the mean; rank 1 "
               "= most reward (the order of 3-5 seed means is noisy). A pairwise win is claimed only where the "
               "interval of the difference excludes 0 and Welch's p < 0.05.", "",
               *arms.arms_markdown(s["arms"], s.get("arm_titles", {}))]
    if env == "maccsp" or s["task"] is not None:
        md += ["### Task completion (Fig. 12b)", "", tables.task_markdown(s["task"]), ""]
    if s["crossplay"]:
        md += ["### Cross-play", "", f"Greedy, {s['crossplay']['episodes']} episodes per pair and seed (env seeds "
               "fixed and shared by every pair); each team uses the final actor of the algorithm named for it.", "",
               tables.crossplay_markdown(s["crossplay"]), ""]
    md += ["### Plots", ""] + [f"![{f}]({f})" for f in s["figures"]] + [""]
    return md


def _readme(name: str, suite: dict[str, Any], sections: dict, runs: list[RunData], window: float,
            commands: str, now: dict, unfinished: list[str]) -> str:
    budget = _budget(suite, runs)
    seeds = sorted({r.seed for r in runs})
    titles = {k: v.get("label") or paper.label(k) for k, v in (suite.get("variants") or {}).items()
              if isinstance(v, dict)}  # a variant by its label (MATD3 + dueling), as in the tables
    algos = ", ".join(titles.get(a) or paper.label(a) for a in paper.ordered(sorted({r.variant for r in runs})))
    md = [f"# Results: {name}", "",
          f"Generated by `ecl report` on {time.strftime('%Y-%m-%d %H:%M')} at commit {describe(now)} from "
          f"{len(runs)} finished runs. Do not edit by hand: rerun the commands at the end.", "",
          "## Summary", "", claims.summary(sections, f"{budget} env steps per run, seeds {seeds}"), "",
          "## Setup", "",
          f"- envs: {', '.join(sections)}; algorithms: {algos}; seeds: {seeds}",
          f"- budget: {budget} env steps (joint transitions) per run; reward window: episodes ending after "
          f"{1 - window:.0%} of the budget",
          f"- suite overrides: {', '.join(f'`{o}`' for o in suite.get('overrides', [])) or 'none'}",
          "- rewards per team are the mean over the team's agents (simple_tag's shared +10 would be counted three "
          "times by a sum over adversaries); \"sum over agents\" is openai/maddpg's aggregate",
          f"- not finished, left out: {', '.join(unfinished) if unfinished else 'none'}", ""]
    for env, s in sections.items():
        md += _env_markdown(env, s, window)
    md += ["## Hyperparameters", "", "Each run's resolved config is in [configs/](configs/); the suite file is "
           "[suite.yaml](suite.yaml).", "", _hyperparameters(runs), "", "## Runs", "", _runs_table(runs), "",
           "## Reproduce", "", commands, ""]
    return "\n".join(md)


def _budget(suite: dict[str, Any], runs: list[RunData]) -> int:
    return int(suite.get("budget") or max(r.total_steps for r in runs))


def _jsonable(value: Any) -> Any:
    """Stats tuples as lists, NaN/inf as null (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def build_report(runs_dir: Path, out: Path | None = None, window: float | None = None,
                 crossplay_episodes: int = 20, command: str = "ecl report") -> Path:
    """Write the report for the finished runs under `runs_dir`; returns the README path."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        raise ReportError(f"{runs_dir}: not a directory")
    suite = _suite(runs_dir)
    name = suite.get("name", runs_dir.name)
    out = Path(out) if out is not None else Path("docs/results") / name
    window = float(window if window is not None else suite.get("window", 0.5))
    runs = find_runs(runs_dir)
    if not runs:
        raise ReportError(f"{runs_dir}: no finished runs (run directories with a DONE marker)")
    out.mkdir(parents=True, exist_ok=True)
    grouped = group(runs)
    spec, budget = _ablation_spec(suite), f"{_budget(suite, runs)} env steps"
    arm_spec = _arms_spec(suite)
    sections = {env: _section(env, grouped[env], window, out, crossplay_episodes, spec, budget, arm_spec)
                for env in paper.ordered(list(grouped), paper.ENV_ORDER)}
    (out / "configs").mkdir(exist_ok=True)
    for r in runs:
        shutil.copyfile(r.run_dir / "config.yaml", out / "configs" / f"{r.run_dir.name}.yaml")
    if (runs_dir / "suite.yaml").exists():
        shutil.copyfile(runs_dir / "suite.yaml", out / "suite.yaml")
    now = git_commit()
    unfinished = unfinished_runs(runs_dir)
    (out / "results.json").write_text(json.dumps({"suite": name, "window": window, "commit": now,
                                                  "runs": [r.run_dir.name for r in runs], "unfinished": unfinished,
                                                  "sections": _jsonable(sections)}, indent=1))
    commands = _commands(runs, _invocations(runs_dir), rel(command))
    readme = out / "README.md"
    readme.write_text(_readme(name, suite, sections, runs, window, commands, now, unfinished))
    return readme
