"""Vectorised MPE speed: joint steps/s of `common.envs.vecmpe` at N = 1, 16, 256 copies against mpe2.

Joint steps = copies x batched steps. Both envs step uniformly random discrete actions drawn up front (not
timed) with 25-step episodes: mpe2's parallel env (an aec_to_parallel wrapper, as mpe2 ships it) resets when
its episode ends, the vectorised env auto-resets inside `step`. Rounds alternate between the envs so they
share machine noise; each figure is the best round. The process is pinned to one CPU while it measures (every
thread it has shares that CPU; the vectorised env is numpy element-wise code, which is single-threaded, and
calls no BLAS), so this is one core against one core. Target (issue 10): at least 50x mpe2 at N = 256.

    python -m bench.bench_vecmpe            # full run, prints JSON, writes bench/results/vecmpe.json
    python -m bench.bench_vecmpe --quick
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

RESULT_NAME = "vecmpe"  # bench/run_all.py writes bench/results/<RESULT_NAME>.json
TARGET_RATIO_AT_256 = 50.0
SIZES = (1, 16, 256)
ENVS = ("simple_tag", "simple_adversary")


@contextmanager
def one_core() -> Iterator[int]:
    """Pin this process to one CPU for the block (where the OS allows it); yields the CPU used."""
    if not hasattr(os, "sched_setaffinity"):
        yield -1
        return
    old = os.sched_getaffinity(0)
    cpu = max(old)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, old)


def mpe2_rate(env: Any, actions: list[list[int]], seed: int) -> float:
    """Joint steps/s of an mpe2 parallel env over the rows of `actions`."""
    agents = list(env.possible_agents)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for row in actions:
        env.step({a: row[i] for i, a in enumerate(agents)})
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def _vec_rate(env: Any, actions: np.ndarray, seed: int) -> float:
    """Joint steps/s (copies x steps) of a VecMPE over `actions` [T, N, A]."""
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for act in actions:
        env.step(act)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - t0)


def _bench_env(name: str, quick: bool) -> dict[str, Any]:
    ref = importlib.import_module(f"mpe2.{name}_v3").parallel_env(max_cycles=25, continuous_actions=False)
    ours = importlib.import_module(f"common.envs.vecmpe.{name}_v3")
    rounds = 3 if quick else 5
    joint = 5000 if quick else 20000  # joint steps per round and size
    rng = np.random.default_rng(0)
    n_agents = ref.max_num_agents
    ref_act = rng.integers(0, 5, (joint // 4, n_agents)).tolist()
    vec = {n: ours.vec_env(n, max_cycles=25) for n in SIZES}
    acts = {n: rng.integers(0, 5, (max(joint // n, 50), n, n_agents)) for n in SIZES}
    ref_rates: list[float] = []
    vec_rates: dict[int, list[float]] = {n: [] for n in SIZES}
    for k in range(rounds):
        ref_rates.append(mpe2_rate(ref, ref_act, seed=k))
        for n in SIZES:
            vec_rates[n].append(_vec_rate(vec[n], acts[n], seed=k))
    base = max(ref_rates)
    best = {n: max(r) for n, r in vec_rates.items()}
    return {
        "mpe2_joint_steps_per_s": round(base),
        "vec_joint_steps_per_s": {str(n): round(best[n]) for n in SIZES},
        "ratio_vs_mpe2": {str(n): round(best[n] / base, 1) for n in SIZES},
        "meets_target": best[256] / base >= TARGET_RATIO_AT_256,
    }


def run(quick: bool = False) -> dict[str, Any]:
    with one_core() as cpu:
        result: dict[str, Any] = {name: _bench_env(name, quick) for name in ENVS}
    result["target_ratio_at_256"] = TARGET_RATIO_AT_256
    result["pinned_cpu"] = cpu
    result["backend"] = f"numpy {np.__version__}, float64"
    return result


def main(argv: list[str]) -> int:
    t0 = time.time()
    result = run(quick="--quick" in argv)
    for name in ENVS:
        r = result[name]
        ratios = ", ".join(f"N={n}: {v}x" for n, v in r["ratio_vs_mpe2"].items())
        print(f"{name}: mpe2 {r['mpe2_joint_steps_per_s']} joint steps/s; vectorised {ratios}")
    print(json.dumps(result, indent=1))
    out = Path(__file__).resolve().parent / "results" / f"{RESULT_NAME}.json"
    out.parent.mkdir(exist_ok=True)
    record = {"benchmark": "bench_vecmpe", "seconds": round(time.time() - t0, 1), "cpus": os.cpu_count(),
              "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "result": result}
    out.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
