"""Our all-agent update against AgileRL 2.58's `MATD3.learn()` and `MADDPG.learn()` on simple_tag: updates/s.

mpe2 simple_tag_v3 (3 adversaries + 1 good agent, discrete actions, max_cycles 25), batch 256, hidden 64,
one torch thread on each side. Ours: `common.learner.update` on random batches (as bench_update.batch_for) with
configs/simple_tag/{matd3,maddpg}.yaml and algo.batch_size=256. Theirs: bench/agilerl_side.py run in the AgileRL
venv (AGILERL_PYTHON, default /work/agilerl-venv/bin/python) as a subprocess, which times `agent.learn()` on
batches pre-sampled from AgileRL's own ReplayBuffer filled with random env transitions. The two are measured
interleaved in the same run (ours, theirs, ours, theirs, ...), the median slice of each is reported, and the
ratio ours/theirs is checked against the 4x target. Ours with `algo.compile: true` is timed in the same rounds, and
AgileRL with its own `torch_compiler='default'` once per algo; `best_over_best` is the faster of each side.
Skipped (with the install line) when there is no AgileRL venv.

    python -m bench.run_all bench_agilerl [--quick]     # writes bench/results/bench_agilerl.json
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bench.bench_update import batch_for, compiled_learner
from common.config import load_config
from common.envs import make_env
from common.learner import make_learner, update

ROOT = Path(__file__).resolve().parent.parent
SIDE = Path(__file__).resolve().parent / "agilerl_side.py"
DEFAULT_PYTHON = "/work/agilerl-venv/bin/python"
INSTALL = ("python3.11 -m venv /work/agilerl-venv && /work/agilerl-venv/bin/pip install agilerl==2.58.0 peft "
           "torch==2.13.0 mpe2==1.1.1")
ALGOS = ("matd3", "maddpg")
BATCH = 256
TARGET = 4.0
COUNTING = {
    "ours": "one update = one `common.learner.update(state, batch)` call = one critic step for all 4 agents at "
            "once (both twin critics for MATD3), plus, on every policy_delay-th call (2 for MATD3, 1 for "
            "MADDPG), one actor step for all 4 agents and a Polyak update of all targets",
    "agilerl": "one update = one `agent.learn(experiences)` call = one critic step for each of the 4 agents (both "
               "twin critics for MATD3), plus an actor step for each agent on every policy_freq-th call (2 for "
               "MATD3, 1 for MADDPG; each agent has its own networks, so every learn counter moves once per call) "
               "and a Polyak update of all targets on the same calls; AgileRL also runs each actor forward on "
               "every call",
    "same": "so one update is the same work on both sides: 4 agents' critic steps every update, 4 agents' actor "
            "steps and the target updates every 2nd (MATD3) / every (MADDPG) update",
}
NETWORKS = ("ours: actor o(16, zero-padded) -> 64 -> 64 -> 5, critic [all obs, all one-hot actions](84) -> 64 -> 64 "
            "-> 1, one per agent. AgileRL (net_config encoder hidden [64], latent 64, head hidden [64], no layer "
            "norm, the closest its encoder+head networks allow): actor o(14 or 16) -> 64 -> 64(latent) -> 64 -> 5 "
            "(one extra 64x64 layer) with a GumbelSoftmax output, critic [all obs](62) -> 64(latent), then "
            "[latent, all actions](84) -> 64 -> 1, one per agent (agent ids renamed so that adversary_0..2 do not "
            "share networks, matching ours)")


def agilerl_python() -> str:
    return os.environ.get("AGILERL_PYTHON", DEFAULT_PYTHON)


def ours_rate(state, batches: list, seconds: float) -> float:  # noqa: ANN001 - a LearnerState
    """update()s per second over `seconds`, cycling through a pool of batches, after a short warm-up."""
    for b in batches[:4]:
        update(state, b)
    count, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        update(state, batches[count % len(batches)])
        count += 1
    return count / elapsed


def theirs(python: str, algo: str, seconds: float, fill: int, compiled: bool = False) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    extra = ["--compile", "--warmup", "40"] if compiled else []
    proc = subprocess.run([python, str(SIDE), "--algo", algo, "--seconds", str(seconds), "--fill", str(fill), *extra],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=600, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"agilerl_side.py --algo {algo} failed (rc {proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(lines[-1])


def run(quick: bool = False) -> dict:
    python = agilerl_python()
    if not Path(python).exists():
        msg = f"no AgileRL venv at {python}: install with `{INSTALL}`"
        print(f"   skipped: {msg}", flush=True)
        return {"skipped": msg}
    torch.set_num_threads(1)
    seconds, rounds, fill = (1.5, 2, 2000) if quick else (4.0, 3, 5000)
    load = os.getloadavg()[0]
    notes = [f"1-min load average at start {load:.2f} on {os.cpu_count()} CPUs: compare ratios, not absolute rates",
             "interleaved: per round, ours then AgileRL's (a fresh subprocess each round) for each algo; median "
             "slice reported; ours with algo.compile=true timed in the same rounds, AgileRL's torch_compiler='default' "
             "once per algo after the rounds (40 warm-up learn() calls)",
             "AgileRL's timed region holds only learn() on pre-sampled batches; each subprocess "
             "also pays its imports, env rollout and warm-up, outside the timed region"]
    for n in notes:
        print(f"   {n}", flush=True)
    rng = np.random.default_rng(0)
    setups = {}
    for algo in ALGOS:
        cfg = load_config(ROOT / "configs" / "simple_tag" / f"{algo}.yaml")
        acfg = replace(cfg.algo, batch_size=BATCH)
        spec = make_env(cfg.env).spec
        batches = [batch_for(spec, BATCH, rng) for _ in range(8)]
        compiled, _ = compiled_learner(spec, acfg, batches)  # torch.compile builds before any timing
        setups[algo] = (acfg, make_learner(spec, acfg, 0), batches, compiled)
    ours: dict[str, list[float]] = {a: [] for a in ALGOS}
    ours_c: dict[str, list[float]] = {a: [] for a in ALGOS}
    agl: dict[str, list[float]] = {a: [] for a in ALGOS}
    meta: dict[str, dict] = {}
    for r in range(rounds):
        for algo in ALGOS:
            acfg, state, batches, compiled = setups[algo]
            ours[algo].append(ours_rate(state, batches, seconds))
            ours_c[algo].append(ours_rate(compiled, batches, seconds))
            res = theirs(python, algo, seconds, fill)
            agl[algo].append(res["updates_per_s"])
            meta[algo] = res
            print(f"   round {r + 1} {algo}: ours {ours[algo][-1]:.1f}/s (compiled {ours_c[algo][-1]:.1f}/s), "
                  f"AgileRL {agl[algo][-1]:.1f}/s", flush=True)
    agl_c: dict[str, float | str] = {}
    for algo in ALGOS:  # AgileRL's own torch_compiler, once per algo (its build takes ~a minute)
        try:
            agl_c[algo] = theirs(python, algo, seconds, fill, compiled=True)["updates_per_s"]
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            agl_c[algo] = f"failed: {str(exc)[-300:]}"
        print(f"   {algo}: AgileRL with torch_compiler='default': {agl_c[algo]}", flush=True)
    out: dict = {"notes": notes, "torch_threads": 1, "batch": BATCH, "hidden": [64, 64], "target_ratio": TARGET,
                 "counting": COUNTING, "networks": NETWORKS, "python": sys.version.split()[0],
                 "agilerl_python": python}
    for algo in ALGOS:
        acfg = setups[algo][0]
        o, t = float(np.median(ours[algo])), float(np.median(agl[algo]))
        oc, tc = float(np.median(ours_c[algo])), agl_c[algo]
        best_theirs = max(t, tc) if isinstance(tc, float) else t
        side = meta[algo]
        row = {"ours_updates_per_s": round(o, 1), "agilerl_updates_per_s": round(t, 1),
               "ours_over_agilerl": round(o / t, 2), "meets_target": o / t >= TARGET,
               "ours_compiled_updates_per_s": round(oc, 1), "ours_compiled_over_agilerl": round(oc / t, 2),
               "agilerl_compiled_updates_per_s": tc,
               "best_over_best": round(max(o, oc) / best_theirs, 2),
               "meets_target_best_over_best": max(o, oc) / best_theirs >= TARGET,
               "ours_slices": [round(x, 1) for x in ours[algo]], "agilerl_slices": [round(x, 1) for x in agl[algo]],
               "ours_compiled_slices": [round(x, 1) for x in ours_c[algo]],
               "ours_policy_delay": acfg.policy_delay, "agilerl_policy_freq": side.get("policy_freq"),
               "agilerl_learn_includes": side.get("learn_includes"),
               "agilerl_network_groups": side.get("network_groups"), "agilerl_net_config": side.get("net_config"),
               "agilerl_torch": side.get("torch"), "agilerl_torch_threads": side.get("torch_threads")}
        out[f"simple_tag/{algo}/b{BATCH}"] = row
        print(f"   simple_tag/{algo}/b{BATCH}: ours {row['ours_updates_per_s']}/s vs AgileRL "
              f"{row['agilerl_updates_per_s']}/s = {row['ours_over_agilerl']}x (target {TARGET}x); ours compiled "
              f"{row['ours_compiled_over_agilerl']}x; best of each side {row['best_over_best']}x", flush=True)
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
